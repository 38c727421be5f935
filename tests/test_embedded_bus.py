"""The embedded bus: a python-can interface of its own, as safe as ``virtual`` (isolation, order, no loss)."""

from __future__ import annotations

import copy
import subprocess
import sys
import threading
import uuid
from importlib.metadata import entry_points

import can
import pytest

from hil_common.bus import EMBEDDED_INTERFACE, embedded_settings, open_bus
from hil_common.embedded_bus import INTERFACE, EmbeddedBus, SharedFrame, channel, channel_of


@pytest.fixture
def buses():
    opened = []

    def make(chan, **kw):
        bus = can.Bus(interface=INTERFACE, channel=chan, **kw)
        opened.append(bus)
        return bus

    yield make
    for bus in opened:
        bus.shutdown()


def _chan() -> str:
    return f"test-{uuid.uuid4().hex}"


def test_it_is_a_python_can_interface_registered_by_entry_point():
    names = {ep.name: ep.value for ep in entry_points(group="can.interface")}
    assert names[INTERFACE] == "hil_common.embedded_bus:EmbeddedBus"
    assert EMBEDDED_INTERFACE == INTERFACE  # the bench's default bus
    assert embedded_settings().interface == INTERFACE
    # a process that never imported the bench finds it through python-can alone (its tools do the same)
    code = ("import can; b = can.Bus(interface='clutch-embedded', channel='c'); c = can.Bus(interface='clutch-embedded', "
            "channel='c'); b.send(can.Message(arbitration_id=0x123, data=[1, 2], is_extended_id=False)); "
            "m = c.recv(1); print(type(b).__name__, hex(m.arbitration_id), bytes(m.data).hex()); b.shutdown(); c.shutdown()")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["EmbeddedBus", "0x123", "0102"]


def test_python_can_configuration_names_it_like_any_interface(tmp_path):
    from hil_common.bus import resolve_settings

    config = tmp_path / "can.ini"
    config.write_text(f"[default]\ninterface = {INTERFACE}\nchannel = from-file\n")
    settings = resolve_settings({}, config_file=str(config))
    assert settings.interface == INTERFACE and settings.is_embedded
    bus = open_bus(settings)
    try:
        assert isinstance(bus, EmbeddedBus) and bus.channel_info.endswith("from-file")
    finally:
        bus.shutdown()


def test_a_receiver_cannot_alter_what_another_receives(buses):
    name = _chan()
    sender, a, b = buses(name), buses(name), buses(name)
    sent = can.Message(arbitration_id=0x10, data=bytearray([1, 2, 3, 4]), is_extended_id=False)
    sender.send(sent)
    sent.data[0] = 0xFF  # the sender re-uses its message after sending: nobody sees it
    sent.arbitration_id = 0x7FF
    got_a, got_b = a.recv(0), b.recv(0)
    assert isinstance(got_a, SharedFrame)
    for attribute, value in (("data", b"\x00"), ("arbitration_id", 1), ("timestamp", 0.0), ("is_rx", False),
                             ("dlc", 1), ("channel", "x")):
        with pytest.raises(AttributeError, match="cannot be changed"):
            setattr(got_a, attribute, value)
    with pytest.raises(TypeError):
        got_a.data[0] = 0  # bytes: no item assignment
    with pytest.raises(AttributeError):
        del got_a.data
    mine = copy.copy(got_a)  # what a receiver that must change a frame does
    mine.data[1] = 0xEE
    mine.arbitration_id = 0x11
    assert bytes(got_b.data) == b"\x01\x02\x03\x04" and got_b.arbitration_id == 0x10
    assert bytes(got_a.data) == b"\x01\x02\x03\x04"
    assert type(mine) is can.Message and mine.equals(got_b, timestamp_delta=None) is False


def test_order_timestamps_and_own_messages(buses):
    name = _chan()
    x, y = buses(name, receive_own_messages=True), buses(name)
    chan = channel_of(x)
    assert chan is channel(name) and chan is channel_of(y)
    chan.set_time(1.5)
    for k in range(5):
        (x if k % 2 else y).send(can.Message(arbitration_id=k, data=[k], is_extended_id=False))
    got = []
    while (m := x.recv(0)) is not None:
        got.append((m.arbitration_id, m.is_rx, m.timestamp, m.channel))
    assert got == [(k, k % 2 == 0, 1.5, name) for k in range(5)]  # own frames echoed as Tx, in send order
    assert [y.recv(0).arbitration_id for _ in range(2)] == [1, 3] and y.recv(0) is None
    assert chan.frames_sent == 5


def test_filters_and_frame_checks(buses):
    name = _chan()
    tx, rx = buses(name), buses(name, can_filters=[{"can_id": 0x20, "can_mask": 0x7FF, "extended": False}])
    for fid in (0x10, 0x20, 0x30):
        tx.send(can.Message(arbitration_id=fid, data=[0], is_extended_id=False))
    assert rx.recv(0).arbitration_id == 0x20 and rx.recv(0) is None
    with pytest.raises(can.CanOperationError, match="at most 8"):
        tx.send(can.Message(arbitration_id=1, data=bytes(9), is_extended_id=False))
    with pytest.raises(can.CanOperationError, match="classic handle"):
        tx.send(can.Message(arbitration_id=1, data=bytes(12), is_fd=True, is_extended_id=False))
    fd = buses(name, fd=True)
    with pytest.raises(can.CanOperationError, match="not a CAN FD frame length"):
        fd.send(can.Message(arbitration_id=1, data=bytes(9), is_fd=True, is_extended_id=False))
    fd.send(can.Message(arbitration_id=0x20, data=bytes(range(12)), is_fd=True, is_extended_id=False))
    assert bytes(rx.recv(0).data) == bytes(range(12))
    tx.shutdown()
    with pytest.raises(can.CanOperationError, match="shut down"):
        tx.send(can.Message(arbitration_id=1, data=[], is_extended_id=False))


def test_a_blocking_receive_wakes_when_a_frame_arrives_and_times_out_otherwise(buses):
    name = _chan()
    tx, rx = buses(name), buses(name)
    assert rx.recv(0.02) is None
    got = []
    thread = threading.Thread(target=lambda: got.append(rx.recv(30)))
    thread.start()
    tx.send(can.Message(arbitration_id=7, data=[7], is_extended_id=False))
    thread.join(30)
    assert got and got[0].arbitration_id == 7


def test_many_threads_lose_nothing_and_every_receiver_sees_one_order(buses):
    name = _chan()
    senders = [buses(name) for _ in range(4)]
    receivers = [buses(name) for _ in range(3)]

    def blast(k, bus):
        for n in range(500):
            bus.send(can.Message(arbitration_id=k, data=n.to_bytes(2, "big"), is_extended_id=False))

    threads = [threading.Thread(target=blast, args=(k, b)) for k, b in enumerate(senders)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    orders = []
    for r in receivers:
        frames = []
        while (m := r.recv(0)) is not None:
            frames.append((m.arbitration_id, bytes(m.data)))
        orders.append(frames)
    assert len(orders[0]) == 2000 and orders[0] == orders[1] == orders[2]
    for k in range(4):  # each sender's frames in its own order
        mine = [int.from_bytes(d, "big") for i, d in orders[0] if i == k]
        assert mine == list(range(500))


def test_the_channel_goes_away_with_its_last_handle():
    name = _chan()
    a = can.Bus(interface=INTERFACE, channel=name)
    b = can.Bus(interface=INTERFACE, channel=name)
    assert {"interface": INTERFACE, "channel": name} in EmbeddedBus._detect_available_configs()
    a.shutdown()
    assert channel(name) is not None
    b.shutdown()
    assert channel(name) is None
