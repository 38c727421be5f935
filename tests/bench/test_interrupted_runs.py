"""A run killed or interrupted mid-way: what is left, and what the exit status says.

The scenario passes its own thresholds when it is left alone (the first test shows it), so an
interrupted run's exit status (130 for SIGINT, 143 for SIGTERM) can only come from the signal.
The waits count frames (complete lines of the log), not lines; every child is killed if a wait
runs out.
"""

import contextlib
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import can

from log_readers import blf_relative
import pytest

from bench.orchestrator import Orchestrator, RunOptions
from bench.recorder import read_bus_log
from bench.scenario import parse_toml, from_dict
from hil_common.bus import embedded_settings
from hil_common.codec import Codec

# Two long shifts at Ts = 1 ms: about 4 s of virtual time; paced at 2x real time when run by the CLI,
# so that a signal sent once 3000 frames are logged lands well inside the run on any machine.
SCENARIO = """
name = "long"
clock = "lockstep"
[ecu]
Ts = 0.001
[thresholds]
rms_error = 1.0e-3
max_error = 2.0e-3
opening_time = 0.8
closing_time = 1.0
traction_interruption = 1.2
[[shift]]
command = "full"
T = 1.3
dwell = 0.2
[[shift]]
command = "full"
T = 1.3
dwell = 0.2
"""
FRAMES_BEFORE_SIGNAL = 3000
END_BOUND_S = 60.0  #: an interrupted run must have ended (folder written) within this


def test_the_scenario_passes_when_left_alone(tmp_path):
    result = Orchestrator(from_dict(parse_toml(SCENARIO, "long")), embedded_settings(),
                          RunOptions(logs_dir=tmp_path)).run()
    assert result.status == "completed" and result.passed, result.metrics["verdicts"]


@contextlib.contextmanager
def _bench_run(tmp_path: Path):
    """The CLI running SCENARIO in a child process; killed on the way out whatever happens."""
    scenario = tmp_path / "long.toml"
    scenario.write_text(SCENARIO)
    logs = tmp_path / "logs"
    proc = subprocess.Popen([sys.executable, "-m", "bench.cli", "run", str(scenario), "--logs", str(logs),
                             "--no-dashboard", "--pace", "2"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL)
    try:
        yield proc, logs
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)


def _wait_for_frames(logs: Path, frames: int, proc: subprocess.Popen, limit_s: float = 120.0) -> Path:
    """Wait (bounded) until the run's log holds ``frames`` complete frames; returns the log path."""
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        runs = list(logs.glob("*/bus.asc")) if logs.exists() else []
        if runs and len(read_bus_log(runs[0]).frames) >= frames:
            return runs[0]
        assert proc.poll() is None, proc.stderr.read().decode()
        time.sleep(0.05)
    raise AssertionError(f"the run did not log {frames} frames within {limit_s} s")


def _decode_all(path: Path) -> list:
    codec = Codec()
    frames = list(can.ASCReader(str(path)))
    for msg in frames:
        codec.by_id[msg.arbitration_id].decode_cantools(bytes(msg.data))  # every frame decodes with cantools
    return frames


def test_sigkill_leaves_a_readable_log_that_report_calls_incomplete(tmp_path):
    with _bench_run(tmp_path) as (proc, logs):
        log = _wait_for_frames(logs, FRAMES_BEFORE_SIGNAL, proc)
        seen = len(read_bus_log(log).frames)
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    reading = read_bus_log(log)
    assert not reading.complete and reading.good_until is not None
    assert len(reading.frames) >= seen  # everything flushed before the kill is there
    assert len(_decode_all(log)) >= len(reading.frames)
    assert (log.parent / "run.json").is_file() and not (log.parent / "bus.blf").exists()  # README: no BLF then
    report = subprocess.run([sys.executable, "-m", "bench.cli", "report", str(log.parent)], capture_output=True,
                            text=True, stdin=subprocess.DEVNULL, timeout=300)
    assert report.returncode == 4, report.stderr  # incomplete: no verdict
    assert "incomplete" in report.stderr and f"t = {reading.good_until:.6f} s" in report.stderr
    metrics = json.loads((log.parent / "metrics.json").read_text())
    assert metrics["run"]["status"] == "incomplete" and not metrics["passed"]
    assert metrics["log"]["good_until"] == pytest.approx(reading.good_until) and metrics["frames"] == len(reading.frames)
    junit = (log.parent / "junit.xml").read_text()
    assert "<error" in junit and "<failure" not in junit


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_sigint_and_sigterm_end_the_run_cleanly_with_report(tmp_path, sig):
    with _bench_run(tmp_path) as (proc, logs):
        log = _wait_for_frames(logs, FRAMES_BEFORE_SIGNAL, proc)
        sent = time.monotonic()
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=END_BOUND_S)
        ended_after = time.monotonic() - sent
    assert proc.returncode == 128 + sig, err.decode()  # not 0 or 1: the scenario passes when left alone
    assert ended_after < END_BOUND_S
    reading = read_bus_log(log)
    assert reading.complete, reading.problem
    asc = _decode_all(log)
    blf = blf_relative(log.parent / "bus.blf")
    metrics = json.loads((log.parent / "metrics.json").read_text())
    assert len(asc) == len(blf) == metrics["frames"] >= FRAMES_BEFORE_SIGNAL  # the same frames, every log
    assert [(m.arbitration_id, bytes(m.data), round(m.timestamp, 6)) for m in asc] == \
        [(m.arbitration_id, bytes(m.data), round(m.timestamp, 6)) for m in blf]
    # hosted nodes get their time without frames: no sync at all, so no STOP either (tests/vcan has one)
    assert Codec()["LOCKSTEP_SYNC"].frame_id not in {m.arbitration_id for m in asc}
    assert metrics["run"]["status"] == "interrupted" and not metrics["passed"]
    junit = (log.parent / "junit.xml").read_text()
    assert "<error" in junit and "<failure" not in junit
    assert "interrupted" in (log.parent / "summary.md").read_text()
    assert signal.Signals(sig).name in err.decode()
