"""Frame timing: worst-case frame lengths against hand-computed values, wire times, arbitration."""

import pytest

from hil_common.bus_timing import (FrameBits, PeriodicFrame, Release, arbitrate, fd_length, frame_bits,
                                   reaction_latencies, wire_time)
from hil_common.busload import frame_bits_worst_case, lowest_bitrate, periodic_frames, periods_for_sampling


@pytest.mark.parametrize("n, extended, bits", [
    # base id: SOF..CRC = 1+11+1+1+1+4+8n+15 = 34+8n stuffable, +13 (CRC delim, ACK 2, EOF 7, IFS 3)
    (0, False, 47 + 33 // 4),        # 55
    (4, False, 47 + 32 + 65 // 4),   # 95
    (8, False, 47 + 64 + 97 // 4),   # 135
    # extended id: SOF..CRC = 1+11+1+1+18+1+2+4+8n+15 = 54+8n
    (8, True, 67 + 64 + 117 // 4),   # 160
])
def test_classic_frame_lengths(n, extended, bits):
    assert frame_bits(n, extended=extended) == FrameBits(bits)
    assert frame_bits_worst_case(n, extended) == bits


def test_can_fd_frame_lengths_by_hand():
    # base id, 8 bytes, bit rate switch. Nominal: SOF..BRS 17 bits + 4 stuff (floor(16/4)) + ACK, ACK delim,
    # EOF 7, IFS 3 = 33. Data: ESI 1 + DLC 4 + 64 + stuff count 4 + CRC-17 + 6 fixed stuff + CRC delim 1 = 97,
    # plus the dynamic stuff bits of SOF..data (floor((17+5+64-1)/4) = 21) not in the arbitration phase (21-4).
    assert frame_bits(8, fd=True) == FrameBits(33, 97 + 17)
    # 64 bytes: CRC-21 with 7 fixed stuff bits; dynamic stuff floor((17+5+512-1)/4) = 133
    assert frame_bits(64, fd=True) == FrameBits(33, 5 + 512 + 4 + 21 + 7 + 1 + 133 - 4)
    # without bit rate switch everything is at the nominal bitrate
    assert frame_bits(8, fd=True, brs=False) == FrameBits(33 + 114)
    assert fd_length(9) == 12 and fd_length(8) == 8 and frame_bits(9, fd=True) == frame_bits(12, fd=True)
    with pytest.raises(ValueError, match="0..8"):
        frame_bits(9)
    with pytest.raises(ValueError, match="0..64"):
        frame_bits(65, fd=True)


def test_wire_times():
    assert wire_time(frame_bits(8), 1e6) == pytest.approx(135e-6)
    assert wire_time(frame_bits(8), 500e3) == pytest.approx(270e-6)
    assert wire_time(frame_bits(8, fd=True), 1e6, 2e6) == pytest.approx(33e-6 + 57e-6)
    with pytest.raises(ValueError, match="data_bitrate"):
        wire_time(frame_bits(8, fd=True), 1e6)
    with pytest.raises(ValueError, match="bitrate"):
        wire_time(frame_bits(8), 0)


def test_arbitration_lowest_id_first_and_never_preempted():
    sent = arbitrate([Release(0.0, 0x200, 1.0, "low"), Release(0.0, 0x100, 1.0, "high"),
                      Release(0.5, 0x050, 1.0, "urgent")])
    # at 0 the higher priority wins; "urgent" arrives while "high" is on the wire and waits for it,
    # then beats "low", which has waited since 0
    assert [(t.tag, t.start, t.end) for t in sent] == [("high", 0.0, 1.0), ("urgent", 1.0, 2.0), ("low", 2.0, 3.0)]
    assert sent[2].latency == 3.0


def test_reaction_latency_of_the_control_loop_at_1_mbit():
    frames = periodic_frames(periods_for_sampling(1e-3), 1e6)
    command = next(f for f in frames if f.name == "VALVE_COMMAND")
    others = [f for f in frames if f.name != "VALVE_COMMAND"]
    latency = reaction_latencies(others, "SENSOR_FRAME", command, 0.02)
    # SENSOR_FRAME (8 bytes, 135 us) has the highest id due; the command (4 bytes, 95 us) then beats
    # ECU_STATUS and the truth frames released with the sensor frame
    assert latency == pytest.approx([230e-6] * 21)
    # a lower-priority frame already on the wire delays the sensor frame by what is left of it
    sent = arbitrate([Release(0.0, 0x300, 135e-6, "early"), Release(10e-6, 0x100, 135e-6, "sensor")])
    assert sent[1].latency == pytest.approx(125e-6 + 135e-6)


def test_reaction_needs_a_periodic_trigger():
    frame = PeriodicFrame("SENSOR_FRAME", 0x100, 135e-6, 1e-3)
    with pytest.raises(ValueError, match="trigger"):
        reaction_latencies([frame], "NOPE", frame, 0.01)


def test_overload_is_an_error_and_the_lowest_bitrate_figure():
    frames = periodic_frames(periods_for_sampling(0.2e-3), 1e6)
    command = next(f for f in frames if f.name == "VALVE_COMMAND")
    # docs/model.md / the issue-2 table: 67.5 + 47.5 + 13.5 + 2 x 13.5 + 1.35 = 156.85% at Ts = 0.2 ms
    with pytest.raises(ValueError, match=r"overloaded: the frames need 156\.[89]%"):
        reaction_latencies([f for f in frames if f != command], "SENSOR_FRAME", command, 0.01)
    # SENSOR + VALVE at 1 ms: (135 + 95) bits per ms
    assert lowest_bitrate({"SENSOR_FRAME": 1e-3, "VALVE_COMMAND": 1e-3}) == pytest.approx(230e3)
    assert lowest_bitrate({"SENSOR_FRAME": 1e-3, "VALVE_COMMAND": 1e-3}, max_load=0.5) == pytest.approx(460e3)
