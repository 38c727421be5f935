"""A run killed mid-way leaves a readable log of everything up to the end."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from hil_common.codec import Codec

SCENARIO = """
name = "long"
clock = "lockstep"
[ecu]
Ts = 0.001
[[shift]]
command = "full"
T = 1.3
dwell = 0.2
[[shift]]
command = "full"
T = 1.3
dwell = 0.2
[[shift]]
command = "full"
T = 1.3
dwell = 0.2
"""


def _start(tmp_path: Path) -> tuple[subprocess.Popen, Path]:
    scenario = tmp_path / "long.toml"
    scenario.write_text(SCENARIO)
    logs = tmp_path / "logs"
    proc = subprocess.Popen([sys.executable, "-m", "bench.cli", "run", str(scenario), "--logs", str(logs),
                             "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL)
    return proc, logs


def _wait_for_log(logs: Path, min_lines: int, proc: subprocess.Popen, limit_s: float = 120.0) -> Path:
    """Wait (bounded) until the run has logged ``min_lines``; returns the log path."""
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        runs = list(logs.glob("*/bus.asc")) if logs.exists() else []
        if runs and sum(1 for _ in open(runs[0])) >= min_lines:
            return runs[0]
        assert proc.poll() is None, proc.stderr.read().decode()
        time.sleep(0.05)
    raise AssertionError("the run did not log enough frames in time")


def _decode_all(path: Path) -> int:
    codec = Codec()
    n = 0
    for msg in can.ASCReader(str(path)):
        mc = codec.by_id[msg.arbitration_id]
        mc.decode_cantools(bytes(msg.data))  # every frame decodes with cantools
        n += 1
    return n


def test_sigkill_leaves_a_readable_log(tmp_path):
    proc, logs = _start(tmp_path)
    log = _wait_for_log(logs, 3000, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait(30)
    assert _decode_all(log) >= 2990  # everything flushed before the kill (one tick may be in flight)
    assert (log.parent / "run.json").is_file()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_sigint_and_sigterm_end_the_run_cleanly_with_report(tmp_path, sig):
    proc, logs = _start(tmp_path)
    log = _wait_for_log(logs, 3000, proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err.decode()  # a run that did not complete does not pass
    text = log.read_text()
    assert text.rstrip().endswith("End TriggerBlock")
    assert _decode_all(log) >= 3000
    metrics = json.loads((log.parent / "metrics.json").read_text())
    assert metrics["run"]["status"] == "interrupted" and not metrics["passed"]
    assert (log.parent / "junit.xml").is_file() and (log.parent / "summary.md").is_file()
