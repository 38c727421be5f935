"""A ``candump -L`` capture of a run with node processes on vcan0 gives the run's own verdicts.

can-utils' candump records every frame on the wire at its kernel time; the run is lockstep, so
those are wall-clock times of a run that followed virtual time. ``clutch-bench report --log
capture.log --scenario FILE`` times the frames by the LOCKSTEP_SYNC frames among them and must
give the figures and verdicts the bench computed from its own log, frame for frame.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bench.logs import read_log, read_run_log
from raw_sockets import wait_until_listening

pytestmark = pytest.mark.vcan

SCENARIO = """
name = "vcan-candump"
clock = "lockstep"
lead_in = 0.02
[plant]
sensor_period = 0.005
truth_period = 0.005
[ecu]
Ts = 0.005
status_period = 0.005
[[shift]]
command = "full"
T = 0.5
dwell = 0.1
[[shift]]
command = "open"
T = 0.3
dwell = 0.1
"""


def _cli(*args) -> list[str]:
    return [sys.executable, "-m", "bench.cli", *map(str, args)]


@pytest.fixture(scope="module")
def captured_run(tmp_path_factory, vcan_channel) -> tuple[Path, Path, Path]:
    """(run folder, candump -L capture, scenario file) of one run of the three node processes."""
    tmp = tmp_path_factory.mktemp("candump-run")
    scenario = tmp / "vcan-candump.toml"
    scenario.write_text(SCENARIO)
    capture = tmp / "capture.log"
    with open(capture, "w") as out:
        # a 4 MiB receive buffer (SO_RCVBUFFORCE: root in the VM): a candump that the guest's busy
        # processes keep off the CPU for a while must not lose frames to a full socket queue
        candump = subprocess.Popen(["candump", "-L", "-r", str(4 << 20), vcan_channel], stdout=out,
                                   stdin=subprocess.DEVNULL)
        try:
            wait_until_listening()
            proc = subprocess.run(_cli("run", scenario, "--logs", tmp / "logs", "--no-dashboard", "--interface",
                                       "socketcan", "--channel", vcan_channel),
                                  capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=900)
            runs = sorted((tmp / "logs").glob("*/metrics.json"))
            if runs and proc.returncode == 0:  # else the assertion below says what the run printed
                _wait_for_lines(capture, len(read_run_log(runs[0].parent).frames), limit_s=60.0)
        finally:
            candump.send_signal(signal.SIGINT)
            candump.wait(30)
    assert runs and proc.returncode == 0, f"exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    return runs[0].parent, capture, scenario


def _wait_for_lines(path: Path, count: int, limit_s: float) -> None:
    """Until candump has written ``count`` lines (the run's frames; at most ``limit_s``): SIGINT ends it
    without reading what is still queued on its socket."""
    end = time.monotonic() + limit_s
    while time.monotonic() < end and path.read_bytes().count(b"\n") < count:
        time.sleep(0.1)


def _first_difference(theirs: list, ours: list) -> str:
    """Where two frame lists part: counts, the first index that differs and the frames around it."""
    k = next((i for i, (a, b) in enumerate(zip(theirs, ours)) if a != b), min(len(theirs), len(ours)))
    return (f"candump {len(theirs)} frames, the bench {len(ours)}; first difference at {k}: "
            f"candump {theirs[k:k + 3]}, the bench {ours[k:k + 3]}")


def test_the_candump_capture_holds_the_runs_frames_at_its_ticks(captured_run):
    run_dir, capture, _ = captured_run
    ours, theirs = read_run_log(run_dir), read_log(capture)
    assert theirs.complete and theirs.format == "candump -L" and theirs.time_base == "lockstep"
    theirs_frames = [(f.t, f.arbitration_id, f.data) for f in theirs.frames]
    ours_frames = [(f.t, f.arbitration_id, f.data) for f in ours.frames]
    assert theirs_frames == ours_frames, _first_difference(theirs_frames, ours_frames)


def test_report_from_the_candump_capture_gives_the_runs_verdicts(captured_run, tmp_path):
    run_dir, capture, scenario = captured_run
    proc = subprocess.run(_cli("report", "--log", capture, "--scenario", scenario, "--out", tmp_path / "report"),
                          capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=600)
    assert proc.returncode == 0, f"{proc.stdout}\n{proc.stderr}"
    run = json.loads((run_dir / "metrics.json").read_text())
    rebuilt = json.loads((tmp_path / "report" / "metrics.json").read_text())
    assert run["passed"] and rebuilt["passed"]
    assert rebuilt["shifts"] == run["shifts"] and rebuilt["verdicts"] == run["verdicts"]
    assert rebuilt["messages"] == run["messages"] and rebuilt["frames"] == run["frames"]
    assert rebuilt["log"]["not_used"] == {"error_frames": 0, "remote_frames": 0, "other_channels": {},
                                          "extended_ids": {}}
    assert "candump -L, channel vcan0" in proc.stdout
