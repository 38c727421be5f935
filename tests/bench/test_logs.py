"""The log layer (``bench.logs``): any tool's bus log in, the bench's frames out, nothing dropped silently.

A short lockstep run gives the reference frames (its ``bus.asc`` read by the recorder's strict
reader); the same frames written by the bench (ASC, BLF, MF4), by python-can's writers (candump
``-L`` form, ASC, BLF, TRC: what ``python -m can.logger`` writes) and in CANoe's ASC form must
come back identical, and a log cut short or damaged in each format's own way must be called
incomplete with the time up to which it is good.
"""

from __future__ import annotations

import re
import struct

import can
import pytest

from bench.logs import lockstep_times, read_log, read_run_log
from bench.orchestrator import Orchestrator, RunOptions
from bench.recorder import Frame, read_bus_log
from bench.scenario import from_dict
from hil_common.bus import embedded_settings
from hil_common.codec import Codec
from hil_common.errors import ConfigError
import foreign_logs as foreign

CODEC = Codec()
SYNC_IDS = {CODEC[n].frame_id for n in ("LOCKSTEP_SYNC", "LOCKSTEP_ACK_PLANT", "LOCKSTEP_ACK_ECU")}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    scenario = from_dict({"name": "short", "lead_in": 0.05, "ecu": {"Ts": 0.002},
                          "shift": [{"command": "full", "T": 0.25, "dwell": 0.05}]})
    frames: list = []
    orchestrator = Orchestrator(scenario, embedded_settings(), RunOptions(logs_dir=tmp_path_factory.mktemp("logs"),
                                                                          frame_sinks=(frames.append,)))
    result = orchestrator.run()
    assert result.passed
    result.frames = frames  # the frames as the live metrics were handed them
    result.scenario_tick_s = scenario.lockstep_tick_s
    return result


@pytest.fixture(scope="module")
def own(run):
    """The run's frames at its virtual times (as the bench computes them: what the live metrics used)."""
    return run.frames


@pytest.fixture(scope="module")
def reference(run):
    """The run's frames as a run with node processes puts them on a shared bus (with its sync frames)."""
    return foreign.with_lockstep_syncs(run.frames, run.scenario_tick_s)


@pytest.fixture(scope="module")
def as_logged(run):
    """The run's frames at the times its ASC log writes (to the microsecond)."""
    return read_bus_log(run.run_dir / "bus.asc").frames


def _key(frames):
    return [(f.t, f.arbitration_id, f.data) for f in frames]


@pytest.mark.parametrize("name", ["bus.asc", "bus.blf", "bus.mf4"])
def test_the_runs_own_logs_give_its_frames(run, own, as_logged, name):
    log = read_log(run.run_dir / name)  # the bench hosted the nodes: no sync frames, the virtual times logged
    assert log.complete and log.problem is None and log.time_base == "log" and log.channel == "1"
    assert _key(log.frames) == _key(as_logged)
    assert [(f.arbitration_id, f.data) for f in log.frames] == [(f.arbitration_id, f.data) for f in own]
    assert max(abs(a.t - b.t) for a, b in zip(log.frames, own)) < 0.6e-6  # to the microsecond
    on_ticks = read_run_log(run.run_dir, tick_s=run.scenario_tick_s)  # the run folder's: back on the ticks
    assert on_ticks.time_base == "lockstep" and _key(on_ticks.frames) == _key(own)
    assert log.not_used == {"error_frames": 0, "remote_frames": 0, "other_channels": {}, "extended_ids": {}}
    assert log.start is not None and log.start.year > 2000


def test_the_run_folder_log_is_read_with_the_recorders_line_checks(run, as_logged):
    log = read_run_log(run.run_dir)
    assert log.path.name == "bus.asc" and log.complete and _key(log.frames) == _key(as_logged)


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf", ".trc"])
def test_logs_written_by_python_cans_writers_give_the_same_frames(run, reference, tmp_path, suffix):
    path = foreign.write_with_python_can(tmp_path / f"capture{suffix}", foreign.messages(reference, foreign.EPOCH))
    log = read_log(path)
    assert log.complete, log.problem
    assert _key(log.frames) == _key(reference)
    by_log_time = read_log(path, time_base="log").frames  # from the log's start (the first frame), to the microsecond
    assert [round(f.t, 6) for f in by_log_time] == [round(f.t, 6) for f in reference]


def test_a_candump_capture_in_wall_clock_time_is_timed_by_the_lockstep_ticks(reference, tmp_path):
    """What candump -L records of a lockstep run: the frames in bus order, at wall-clock times."""
    path = foreign.write_candump(tmp_path / "capture.log", foreign.messages(reference, foreign.EPOCH, wall_clock=True))
    log = read_log(path)
    assert log.time_base == "lockstep" and log.channel == "vcan0" and log.complete
    assert _key(log.frames) == _key(reference)  # the bench's own requests sit on the tick they were sent for
    wall = read_log(path, time_base="log").frames
    assert len(wall) == len(reference) and [f.t for f in wall] != [f.t for f in reference]  # its own clock


@pytest.mark.parametrize("epoch", [0.0, 12_345.678901, foreign.EPOCH])
def test_a_candump_log_of_any_epoch_gives_the_same_times_to_the_microsecond(reference, tmp_path, epoch):
    frames = [f for f in reference if f.arbitration_id not in SYNC_IDS]  # a logger filtered to the application
    log = read_log(foreign.write_candump(tmp_path / "x.log", foreign.messages(frames, epoch)))
    assert log.time_base == "log"
    assert [(round(f.t, 6), f.arbitration_id, f.data) for f in log.frames] == \
        [(round(f.t - frames[0].t, 6), f.arbitration_id, f.data) for f in frames]
    text_times = [line.split(")")[0][1:] for line in (tmp_path / "x.log").read_text().splitlines()]
    first = float(text_times[0])
    assert log.frames[5].t == float(f"{float(text_times[5]) - first:.6f}")  # exact, not epoch + t - epoch


def test_a_candump_line_damaged_ends_the_good_part(reference, tmp_path):
    path = foreign.write_candump(tmp_path / "x.log", foreign.messages(reference, foreign.EPOCH))
    lines = path.read_text().splitlines()
    lines[300] = lines[300][:-9]  # a payload with an odd number of digits
    path.write_text("\n".join(lines) + "\n")
    log = read_log(path)
    assert not log.complete and log.problem == "line 301 is damaged"
    assert _key(log.frames) == _key(reference[:300]) and log.good_until == reference[299].t
    path.write_text("\n".join(lines[:200]) + "\n" + lines[200][:15])  # the logger killed mid-line
    log = read_log(path)
    assert log.problem == "line 201 is cut short" and len(log.frames) == 200


def test_candump_error_remote_extended_and_other_interface_frames_are_counted(reference, tmp_path):
    msgs = foreign.messages(reference[:50], foreign.EPOCH)
    extra = [can.Message(timestamp=foreign.EPOCH, is_error_frame=True, channel="vcan0"),
             can.Message(timestamp=foreign.EPOCH, arbitration_id=0x100, is_remote_frame=True, is_extended_id=False,
                         channel="vcan0"),
             can.Message(timestamp=foreign.EPOCH, arbitration_id=0x100, data=bytes(8), is_extended_id=True,
                         channel="vcan0"),
             can.Message(timestamp=foreign.EPOCH, arbitration_id=0x100, data=bytes(8), is_extended_id=False,
                         channel="can1")]
    path = foreign.write_candump(tmp_path / "x.log", msgs[:10] + extra + msgs[10:])
    with pytest.raises(ConfigError, match=r"can1 \(1 frames\), vcan0 \(53 frames\).*--log-channel"):
        read_log(path)
    with pytest.raises(ConfigError, match="`--log-channel` must be a channel of .*can1, vcan0"):
        read_log(path, channel="can9")
    log = read_log(path, channel="vcan0")
    assert log.not_used == {"error_frames": 1, "remote_frames": 1, "other_channels": {"can1": 1},
                            "extended_ids": {"0x00000100": 1}}
    assert _key(log.frames) == _key(reference[:50])


def test_a_canoe_asc_with_its_header_events_and_two_channels(reference, tmp_path):
    msgs = foreign.messages(reference, 0.0)
    msgs.insert(40, can.Message(timestamp=msgs[40].timestamp, is_error_frame=True, channel=0))
    msgs.insert(41, can.Message(timestamp=msgs[41].timestamp, arbitration_id=0x120, is_remote_frame=True, dlc=4))
    other = [can.Message(timestamp=0.01 * k, arbitration_id=0x7E0, data=bytes(8)) for k in range(5)]
    path = tmp_path / "canoe.asc"
    path.write_bytes(foreign.canoe_asc(msgs, extra_channel=other))
    with pytest.raises(ConfigError, match="1 .* 2 .*--log-channel"):
        read_log(path)
    log = read_log(path, channel="1")
    assert log.complete, log.problem
    assert _key(log.frames) == _key(reference)
    assert log.not_used == {"error_frames": 1, "remote_frames": 1, "other_channels": {"2": 5}, "extended_ids": {}}
    assert log.events["Start of measurement"] == 1 and log.events["CAN 1 Status"] == 1
    assert log.events["Statistic"] > 0 and log.events["TxRq"] == sum(not m.is_rx for m in msgs[:40] + msgs[42:])
    assert log.start.isoformat().startswith("2025-12-11")


def test_a_canoe_asc_with_relative_timestamps(reference, tmp_path):
    path = tmp_path / "relative.asc"
    path.write_bytes(foreign.canoe_asc(foreign.messages(reference, 0.0), relative=True))
    log = read_log(path, time_base="log")
    assert log.complete
    assert [(round(f.t, 6), f.arbitration_id) for f in log.frames] == [(round(f.t, 6), f.arbitration_id)
                                                                        for f in reference]


def _frame_line(lines, at=300):
    """The index of the first received frame's line from ``at`` on (a TxRq line is an event, not a frame)."""
    return next(k for k in range(at, len(lines)) if " Rx " in lines[k])


@pytest.mark.parametrize("damage", [
    (lambda lines: (lines[:-1], "without End TriggerBlock")),
    (lambda lines: (lines[:(k := _frame_line(lines))] + [re.sub(r" d (\d) ", r" d \1 00 ", lines[k])] + lines[k + 1:],
                    f"line {k + 1} is damaged")),
    (lambda lines: (lines[:300] + [" 0.0301 1  100"] + lines[301:], "line 301 is damaged")),
    (lambda lines: (lines + ["   9.000000 1  100             Rx   d 1 00"], "follows End TriggerBlock")),
])
def test_an_asc_of_another_tool_cut_or_damaged_is_incomplete(reference, tmp_path, damage):
    lines = foreign.canoe_asc(foreign.messages(reference, 0.0)).decode().split("\r\n")[:-1]
    damaged, problem = damage(lines)
    path = tmp_path / "x.asc"
    path.write_text("\n".join(damaged) + "\n")
    log = read_log(path)
    assert not log.complete and problem in log.problem
    assert 0 < len(log.frames) <= len(reference)


def test_an_asc_without_trigger_blocks_has_no_end_marker_to_miss(reference, tmp_path):
    """can-utils' log2asc writes no Begin/End Triggerblock: such a log is whole when every line is."""
    body = "".join(f"{f.t:11.6f} 1  {f.arbitration_id:X}  Rx   d {len(f.data)} {f.data.hex(' ').upper()}\n"
                   for f in reference)
    path = tmp_path / "log2asc.asc"
    path.write_text("date Thu Dec 11 17:48:20 2025\nbase hex  timestamps absolute\nno internal events logged\n" + body)
    log = read_log(path)
    assert log.complete and _key(log.frames) == _key(reference)


def test_a_blf_cut_short_or_never_closed_is_incomplete(run, as_logged, tmp_path):
    reference = as_logged
    raw = (run.run_dir / "bus.blf").read_bytes()
    cut = tmp_path / "cut.blf"
    cut.write_bytes(raw[:len(raw) // 2])
    log = read_log(cut)
    assert not log.complete and "cut short" in log.problem
    assert 0 < len(log.frames) < len(reference) and _key(log.frames) == _key(reference[:len(log.frames)])
    assert log.good_until == log.frames[-1].t
    open_header = bytearray(raw)
    struct.pack_into("<Q", open_header, 16, 144)  # the file size python-can writes before the file is closed
    unclosed = tmp_path / "unclosed.blf"
    unclosed.write_bytes(bytes(open_header))
    assert "never completed" in read_log(unclosed).problem
    damaged = bytearray(raw)
    damaged[len(raw) // 2:len(raw) // 2 + 64] = bytes(64)  # zeros in the middle of a container's zlib data
    bad = tmp_path / "damaged.blf"
    bad.write_bytes(bytes(damaged))
    log = read_log(bad)
    assert not log.complete and "damaged" in log.problem and len(log.frames) < len(reference)


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # asammdf's __del__ after a failed open
def test_an_mf4_that_does_not_open_or_was_never_finalised_is_incomplete(run, tmp_path):
    raw = (run.run_dir / "bus.mf4").read_bytes()
    for name, data, problem in (("garbage.mf4", b"MDF     4.10    " + bytes(200), "does not open"),
                                ("other.mf4", b"PK\x03\x04" + bytes(100), "not an ASAM MDF file"),
                                ("empty.mf4", b"", "empty"),
                                ("unfinished.mf4", b"UnFinMF " + raw[8:], "not finalised")):
        (tmp_path / name).write_bytes(data)
        log = read_log(tmp_path / name)
        assert not log.complete and problem in log.problem, (name, log.problem)


def test_a_trc_line_damaged_ends_the_good_part(reference, tmp_path):
    path = foreign.write_with_python_can(tmp_path / "x.trc", foreign.messages(reference, foreign.EPOCH))
    lines = path.read_text().splitlines()
    first = next(k for k, line in enumerate(lines) if not line.startswith(";"))
    lines[first + 100] = lines[first + 100][:40]  # the data bytes cut off
    path.write_text("\n".join(lines) + "\n")
    log = read_log(path)
    assert not log.complete and f"line {first + 101}" in log.problem
    assert _key(log.frames) == _key(reference[:100])


def test_bad_inputs_are_named(run, tmp_path):
    with pytest.raises(ConfigError, match="`--log` must be a bus log: .asc"):
        read_log(tmp_path / "x.csv")
    with pytest.raises(ConfigError, match="does not exist"):
        read_log(tmp_path / "missing.blf")
    with pytest.raises(ConfigError, match="bus.asc"):
        read_run_log(tmp_path)


def test_two_lockstep_runs_in_one_log_are_refused(reference):
    twice = reference + [Frame(f.t + 10.0, f.arbitration_id, f.data, f.is_rx) for f in reference]
    with pytest.raises(ConfigError, match="more than one lockstep run"):
        lockstep_times(twice)
