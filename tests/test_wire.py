"""The embedded bus's wire (``--bus-timing``): delivery order and delays against hand-computed frame lengths.

Classic CAN, base identifier, worst-case stuffing (ISO 11898-1; Davis et al. 2007): 47 + 8n bits
plus floor((34 + 8n - 1) / 4) stuff bits. At 1 Mbit/s an 8-byte frame is 111 + 24 = 135 us, a
4-byte frame 79 + 16 = 95 us, a 2-byte frame 63 + 12 = 75 us. A 64-byte CAN FD frame with bit rate
switch: 17 arbitration bits + 4 of their stuffing + 12 (ACK, EOF, IFS) = 33 nominal bits, and
5 + 512 + 4 + 21 + 7 + 1 + (133 - 4) = 679 data-phase bits: at 500 kbit/s / 2 Mbit/s 66 + 339.5 us.
"""

from __future__ import annotations

import uuid

import can
import pytest

from hil_common.embedded_bus import INTERFACE, channel_of
from hil_common.wire import WireModel, priority

US = 1e-6


@pytest.fixture
def bus3():
    name = f"wire-{uuid.uuid4().hex}"
    buses = [can.Bus(interface=INTERFACE, channel=name, fd=True) for _ in range(4)]
    chan = channel_of(buses[0])
    yield chan, buses
    for b in buses:
        b.shutdown()


def _frame(fid, n, ext=False, fd=False):
    return can.Message(arbitration_id=fid, data=bytes(n), is_extended_id=ext, is_fd=fd, bitrate_switch=fd)


def _drain(bus):
    out = []
    while (m := bus.recv(0)) is not None:
        out.append((m.arbitration_id, round(m.timestamp / US, 3)))
    return out


def test_frames_compete_by_identifier_and_arrive_after_their_wire_time(bus3):
    chan, (a, b, c, rx) = bus3
    wire = WireModel(1_000_000, deadlines={0x300: 300 * US})
    chan.use_wire(wire)
    chan.set_time(0.0)
    a.send(_frame(0x300, 8))  # released together at t = 0: arbitration takes 0x100 first
    b.send(_frame(0x100, 8))
    c.send(_frame(0x200, 2))
    chan.advance_to(100 * US)
    assert _drain(rx) == []  # nothing has ended its wire time yet
    chan.set_time(100 * US)
    a.send(_frame(0x050, 4))  # released while 0x100 is on the wire: waits, then beats the earlier 0x200
    chan.advance_to(500 * US)
    assert _drain(rx) == [(0x100, 135.0), (0x050, 230.0), (0x200, 305.0), (0x300, 440.0)]
    t = wire.timing
    assert t[0x100].delay_max == 0 and t[0x050].delay_max == pytest.approx(35 * US)  # 100 -> 135 us
    assert t[0x200].delay_max == pytest.approx(230 * US) and t[0x300].delay_max == pytest.approx(305 * US)
    assert t[0x300].latency_max == pytest.approx(440 * US) and t[0x300].late == 1  # beyond its 300 us deadline
    assert wire.busy_s == pytest.approx((135 + 95 + 75 + 135) * US)


def test_a_frame_on_the_wire_is_delivered_when_its_end_is_passed_and_starts_wait_for_the_tick(bus3):
    chan, (a, b, _, rx) = bus3
    chan.use_wire(WireModel(1_000_000))
    chan.set_time(0.0)
    a.send(_frame(0x200, 8))
    chan.advance_to(1000 * US)  # tick 1: the frame of tick 0 ended at 135 us
    assert _drain(rx) == [(0x200, 135.0)]
    chan.set_time(1000 * US)
    b.send(_frame(0x300, 8))
    chan.advance_to(1000 * US)  # the start at exactly 1000 us waits: the tick's other frames may compete
    a.send(_frame(0x100, 8))
    chan.advance_to(2000 * US)
    assert _drain(rx) == [(0x100, 1135.0), (0x300, 1270.0)]


def test_a_newer_frame_of_the_same_identifier_replaces_the_waiting_one_which_is_missed(bus3):
    chan, (a, b, _, rx) = bus3
    wire = WireModel(1_000_000)
    chan.use_wire(wire)
    chan.set_time(0.0)
    b.send(_frame(0x100, 8))
    a.send(_frame(0x300, 8))
    chan.set_time(50 * US)
    a.send(can.Message(arbitration_id=0x300, data=b"\x01" * 8, is_extended_id=False))  # the mailbox's newer frame
    chan.advance_to(1000 * US)
    got = []
    while (m := rx.recv(0)) is not None:
        got.append((m.arbitration_id, bytes(m.data)[:1], round(m.timestamp / US, 3)))
    assert got == [(0x100, b"\x00", 135.0), (0x300, b"\x01", 270.0)]
    assert wire.timing[0x300].missed == 1 and wire.timing[0x300].delivered == 1
    assert wire.timing[0x300].delay_max == pytest.approx(85 * US)  # the newer one, released at 50 us


def test_a_base_frame_beats_an_extended_one_with_the_same_leading_bits():
    assert priority(0x100, False) < priority(0x100 << 18, True) < priority((0x100 << 18) + 1, True)
    assert priority(0x0FF << 18, True) < priority(0x100, False)


def test_can_fd_frames_take_the_data_phase_at_the_data_bitrate(bus3):
    chan, (a, _, _, rx) = bus3
    chan.use_wire(WireModel(500_000, 2_000_000))
    chan.set_time(0.0)
    a.send(_frame(0x123, 64, fd=True))
    chan.advance_to(1e-3)
    assert _drain(rx) == [(0x123, 405.5)]


def test_untimed_identifiers_are_delivered_at_once(bus3):
    chan, (a, _, _, rx) = bus3
    chan.use_wire(WireModel(1_000_000, timed={0x100}))
    chan.set_time(0.0)
    a.send(_frame(0x100, 8))
    a.send(_frame(0x200, 8))  # the bench's own instrumentation: a channel of its own
    assert _drain(rx) == [(0x200, 0.0)]
    chan.advance_to(1e-3)
    assert _drain(rx) == [(0x100, 135.0)]


def test_bad_bitrates_are_refused():
    with pytest.raises(ValueError, match="`bitrate` must be bits per second > 0"):
        WireModel(0)
    with pytest.raises(ValueError, match="`data_bitrate`"):
        WireModel(500_000, -1)
