"""The run dashboard and the summary table, rendered as a person sees them.

Rendering tests use a capture console (``Console(width=80, force_terminal=True,
color_system=None)``, as rich's own tests do) fed from a real short lockstep run; the tmux
test runs ``clutch-bench run`` in a detached 80x24 tmux session and reads the screen.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
from rich.console import Console

from bench import dashboard, node_dashboard
from bench.orchestrator import Orchestrator, RunOptions
from bench.scenario import from_dict
from hil_common.bus import embedded_settings
from hil_common.monitor import MonitorSnapshot

SHORT = {"name": "short", "shift": [{"command": "full", "T": 0.25, "dwell": 0.05}]}
REPO = Path(__file__).resolve().parents[2]


def capture_console() -> Console:
    return Console(width=80, force_terminal=True, color_system=None, legacy_windows=False)


def rendered(renderable) -> str:
    console = capture_console()
    with console.capture() as cap:
        console.print(renderable)
    return cap.get()


def assert_fits(text: str, width: int = 80) -> None:
    # The run folder's path is printed unwrapped on purpose (copy-paste); the terminal wraps it.
    too_wide = [line for line in text.splitlines() if len(line) > width and not line.startswith("run folder:")]
    assert not too_wide, f"lines wider than {width} columns: {too_wide}"
    assert "…" not in text, f"truncated cell in:\n{text}"


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """A real lockstep run; keeps the dashboard data seen mid-shift and at the end."""
    scenario = from_dict(SHORT)
    running = dashboard.RunningFigures(scenario.shifts, scenario.duration)
    seen = {}

    def on_progress(orchestrator):
        data = dashboard.collect(orchestrator, running)
        if data is None:
            return
        if "mid" not in seen and data.view.t >= 0.15:
            seen["mid"] = data
        seen["last"] = data

    options = RunOptions(logs_dir=tmp_path_factory.mktemp("logs"), on_progress=on_progress)
    result = Orchestrator(scenario, embedded_settings(), options).run()
    return result, seen


def test_dashboard_mid_shift_shows_every_panel(short_run):
    result, seen = short_run
    text = rendered(dashboard.render(seen["mid"]))
    assert_fits(text)
    assert len(text.splitlines()) <= 24
    for expected in ("clutch-bench short", "lockstep", "shift 1/1: full T=0.25 s", "moving", "so far:",
                     "timeouts 0", "E2E err 0", "x-x* rms", "position [mm]", "chamber pressure [MPa]",
                     "bus clutch-embedded:", "kbit/s", "message", "rate Hz", "jitter ms", "E2E err", "timeouts"):
        assert expected in text, f"{expected!r} missing from:\n{text}"
    for message in ("SENSOR_FRAME", "VALVE_COMMAND", "ECU_STATUS", "PLANT_TRUTH_1"):
        assert message in text
    assert "LOCKSTEP_ACK" not in text  # event messages have no rate to judge
    assert any(0x2801 <= ord(ch) <= 0x28FF for ch in text), "no braille plot drawn"
    assert "ECU OPENING" in text or "ECU OPEN" in text


def test_dashboard_figures_match_the_monitors(short_run):
    _, seen = short_run
    data = seen["last"]
    lines = {line.split()[0]: line.split() for line in rendered(dashboard.messages_table(data.monitors)).splitlines()
             if line.strip()}
    assert float(lines["SENSOR_FRAME"][1]) == pytest.approx(1000.0, rel=0.01)
    assert float(lines["VALVE_COMMAND"][1]) == pytest.approx(500.0, rel=0.01)
    load = dashboard.bus_load(data.monitors, data.frame_bits, data.bitrate)
    assert 0.3 < load < 1.0
    assert f"load {load * 100:.1f} %" in rendered(dashboard.render(data))


def test_so_far_counts_finished_shifts(short_run):
    _, seen = short_run
    text = rendered(dashboard.render(seen["last"]))
    assert "1/1 shifts done" in text
    assert "0/1 shifts done" in rendered(dashboard.render(seen["mid"]))


def test_realtime_overruns_are_shown():
    nodes = {"BENCH": {"steps": 10, "overruns": 3, "max_lateness_s": 0.0042, "period_s": 0.001,
                       "lateness_p50_s": 1e-4, "lateness_p99_s": 2.5e-3, "compute_p99_s": 3e-5},
             "PLANT": {"steps": 12, "overruns": 0, "max_lateness_s": 0.0004, "period_s": 0.001,
                       "lateness_p50_s": 5e-5, "lateness_p99_s": 2e-4, "compute_p99_s": 6e-5}}
    data = dashboard.DashboardData(
        scenario="s", clock="realtime", duration=1.0, view=_view(), monitors={"SENSOR_FRAME": _snap(timeouts=2)},
        shifts=(), realtime=nodes)
    text = rendered(dashboard.render(data))
    assert_fits(text)
    rows = {line.split()[0]: line.split() for line in text.splitlines() if line.split()[:1] in (["BENCH"], ["PLANT"])}
    assert "realtime" in text and "overruns" in text and "late p50 ms" in text
    # steps, overruns, lateness p50 / p99 / max, compute p99 (ms)
    assert rows["BENCH"][1:] == ["10", "3", "0.100", "2.500", "4.200", "0.030"]
    assert rows["PLANT"][1:] == ["12", "0", "0.050", "0.200", "0.400", "0.060"]
    assert "timeouts 2" in text  # the so-far line sums the monitors
    assert "no data yet" in text


def test_render_before_the_bench_exists():
    assert "starting" in rendered(dashboard.render(None))


def test_summary_fits_80_columns(short_run):
    result, _ = short_run
    console = capture_console()
    with console.capture() as cap:
        dashboard.print_summary(console, result)
    text = cap.get()
    assert_fits(text)
    header = next(line for line in text.splitlines() if line.startswith("#"))
    for col in ("kind", "T s", "rms mm", "max mm", "vs exp", "p2 MPa", "open s", "close s", "TI s", "verdict"):
        assert col in header
    assert "short: PASS" in text
    assert "PASS  all shifts served: 1 (limit 1)" in text


def test_live_dashboard_drives_rich_live(tmp_path):
    console = capture_console()
    scenario = from_dict(SHORT)
    live = dashboard.LiveDashboard(scenario, embedded_settings(), console, refresh_hz=1000)
    with console.capture() as cap:
        orchestrator = Orchestrator(scenario, embedded_settings(), RunOptions(logs_dir=tmp_path, on_progress=live.update))
        with live:
            result = orchestrator.run()
        live.final(result)
    out = cap.get()
    assert "position [mm]" in out and "SENSOR_FRAME" in out
    assert "short: PASS" in out


def test_plain_progress_off_a_terminal(tmp_path, capsys):
    console = Console(file=open(os.devnull, "w"), force_terminal=False)
    progress = dashboard.make_progress(from_dict(SHORT), embedded_settings(), console=console)
    assert isinstance(progress, dashboard.PlainProgress)
    assert isinstance(dashboard.make_progress(from_dict(SHORT), None, enabled=False, console=capture_console()),
                      dashboard.PlainProgress)
    assert isinstance(dashboard.make_progress(from_dict(SHORT), None, console=capture_console()),
                      dashboard.LiveDashboard)


def test_node_dashboard_render():
    stats = {"steps": 1500, "overruns": 0, "max_lateness_s": 0.0003, "lateness_p50_s": 4e-5,
             "lateness_p99_s": 1.2e-4, "compute_p99_s": 5e-5}
    data = node_dashboard.NodeData("PLANT", 1.5, None, stats,
                              {"VALVE_COMMAND": _snap()}, {"t": [0.0, 0.5, 1.0], "x": [0.0, 4e-3, 8e-3]},
                              {"x": "8.000 mm", "driver": "on"})
    text = rendered(node_dashboard.render_node(data))
    assert_fits(text)
    for expected in ("clutch-bench plant", "overruns 0", "late p50 0.04 p99 0.12 max 0.30 ms", "compute p99 0.05 ms",
                     "position [mm]", "VALVE_COMMAND", "driver on"):
        assert expected in text


# -- the real terminal ----------------------------------------------------------------
def _tmux_screen(session: str) -> str:
    return subprocess.run(["tmux", "capture-pane", "-p", "-t", session], capture_output=True, text=True).stdout


def test_clutch_bench_run_in_an_80x24_tmux(tmp_path):
    if shutil.which("tmux") is None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("tmux is not installed; the dashboard's terminal test needs it on CI")
        pytest.skip("tmux is not installed")
    scenario = tmp_path / "tmux.toml"
    scenario.write_text('name = "tmux"\n[[shift]]\ncommand = "full"\nT = 1.3\ndwell = 0.5\n'
                        '[[shift]]\ncommand = "full"\nT = 1.3\ndwell = 0.5\n')
    exe = Path(sys.executable).with_name("clutch-bench")
    done = tmp_path / "done"
    command = (f"cd {REPO} && {exe} run {scenario} --clock realtime --logs {tmp_path / 'logs'}; "
               f"echo $? > {done}; sleep 120")
    session = f"clutch-bench-test-{uuid.uuid4().hex[:8]}"
    subprocess.run(["tmux", "new-session", "-d", "-s", session, "-x", "80", "-y", "24", command], check=True)
    try:
        deadline = time.monotonic() + 60
        running_screen = None
        while time.monotonic() < deadline and not done.exists():
            screen = _tmux_screen(session)
            if "position [mm]" in screen and "SENSOR_FRAME" in screen:
                running_screen = running_screen or screen
            time.sleep(0.2)
        assert done.exists(), f"clutch-bench did not finish within 60 s; screen:\n{_tmux_screen(session)}"
        time.sleep(0.3)
        final = _tmux_screen(session)
    finally:
        subprocess.run(["tmux", "kill-session", "-t", session], capture_output=True)
    assert running_screen is not None, "the live dashboard never appeared"
    for heading in ("clutch-bench tmux", "realtime", "shift ", "so far:", "chamber pressure [MPa]", "rate Hz",
                    "jitter ms", "overruns", "late p50 ms", "compute p99 ms", "BENCH", "PLANT", "ECU"):
        assert heading in running_screen, f"{heading!r} missing from the running screen:\n{running_screen}"
    assert_fits(running_screen)
    assert "tmux: PASS" in final or "tmux: FAIL" in final, final
    for col in ("close s", "verdict"):
        assert col in final, final
    assert "run folder:" in final and "…" not in final
    assert done.read_text().strip() in ("0", "1")


def _view():
    from bench.bench_node import LiveView

    return LiveView(t=0.5, trace={k: [] for k in dashboard.TRACE_KEYS})


def _snap(timeouts: int = 0) -> MonitorSnapshot:
    return MonitorSnapshot(name="SENSOR_FRAME", period_s=0.001, frames=100, rate_hz=999.0, cycle_mean_s=0.001,
                           cycle_std_s=2e-5, cycle_min_s=0.0009, cycle_max_s=0.0012, timeouts=timeouts,
                           timed_out=False, e2e=None)


# -- the renderer process ---------------------------------------------------------------
_RENDERER_DRIVER = """
import json, logging, os, signal, sys, time
sys.path.insert(0, {tests!r})
from test_dashboard import _snap, _view
from bench import dashboard
from bench.dashboard_process import RenderProcess

logging.basicConfig(level=logging.INFO, format="%(message)s")
nodes = {{"PLANT": {{"steps": 7, "overruns": 2, "max_lateness_s": 0.003, "period_s": 0.001,
                   "lateness_p50_s": 1e-4, "lateness_p99_s": 2e-3, "compute_p99_s": 5e-5}}}}
data = dashboard.DashboardData(scenario="pty", clock="realtime", duration=1.0, view=_view(),
                               monitors={{"SENSOR_FRAME": _snap()}}, shifts=(), realtime=nodes)
process = RenderProcess()
process.redirect_output()
logging.getLogger("bench").warning("a log line during the run")
print("a print during the run")
assert process.send("data", data)
time.sleep(0.5)
os.kill(process.proc.pid, signal.SIGSTOP)  # a renderer that is behind: sends must not wait for it
start = time.monotonic()
burst = [process.send("data", data) for _ in range({burst})]
burst_s = time.monotonic() - start
os.kill(process.proc.pid, signal.SIGCONT)
time.sleep(0.5)
process.close()
print("after close")
json.dump({{**process.summary(), "exit": process.proc.returncode, "burst_dropped": burst.count(False),
           "burst_s": burst_s}},
          open({out!r}, "w"))
"""


def _run_on_a_pty(script: str, timeout_s: float = 120.0) -> str:
    """Run ``script`` with its stdout and stderr on an 80x24 pseudo-terminal; what the terminal got."""
    import fcntl
    import pty
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES", "NO_COLOR", "TERM")}
    proc = subprocess.Popen([sys.executable, "-c", script], stdin=subprocess.DEVNULL, stdout=slave, stderr=slave,
                            cwd=REPO, env={**env, "TERM": "xterm"})
    os.close(slave)
    out = bytearray()
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            chunk = os.read(master, 65536)
        except OSError:  # EIO: every writer of the terminal has closed it
            break
        if not chunk:
            break
        out += chunk
    os.close(master)
    assert proc.wait(10) == 0, out.decode(errors="replace")
    return out.decode(errors="replace")


def test_renderer_process_draws_forwards_logs_and_never_blocks(tmp_path):
    import json

    out = tmp_path / "summary.json"
    # a stopped renderer and more snapshots than the socket's queue holds: the rest are dropped, not waited for
    screen = _run_on_a_pty(_RENDERER_DRIVER.format(tests=str(REPO / "tests" / "bench"), out=str(out), burst=2000))
    summary = json.loads(out.read_text())
    assert summary["exit"] == 0, screen
    for expected in ("clutch-bench pty", "late p50 ms", "PLANT", "SENSOR_FRAME", "a log line during the run",
                     "a print during the run", "after close"):
        assert expected in screen, f"{expected!r} missing from the terminal:\n{screen}"
    assert summary["burst_dropped"] > 0 and summary["dropped"] == summary["burst_dropped"]
    assert summary["sent"] + summary["dropped"] >= 2001
    assert screen.index("a log line during the run") < screen.index("after close")


@pytest.fixture(scope="module")
def finished_orchestrator(tmp_path_factory):
    """The orchestrator of a short lockstep run, once over (its bench still holds the view)."""
    scenario = from_dict(SHORT)
    orchestrator = Orchestrator(scenario, embedded_settings(), RunOptions(logs_dir=tmp_path_factory.mktemp("logs")))
    assert orchestrator.run().passed
    return orchestrator


class _Renderer:
    """A renderer process's side as the dashboard uses it: what it was handed."""

    def __init__(self):
        self.shown, self.encoded = [], 0

    def encode(self, kind, payload):
        self.encoded += 1
        return (kind, payload)

    def send_encoded(self, message) -> bool:
        self.shown.append(message[1])
        return True


def test_a_realtime_snapshot_is_copied_one_piece_a_call(finished_orchestrator, monkeypatch):
    """In a realtime run each call of update does one piece (the loop's slack holds a piece, not a
    whole snapshot): the view, the copy, the pickle, the hand-over; then nothing until the next is due."""
    orchestrator = finished_orchestrator
    monkeypatch.setattr(orchestrator, "clock", "realtime")
    live = dashboard.LiveDashboard(orchestrator.scenario, embedded_settings(), capture_console(), refresh_hz=0.001)
    live.process = renderer = _Renderer()
    assert live.in_pieces and live.due() and not live.late()
    for piece in range(dashboard.PIECES - 1):
        live.update(orchestrator)
        assert not renderer.shown and live.due(), piece  # under way: nothing handed over yet
    assert live.running.last_t > 0 and renderer.encoded == 1  # the view's trace taken, the copy pickled
    live.update(orchestrator)
    shown = renderer.shown
    assert len(shown) == 1 and shown[0].view.t == orchestrator.bench.view.t
    assert rendered(dashboard.render(shown[0])).count("SENSOR_FRAME") == 1
    assert not live.due() and not live.late()  # the next one is due in 1000 s
    live.update(orchestrator)
    assert len(shown) == 1 and live._piece == 0
    monkeypatch.setattr(live, "_last", live._last - dashboard.LATE_REFRESHES * live.refresh_s - 1)
    assert live.due() and live.late()  # so late that its pieces are made without the slack


def test_a_realtime_dashboard_drawing_in_the_runs_thread_copies_whole_snapshots(finished_orchestrator, monkeypatch):
    """Without a renderer process the last piece would be the whole draw (milliseconds): no pieces then."""
    orchestrator = finished_orchestrator
    monkeypatch.setattr(orchestrator, "clock", "realtime")
    live = dashboard.LiveDashboard(orchestrator.scenario, embedded_settings(), capture_console(), refresh_hz=1000,
                                   renderer="thread")
    drawn = []
    live._live = type("FakeLive", (), {"refresh": lambda self: drawn.append(live._data)})()
    assert not live.in_pieces
    live.update(orchestrator)
    assert len(drawn) == 1 and drawn[0].view.t == orchestrator.bench.view.t


def test_a_realtime_run_hands_its_dashboard_snapshots_over_in_pieces(tmp_path):
    """The realtime loop calls a piecewise dashboard whenever a piece waits (RunOptions.progress_pieces)."""
    scenario = from_dict({"name": "rt-dash", "clock": "realtime", "lead_in": 0.1, "ecu": {"Ts": 0.002},
                          "shift": [{"command": "full", "T": 0.25, "dwell": 0.1}],
                          "thresholds": {"rms_error": 5e-3, "max_error": 10e-3, "timeouts": 1000, "e2e_errors": 1000,
                                         "opening_time": 2.0, "closing_time": 2.0, "traction_interruption": 2.0}})
    live = dashboard.LiveDashboard(scenario, embedded_settings(), capture_console(), refresh_hz=20)
    live.process = renderer = _Renderer()
    options = RunOptions(logs_dir=tmp_path, silence_limit_s=60.0, on_progress=live.update, progress_pieces=live)
    result = Orchestrator(scenario, embedded_settings(), options).run()
    assert result.status == "completed", result.error
    task = result.metrics["run"]["realtime"]["housekeeping"]["progress"]
    shown = renderer.shown
    assert shown and task["runs"] >= dashboard.PIECES * len(shown)  # each snapshot took its pieces' calls
    assert shown[-1].clock == "realtime" and all(a.view.t <= b.view.t for a, b in zip(shown, shown[1:]))
