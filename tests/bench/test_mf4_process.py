"""The run's MF4 written by a child process (bench.mf4_process) and python-can imported without
its MDF support (bench.lean_import): the same file content, the same failure rules."""

from __future__ import annotations

import json
import subprocess
import sys
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pytest
from asammdf import MDF

from bench.mf4 import MF4Stream
from bench.mf4_process import MF4Process
from bench.recorder import Frame

START = datetime(2026, 1, 2, 3, 4, 5, 678000, tzinfo=timezone.utc)


def _frames(n: int, t0: float = 0.0) -> list[Frame]:
    return [Frame(t0 + k * 1e-3, 0x100 + k % 7, bytes((k + j) % 256 for j in range(k % 9)), is_rx=k % 3 != 0,
                  is_extended=k % 5 == 0) for k in range(n)]


def _content(path: Path) -> dict:
    with MDF(path) as mdf:
        out = {name: mdf.get(name).samples.copy() for name in ("CAN_DataFrame.ID", "CAN_DataFrame.IDE",
                                                               "CAN_DataFrame.DLC", "CAN_DataFrame.DataBytes",
                                                               "CAN_DataFrame.Dir")}
        out["t"] = mdf.get("CAN_DataFrame.ID").timestamps.copy()
        out["start"] = mdf.header.start_time
        out["attachments"] = len(mdf.attachments)
    return out


def test_a_child_process_writes_what_the_in_process_stream_writes(tmp_path):
    frames = _frames(3000)
    here, child = MF4Stream(dbc=None), MF4Process.start(tmp_path / "child.mf4", None, 8)
    for chunk in (frames[:1000], frames[1000:1001], frames[1001:]):
        here.add(chunk)
        child.add(chunk)
    a = _content(here.save(tmp_path / "here.mf4", START))
    b = _content(child.save(tmp_path / "child.mf4", START))
    assert a["start"] == b["start"] == START
    for key in ("t", "CAN_DataFrame.ID", "CAN_DataFrame.IDE", "CAN_DataFrame.DLC", "CAN_DataFrame.DataBytes",
                "CAN_DataFrame.Dir"):
        assert np.array_equal(a[key], b[key]), key
    assert len(b["t"]) == 3000


def test_a_child_that_is_not_told_to_save_writes_nothing(tmp_path):
    child = MF4Process.start(tmp_path / "bus.mf4", None, 8)
    child.add(_frames(10))
    child.close()
    assert child._process.returncode == 0 and not (tmp_path / "bus.mf4").exists()


def test_a_child_that_cannot_write_says_why(tmp_path):
    child = MF4Process.start(tmp_path / "bus.mf4", None, 8)
    child.add(_frames(10))
    (tmp_path / "a-file").write_text("")
    with pytest.raises(OSError, match="Not a directory|File exists"):  # asammdf makes missing folders
        child.save(tmp_path / "a-file" / "bus.mf4", START)


def test_a_frame_wider_than_the_records_is_refused_on_the_run_side(tmp_path):
    child = MF4Process.start(tmp_path / "bus.mf4", None, 8)
    try:
        with pytest.raises(ValueError, match="12 bytes"):
            child.add([Frame(0.0, 0x10, bytes(12), is_fd=True)])
    finally:
        child.close()


def _in_a_fresh_process(code: str) -> dict:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    return json.loads(out.stdout.splitlines()[-1])


def test_the_lean_import_leaves_asammdf_out_of_python_can_and_available_afterwards():
    seen = _in_a_fresh_process(
        "import json, sys\n"
        "from bench.lean_import import import_can_without_mdf\n"
        "import_can_without_mdf()\n"
        "import can\n"
        "loaded = 'asammdf' in sys.modules\n"
        "try:\n"
        "    can.MF4Writer('/dev/null')\n"
        "    refused = False\n"
        "except Exception:\n"
        "    refused = True\n"
        "import asammdf\n"
        "print(json.dumps({'loaded': loaded, 'refused': refused, 'later': asammdf.__name__}))\n")
    assert seen == {"loaded": False, "refused": True, "later": "asammdf"}


def test_the_mf4_child_imports_asammdf_without_pyarrow_which_stays_importable():
    pytest.importorskip("pyarrow")
    seen = _in_a_fresh_process(
        "import json, sys\n"
        "from bench.lean_import import import_asammdf_without_pyarrow\n"
        "import_asammdf_without_pyarrow()\n"
        "loaded = 'pyarrow' in sys.modules\n"
        "import pyarrow\n"
        "print(json.dumps({'asammdf': 'asammdf' in sys.modules, 'loaded': loaded, 'later': pyarrow.__name__}))\n")
    assert seen == {"asammdf": True, "loaded": False, "later": "pyarrow"}


def test_the_lean_import_loads_numbas_target_without_scipy_which_stays_available_to_numbas_linalg():
    seen = _in_a_fresh_process(
        "import json, sys\n"
        "from bench.lean_import import load_numba_target_without_scipy\n"
        "load_numba_target_without_scipy()\n"
        "import numba.np.arraymath, numpy as np\n"
        "from numba import njit\n"
        "loaded = 'scipy' in sys.modules\n"
        "solve = njit(lambda a, b: np.linalg.solve(a, b))\n"
        "x = solve(np.array([[2.0, 0.0], [0.0, 4.0]]), np.array([1.0, 1.0]))\n"
        "print(json.dumps({'loaded': loaded, 'blas': numba.np.arraymath._HAVE_BLAS, 'x': x.tolist(),\n"
        "                  'later': 'scipy.linalg' in sys.modules}))\n")
    assert seen == {"loaded": False, "blas": False, "x": [0.5, 0.25], "later": True}


def test_a_cli_run_writes_its_mf4_without_loading_asammdf_or_scipy(tmp_path):
    """... through the one child it started before importing its commands (bench.prestart); its nodes'
    kernels run without scipy (bench.lean_import)."""
    seen = _in_a_fresh_process(
        "import json, sys\n"
        f"sys.argv = ['clutch-bench', 'run', 'demo', '--no-dashboard', '--logs', {str(tmp_path)!r}]\n"
        "from bench import prestart\n"
        "spawned, spawn = [], prestart.spawn\n"
        "prestart.spawn = lambda kind: spawned.append([kind, 'bench.cli' in sys.modules]) or spawn(kind)\n"
        "from bench.entry import main\n"
        "code = main()\n"
        "print(json.dumps({'code': code, 'asammdf': 'asammdf' in sys.modules, 'scipy': 'scipy' in sys.modules,\n"
        "                  'spawned': spawned}))\n")
    assert seen == {"code": 0, "asammdf": False, "scipy": False, "spawned": [["mf4", False], ["plots", False]]}
    (run,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    content = _content(run / "bus.mf4")
    assert content["attachments"] == 1 and len(content["t"]) > 10000
    metrics = json.loads((run / "metrics.json").read_text())
    assert len(content["t"]) == metrics["log"]["frames"]


def test_only_a_run_starts_the_helpers_ahead_and_one_nobody_takes_ends_writing_nothing(monkeypatch):
    from bench import prestart

    monkeypatch.setattr(prestart, "_waiting", {})
    for argv in (["run", "--help"], ["report", "x"], ["-v", "sweep"], []):
        prestart.for_command_line(argv)
        assert prestart._waiting == {}, argv
    prestart.for_command_line(["run", "demo", "--clock", "realtime"])
    assert set(prestart._waiting) == {"mf4"}  # no plot worker beside a realtime run's deadlines
    prestart.discard("mf4")
    prestart.for_command_line(["-v", "run", "demo"])
    assert set(prestart._waiting) == {"mf4", "plots"}
    prestart.discard("plots")
    child = prestart.take("mf4")
    assert child is not None and prestart.take("mf4") is None and prestart._waiting == {}  # taken once
    child.stdin.close()  # what this process's end does to it
    out = child.stdout.read()
    assert child.wait(120) == 0 and out.decode().splitlines() == ['{"ready": true}']


def test_the_helpers_run_below_the_run_s_priority():
    """The run's own process is what the command waits for: its helpers yield the core to it."""
    import os

    from bench import prestart

    assert prestart.HELPER_NICENESS > 0
    expected = min(19, os.getpriority(os.PRIO_PROCESS, 0) + prestart.HELPER_NICENESS)  # the kernel's cap
    for kind in (prestart.MF4, prestart.PLOTS):
        child = prestart.spawn(kind)
        try:
            assert os.getpriority(os.PRIO_PROCESS, child.pid) == expected, kind
        finally:
            try:
                child.communicate(timeout=120)  # its stdin's end: nobody takes it, it ends writing nothing
            except subprocess.TimeoutExpired:
                child.kill()
                child.communicate()
                raise
        assert child.returncode == 0, kind


def test_the_run_takes_the_helpers_started_ahead(tmp_path, monkeypatch):
    from bench import prestart
    from bench.plot_worker import PlotWorker

    monkeypatch.setattr(prestart, "_waiting", {})
    prestart.start("mf4")
    prestart.start("plots")
    ahead = dict(prestart._waiting)
    child, plots = MF4Process.start(tmp_path / "bus.mf4", None, 8), PlotWorker.start()
    assert child._process is ahead["mf4"] and plots._process is ahead["plots"] and prestart._waiting == {}
    plots.stop()
    child.add(_frames(20))
    assert len(_content(child.save(tmp_path / "bus.mf4", START))["t"]) == 20


def test_a_realtime_run_ends_a_plot_worker_started_ahead(tmp_path, monkeypatch):
    from bench import prestart
    from bench.orchestrator import Orchestrator, RunOptions
    from bench.scenario import from_dict
    from hil_common.bus import embedded_settings

    monkeypatch.setattr(prestart, "_waiting", {})
    prestart.start("plots")
    worker = prestart._waiting["plots"]
    scenario = from_dict({"name": "rt", "clock": "realtime", "lead_in": 0.1, "ecu": {"Ts": 0.002},
                          "shift": [{"command": "open", "T": 0.25, "dwell": 0.05}]})
    result = Orchestrator(scenario, embedded_settings(), RunOptions(logs_dir=tmp_path, silence_limit_s=60.0)).run()
    assert result.status == "completed", result.error
    assert worker.poll() is not None and prestart._waiting == {}
    assert (result.run_dir / "plots").is_dir()  # drawn by the run itself


def test_a_realtime_recorder_writes_its_mf4_in_a_child_and_hands_frames_on_one_by_one(tmp_path):
    import can

    from bench.recorder import Recorder

    handed = []
    recorder = Recorder(tmp_path, lockstep=False, sinks=[handed.append])
    assert type(recorder._mf4).__name__ == "MF4Process"  # the loop never waits for asammdf
    recorder.start_clock()
    for k in range(300):
        recorder.record(can.Message(arbitration_id=0x120 + k % 3, data=bytes([k % 256] * 4), is_extended_id=False),
                        k * 1e-3, True)
        assert len(handed) == k + 1  # each frame as it is logged, not a chunk later
    recorder.close()
    content = _content(tmp_path / "bus.mf4")
    assert len(content["t"]) == 300 and np.array_equal(content["CAN_DataFrame.ID"], [0x120 + k % 3 for k in range(300)])
    assert [f.t for f in handed] == [k * 1e-3 for k in range(300)]
    assert len(list(can.BLFReader(str(tmp_path / "bus.blf")))) == 300


def test_close_frames_hands_on_every_frame_before_the_mf4_copy_is_waited_for(tmp_path):
    import can

    from bench.recorder import Recorder

    handed = []
    recorder = Recorder(tmp_path, lockstep=True, sinks=[handed.append], mf4_process=True)
    recorder.start_clock()
    for k in range(700):
        recorder.record(can.Message(arbitration_id=0x200 + k % 5, data=bytes([k % 256] * 8), is_extended_id=False),
                        k * 1e-3, True)
    recorder.close_frames()
    assert len(handed) == 700  # the sinks have the run (its metrics and plots can go on) ...
    assert (tmp_path / "bus.blf").exists() and not (tmp_path / "bus.mf4").exists()  # ... the MF4 is not waited for
    recorder.record(can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False), 1.0, True)
    assert recorder.late_frames == 1 and len(handed) == 700
    recorder.close_copies()
    content = _content(tmp_path / "bus.mf4")
    assert len(content["t"]) == 700 and content["CAN_DataFrame.ID"][-1] == 0x200 + 699 % 5
    assert [p.name for p in recorder.written] == ["bus.asc", "bus.blf", "bus.mf4"]


def test_a_run_has_its_plots_drawn_while_the_mf4_copy_is_written(tmp_path, monkeypatch):
    from bench import scenario as scenarios
    from bench.orchestrator import Orchestrator, RunOptions
    from bench.plot_worker import PlotWorker
    from bench.recorder import Recorder
    from hil_common.bus import embedded_settings

    events = []
    send, close_copies = PlotWorker.send, Recorder.close_copies

    def sending(self, run_dir, metrics, data):
        events.append(("plots asked", self_frames[0].frames))
        return send(self, run_dir, metrics, data)

    def waiting(self):
        events.append(("mf4 waited for", self.frames))
        return close_copies(self)

    self_frames = []
    init = Recorder.__init__
    monkeypatch.setattr(Recorder, "__init__", lambda self, *a, **k: (init(self, *a, **k), self_frames.append(self))[0])
    monkeypatch.setattr(PlotWorker, "send", sending)
    monkeypatch.setattr(Recorder, "close_copies", waiting)
    result = Orchestrator(scenarios.load("demo"), embedded_settings(),
                          RunOptions(logs_dir=tmp_path, mf4_process=True)).run()
    assert result.passed
    frames = result.metrics["log"]["frames"]
    assert events == [("plots asked", frames), ("mf4 waited for", frames)]
    assert sorted(p.name for p in (result.run_dir / "plots").iterdir()) == [
        "shift01.png", "shift02.png", "shift03.png", "tracking_error.png"]
    assert len(_content(result.run_dir / "bus.mf4")["t"]) == frames


def test_the_child_says_when_its_imports_are_done_and_still_answers_the_save(tmp_path):
    child = MF4Process.start(tmp_path / "bus.mf4", None, 8)
    assert child.wait_ready(120) is True and child.wait_ready(0) is True  # asked once, then known
    child.add(_frames(50))
    path = child.save(tmp_path / "bus.mf4", START)
    assert len(_content(path)["t"]) == 50


def _without_asammdf(tmp_path, monkeypatch, body: str) -> None:
    """Child processes started from here find an ``asammdf`` package whose import runs ``body``."""
    fake = tmp_path / "fake" / "asammdf"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text(body)
    monkeypatch.setenv("PYTHONPATH", f"{fake.parent}:{':'.join(sys.path)}")


def test_a_child_without_asammdf_is_ready_at_once_and_its_save_writes_nothing(tmp_path, monkeypatch):
    _without_asammdf(tmp_path, monkeypatch, "raise ImportError('no asammdf here')\n")
    child = MF4Process.start(tmp_path / "bus.mf4", None, 8)
    assert child.wait_ready(120) is True  # it said asammdf is missing: nothing to wait for
    child.add(_frames(5))
    assert child.save(tmp_path / "bus.mf4", START) is None and not (tmp_path / "bus.mf4").exists()


def test_a_child_that_dies_in_its_imports_is_not_ready_and_its_save_says_why(tmp_path, monkeypatch):
    _without_asammdf(tmp_path, monkeypatch, "import os\nos._exit(3)\n")
    child = MF4Process.start(tmp_path / "bus.mf4", None, 8)
    assert child.wait_ready(120) is False
    with pytest.raises(OSError, match="ended without an answer"):
        child.save(tmp_path / "bus.mf4", START)


def test_the_wait_for_a_slow_child_ends_when_the_run_is_stopped(tmp_path, monkeypatch):
    import threading
    import time

    _without_asammdf(tmp_path, monkeypatch, "import time\ntime.sleep(600)\n")  # its imports never end
    child = MF4Process.start(tmp_path / "bus.mf4", None, 8)
    stop = threading.Event()
    threading.Timer(0.2, stop.set).start()  # Ctrl-C during the wait
    began = time.monotonic()
    try:
        assert child.wait_ready(300, stop=stop) is False
        assert time.monotonic() - began < 150  # the stop ended it, not the 300 s bound
    finally:
        child._process.kill()
        child.close()


def test_a_realtime_run_starts_its_clock_once_the_mf4_child_is_ready(tmp_path, monkeypatch):
    from bench.orchestrator import Orchestrator, RunOptions
    from bench.recorder import Recorder
    from bench.scenario import from_dict
    from hil_common.bus import embedded_settings

    events = []
    wait, start_clock = Recorder.wait_for_mf4_writer, Recorder.start_clock

    def waiting(self, stop=None):
        wait(self, stop)
        events.append(("mf4 child ready", self._mf4._ready))

    def starting(self):
        events.append(("t = 0", None))
        return start_clock(self)

    monkeypatch.setattr(Recorder, "wait_for_mf4_writer", waiting)
    monkeypatch.setattr(Recorder, "start_clock", starting)
    scenario = from_dict({"name": "rt", "clock": "realtime", "lead_in": 0.1, "ecu": {"Ts": 0.002},
                          "shift": [{"command": "open", "T": 0.25, "dwell": 0.05}]})
    result = Orchestrator(scenario, embedded_settings(), RunOptions(logs_dir=tmp_path, silence_limit_s=60.0)).run()
    assert result.status == "completed", result.error
    assert events == [("mf4 child ready", True), ("t = 0", None)]
    assert len(_content(result.run_dir / "bus.mf4")["t"]) == result.metrics["log"]["frames"]
