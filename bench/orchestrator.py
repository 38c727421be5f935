"""Start the nodes, run a scenario in either clock, stop everything, write the run folder.

* Embedded bus (python-can ``virtual``): the nodes live in this process. In lockstep they are
  scheduled cooperatively in this thread (deterministic); in realtime each runs in a thread.
* A shared bus (socketcan, slcan, pcan, ...): the plant emulator and the soft ECU are started
  as separate processes (:mod:`bench.processes`) on the same bus, and each must print READY
  before the run starts.
* ``real_ecu``: a production ECU is on the bus; the soft ECU is not started (realtime only).

Before anything is opened or written, everything is checked (:meth:`Orchestrator.__init__`):
the options, the scenario's periods against the clocks, the nodes themselves (built once, on
no bus), the output folder. After that a run ends in one of four states, each with its run
folder written: ``completed`` (the verdicts say pass or fail), ``failed`` (the ECU crashed,
died or fell silent), ``error`` (infrastructure: a bus that cannot be opened, a node that did
not start, the plant emulator dying, a file that cannot be written) and ``interrupted``
(the ``stop`` event, set by SIGINT/SIGTERM in the CLI, checked at safe points only: between
ticks, while waiting). Every step of the cleanup is bounded in time.
"""

from __future__ import annotations

import json
import logging
import math
import os
import platform
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

from bench.bench_node import BenchNode
from bench.bus_check import check_bus
from bench.metrics import evaluate, expected_periods
from bench.processes import NodeProcess
from bench.recorder import Recorder
from bench.report import write_report
from bench.scenario import Scenario
from hil_common.bus import BusSettings, open_bus, settings_to_json
from hil_common.busload import DEFAULT_LOAD_LIMIT
from hil_common.clock import LockstepRunner, RealtimeRunner
from hil_common.codec import Codec
from hil_common.contract import BENCH, ECU, PLANT
from hil_common.errors import (BenchError, ConfigError, InfrastructureError, NodeFailure, OutputError,
                               RunInterrupted, must_be)
from hil_common.lockstep import LockstepMaster
from hil_common.node import Phase
from hil_common.realtime_gc import no_gc_pauses
from hil_common.textfile import check_output_folder
from plant_emulator.node import PlantNode
from soft_ecu.design_model import DesignModel
from soft_ecu.node import EcuNode

log = logging.getLogger(__name__)

REALTIME_SWITCH_INTERVAL_S = 2e-4  #: realtime: GIL hand-over interval with node threads in-process
CLEANUP_STEP_S = 10.0  #: the longest one cleanup step may take before the bench goes on without it
BENCH_EQUIPMENT = (PLANT, BENCH)  #: nodes whose failure is the bench's, not the ECU's


def env_seconds(name: str, default: float) -> float:
    """A duration from the environment (documented in the README), or ``default``."""
    text = os.environ.get(name)
    if text is None:
        return default
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0 < value < math.inf:
        raise ConfigError(must_be(name, "a duration in seconds > 0", text))
    return value


@dataclass
class RunOptions:
    clock: str | None = None  #: None: the scenario's clock
    logs_dir: Path = Path("logs")
    real_ecu: bool = False
    processes: bool | None = None  #: None: processes exactly when the bus is shared
    on_progress: Callable[["Orchestrator"], None] | None = None
    #: lockstep: the longest a node process that is alive may take to answer one phase
    ack_timeout_s: float = field(default_factory=lambda: env_seconds("CLUTCH_BENCH_ACK_TIMEOUT", 600.0))
    #: the longest a node process may be alive without using CPU while the bench waits for it
    stall_timeout_s: float = field(default_factory=lambda: env_seconds("CLUTCH_BENCH_STALL_TIMEOUT", 120.0))
    #: the longest a node process that is alive may take to print READY
    ready_timeout_s: float = field(default_factory=lambda: env_seconds("CLUTCH_BENCH_READY_TIMEOUT", 600.0))
    #: realtime: a node whose main message has not arrived for this long has fallen silent
    silence_limit_s: float = field(default_factory=lambda: env_seconds("CLUTCH_BENCH_SILENCE_LIMIT", 0.5))
    argv: list[str] = field(default_factory=list)
    pace: float | None = None  #: lockstep: run no faster than pace x real time (results unchanged)
    stop: threading.Event | None = None  #: set to end the run at the next safe point (SIGINT/SIGTERM)
    log_epoch: datetime | None = None  #: the logs' start time instead of the real one (bit-identical files)
    bus_load_limit: float = DEFAULT_LOAD_LIMIT  #: a bus with a real bitrate may be loaded this much (fraction)
    force_bus_load: bool = False  #: run even when the load exceeds the limit


@dataclass
class RunResult:
    run_dir: Path
    metrics: dict
    status: str  #: completed, failed, error or interrupted
    error: str | None

    @property
    def passed(self) -> bool:
        return self.status == "completed" and bool(self.metrics.get("passed"))


def lockstep_tick_s(scenario: Scenario) -> float:
    """The largest tick that every period of the run is a multiple of (whole microseconds)."""
    return scenario.lockstep_tick_s


def make_run_dir(logs_dir: Path, scenario: Scenario, clock: str) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    run_dir = Path(logs_dir) / f"{stamp}-{scenario.name}-{clock}-{uuid.uuid4().hex[:4]}"
    try:
        run_dir.mkdir(parents=True, exist_ok=False)
    except OSError as exc:
        raise OutputError(f"{run_dir}: cannot create the run folder: {exc.strerror or exc}") from exc
    return run_dir


class Orchestrator:
    """One run of one scenario; the constructor checks everything and writes nothing."""

    def __init__(self, scenario: Scenario, settings: BusSettings, options: RunOptions | None = None):
        self.scenario = scenario
        self.settings = settings
        self.options = options = options or RunOptions()
        self.clock = scenario.clock if options.clock is None else options.clock
        if self.clock not in ("lockstep", "realtime"):
            raise ConfigError(must_be("--clock", "realtime or lockstep", self.clock))
        if options.pace is not None and not options.pace > 0:
            raise ConfigError(must_be("--pace", "a factor > 0", options.pace))
        for name in ("ack_timeout_s", "stall_timeout_s", "ready_timeout_s", "silence_limit_s"):
            value = getattr(options, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value < math.inf:
                raise ConfigError(must_be(name, "a duration > 0 s", value))
        if options.real_ecu and self.clock == "lockstep":
            raise ConfigError("`--real-ecu` must be run with --clock realtime, got lockstep: a production ECU "
                              "cannot follow the lockstep clock.")
        self.processes = (not settings.is_embedded) if options.processes is None else options.processes
        if self.processes and settings.is_embedded:
            raise ConfigError("`--interface` must name a shared bus for node processes (for example --interface "
                              "socketcan --channel vcan0), got the embedded bus.")
        self.codec = Codec()
        self.bus_load = check_bus(scenario, settings, limit=options.bus_load_limit, force=options.force_bus_load,
                                  modelled=bool(getattr(options, "bus_timing", False)))
        self.periods = expected_periods(scenario, self.codec)
        self.tick_s = scenario.lockstep_tick_s if self.clock == "lockstep" else None
        self.local_nodes = self._build_nodes()  # validates what the nodes check, on no bus yet
        check_output_folder(options.logs_dir, "--logs")
        self.stop_event = threading.Event() if options.stop is None else options.stop
        self.run_dir: Path | None = None
        self.bench: BenchNode | None = None
        self.realtime_stats = {}
        self.runners: dict[str, RealtimeRunner] = {}
        self.cleanup_notes: list[str] = []
        self._buses, self._threads, self._procs = [], [], {}
        self._thread_errors: dict[str, BaseException] = {}
        self._stop_threads = threading.Event()
        self._stop_sent = False  #: lockstep: the STOP sync went out (node processes end by themselves)
        self._run_info: dict = {}

    def _build_nodes(self) -> list:
        try:
            plant = build_plant_node(None, self.scenario, self.tick_s)
            ecu = None if self.options.real_ecu else build_ecu_node(None, self.scenario)
        except ValueError as exc:  # what scenario validation let through and a node refuses
            raise ConfigError(f"scenario {self.scenario.name!r}: {exc}") from exc
        return [] if self.processes else [n for n in (plant, ecu) if n is not None]

    # -- the run -------------------------------------------------------------------------
    def run(self) -> RunResult:
        self.run_dir = make_run_dir(self.options.logs_dir, self.scenario, self.clock)
        status, error, recorder, internal = "completed", None, None, None
        try:
            self._write_run_info()
            recorder = self.recorder = Recorder(self.run_dir, lockstep=self.clock == "lockstep",
                                                log_epoch=self.options.log_epoch)
            if self.processes:  # the bench's own trouble with the bus is told as such, before any node starts
                open_bus(self.settings).shutdown()
            self._start_nodes()
            # The bench's handle opens when every node is ready: its queue holds nothing from before the
            # measurement (node processes in realtime send from READY on; a backlog of their start-up
            # would eat the run's time), and no frame it hears is older than the epoch.
            epoch = recorder.start_clock() if self.clock == "realtime" else None  # t = 0 of frames and headers
            bus = self._open(self.settings)
            self.bench = BenchNode(bus, self.scenario, recorder, periods=self.periods, codec=self.codec)
            if self.clock == "realtime":
                self.bench.wall_epoch = epoch
            self._check_stop()
            if self.clock == "lockstep":
                self._run_lockstep(recorder)
            else:
                with no_gc_pauses():  # before any node thread starts: the first collection is long
                    self._run_realtime(recorder)
        except RunInterrupted as exc:
            status, error = "interrupted", str(exc)
        except KeyboardInterrupt:  # a library caller without the signal flag
            status, error = "interrupted", "stopped by KeyboardInterrupt"
        except InfrastructureError as exc:
            status, error = "error", str(exc)
        except NodeFailure as exc:
            status, error = ("error" if exc.node in BENCH_EQUIPMENT else "failed"), str(exc)
        except BenchError as exc:
            status, error = "error", str(exc)
        except Exception as exc:  # a bug: the run folder is still written, then the bug surfaces
            status, error, internal = "error", f"internal error: {exc!r}", exc
        finally:
            self._stop_nodes()
        if recorder is None:
            raise OutputError(error or f"{self.run_dir}: cannot write the run folder")
        result = self._finish(recorder, status, error)
        if internal is not None:
            raise internal
        return result

    def _finish(self, recorder: Recorder, status: str, error: str | None) -> RunResult:
        self._write_run_end(status, error)
        failure = _bounded("closing the bus logs", recorder.close, 60.0, self.cleanup_notes)
        if isinstance(failure, OutputError) and status != "error":
            status, error = "error", str(failure)
        metrics = evaluate(recorder.frames, self.scenario, bus_load=self.bus_load)
        metrics["log"] = {"complete": failure is None, "frames": len(recorder.frames),
                          "problem": None if failure is None else f"closing the logs: {failure!r}",
                          "times_clamped": recorder.times_clamped}
        metrics["run"] = {"status": status, "error": error, "clock": self.clock, "bus": self.settings.describe(),
                          "processes": self.processes, "real_ecu": self.options.real_ecu,
                          "realtime": self.realtime_stats, "tick_s": self.tick_s, "nodes": self._node_summaries(),
                          "cleanup": self.cleanup_notes}
        if status != "completed":
            metrics["passed"] = False
        write_report(self.run_dir, metrics, recorder.frames)
        return RunResult(self.run_dir, metrics, status, error)

    def _check_stop(self) -> None:
        if self.stop_event.is_set():
            raise RunInterrupted("stopped by a signal or the stop event")

    def _open(self, settings: BusSettings, **kwargs):
        bus = open_bus(settings, **kwargs)
        self._buses.append(bus)
        return bus

    def _write_run_info(self) -> None:
        self._run_info = {"scenario": self.scenario.name, "source": self.scenario.source, "clock": self.clock,
                          "started": datetime.now(timezone.utc).isoformat(), "bus": self.settings.describe(),
                          "argv": self.options.argv, "python": platform.python_version(), "host": platform.node()}
        _write(self.run_dir / "run.json", json.dumps(self._run_info, indent=2))
        _write(self.run_dir / "scenario.json", json.dumps(self.scenario.raw, indent=2, default=list))

    def _write_run_end(self, status: str, error: str | None) -> None:
        """run.json says how the run ended, before the log is closed (a log without its end is incomplete)."""
        info = {**self._run_info, "ended": {"status": status, "error": error,
                                            "at": datetime.now(timezone.utc).isoformat()}}
        tmp = self.run_dir / "run.json.tmp"
        try:
            tmp.write_text(json.dumps(info, indent=2))
            os.replace(tmp, self.run_dir / "run.json")
        except OSError as exc:
            self.cleanup_notes.append(f"run.json: cannot record the end of the run: {exc.strerror or exc}")

    # -- nodes ---------------------------------------------------------------------------
    def _participants(self) -> dict[str, int]:
        p = {PLANT: Phase.SENSE}
        if not self.options.real_ecu:
            p[ECU] = Phase.ACT
        return p

    def _start_nodes(self) -> None:
        if self.processes:
            _write(self.run_dir / "bus.json", settings_to_json(self.settings))
            for role in ("plant",) + (() if self.options.real_ecu else ("ecu",)):
                self._spawn(role)
            return
        for node in self.local_nodes:
            node.bus = self._open(self.settings)

    def _spawn(self, role: str) -> None:
        argv = ["--scenario-json", str(self.run_dir / "scenario.json"), "--bus-json", str(self.run_dir / "bus.json"),
                "--clock", self.clock, "--quiet"]
        proc = NodeProcess(role, argv, self.run_dir / f"{role}.log", stall_timeout_s=self.options.stall_timeout_s)
        self._procs[proc.name] = proc
        proc.wait_ready(self.options.ready_timeout_s, self.stop_event)

    def _liveness(self, name: str, since: float) -> str | None:
        proc = self._procs.get(name)
        return None if proc is None else proc.liveness(since)

    def _check_processes(self) -> None:
        for name, proc in self._procs.items():
            code = proc.proc.poll()
            if code is not None:
                raise NodeFailure(f"{name} process exited with status {code} (see {proc.log_path.name})", node=name)
        for name, exc in self._thread_errors.items():
            raise NodeFailure(f"{name} crashed: {exc!r}", node=name)

    def _stop_nodes(self) -> None:
        """Every step bounded in time: a hung step must not hang the bench."""
        self._stop_threads.set()
        for t in self._threads:
            t.join(5)
            if t.is_alive():
                self.cleanup_notes.append(f"{t.name} did not stop within 5 s")
        for proc in self._procs.values():
            proc.stop(grace_s=10.0 if self._stop_sent else 0.0)
        for bus in self._buses:
            _bounded(f"shutting down {bus.channel_info}", bus.shutdown, 5.0, self.cleanup_notes)
        self._buses.clear()

    def _node_summaries(self) -> dict:
        from bench.commands.node_cmds import node_summary

        out = {name: proc.summary for name, proc in self._procs.items() if proc.summary is not None}
        out.update({node.NAME: node_summary(node) for node in self.local_nodes})
        return out

    # -- lockstep ------------------------------------------------------------------------
    def _run_lockstep(self, recorder: Recorder) -> None:
        bench = self.bench
        now = {"ns": 0}
        local = [LockstepRunner(n) for n in self.local_nodes]
        master = LockstepMaster(bench.bus, self.tick_s, self._participants(), local=local, codec=self.codec,
                                on_frame=lambda m: bench.handle_frame(m, now["ns"], now["ns"]),
                                on_sent=lambda m: bench.log_sent(m, now["ns"]), ack_timeout_s=self.options.ack_timeout_s,
                                liveness=self._liveness, stop=self.stop_event)
        ticks = int(math.ceil(self.scenario.duration / self.tick_s - 1e-9)) + 1
        recorder.start_clock()
        bench.start(0)
        wall0 = time.monotonic()
        try:
            for tick in range(ticks):
                if self.stop_event.is_set():
                    raise RunInterrupted(f"stopped at lockstep tick {tick} (t = {master.tick_ns(tick) * 1e-9:.6f} s)")
                now["ns"] = master.tick_ns(tick)
                if self.options.pace:
                    self.stop_event.wait(max(0.0, wall0 + now["ns"] * 1e-9 / self.options.pace - time.monotonic()))
                bench.step(now["ns"])
                master.advance(tick)
                recorder.flush()
                if tick % 50 == 0:
                    self._check_processes()
                    self._progress()
        finally:
            # the run's own outcome matters more than a failed goodbye
            self._stop_sent = _bounded("the lockstep STOP", master.stop, CLEANUP_STEP_S, self.cleanup_notes) is None
        self._progress()

    # -- realtime ------------------------------------------------------------------------
    def _run_realtime(self, recorder: Recorder) -> None:
        bench = self.bench
        runners = self.runners = {}  #: node name -> RealtimeRunner, read by the dashboard
        if self.local_nodes:
            # three node threads at 1 ms share one interpreter: hand the GIL over often
            sys.setswitchinterval(REALTIME_SWITCH_INTERVAL_S)
            for node in self.local_nodes:
                runner = RealtimeRunner(node, node.grid_ns * 1e-9)
                runners[node.NAME] = runner
                thread = threading.Thread(target=self._guard, args=(node.NAME, runner), daemon=True,
                                          name=f"{node.NAME}-realtime")
                self._threads.append(thread)
                thread.start()
        runner = self._bench_runner = runners[BENCH] = RealtimeRunner(bench, 1e-3)
        halt = threading.Event()
        watcher = threading.Thread(target=self._watch_realtime, args=(halt, recorder), daemon=True,
                                   name="realtime-watcher")
        watcher.start()
        try:
            runner.run(halt, self.scenario.duration)
        finally:
            halt.set()
            watcher.join(2)
        self.realtime_stats = {name: vars(r.stats) for name, r in runners.items()}
        if self._watch_error is not None:
            raise self._watch_error
        if self.stop_event.is_set():
            raise RunInterrupted(f"stopped at t = {runner.now_ns() * 1e-9:.3f} s")

    _watch_error: BaseException | None = None

    def _watch_realtime(self, halt: threading.Event, recorder: Recorder) -> None:
        start = time.monotonic()
        while not halt.wait(0.05):
            if self.stop_event.is_set():
                halt.set()
                return
            try:
                recorder.flush()
                self._progress()
                self._check_processes()
                self._check_silence(time.monotonic() - start)
            except BenchError as exc:
                self._watch_error = exc
                halt.set()

    def _check_silence(self, elapsed: float) -> None:
        """A node whose main message has not arrived for the silence limit has fallen silent."""
        now_ns = self._bench_runner.now_ns()
        limit = self.options.silence_limit_s
        mapping = self.scenario.mapping  # the plant's truth and the ECU's command: each node's main message
        watched = [(PLANT, mapping.binding("true_position").message)] + (
            [] if self.options.real_ecu else [(ECU, mapping.binding("current_demand").message)])
        for node, message in watched:
            last = self.bench.monitors[message].last_arrival_ns
            silent_s = (now_ns - last) * 1e-9 if last is not None else elapsed
            if silent_s > (limit if last is not None else max(5.0, 10 * limit)):
                raise NodeFailure(f"{node} fell silent: no {message} for {silent_s:.2f} s "
                                  "(CLUTCH_BENCH_SILENCE_LIMIT sets this bound)", node=node)

    def _guard(self, name: str, runner: RealtimeRunner) -> None:
        try:
            runner.run(self._stop_threads)
        except Exception as exc:  # kept and re-raised on the bench thread (like can.Notifier)
            self._thread_errors[name] = exc

    def _progress(self) -> None:
        if self.options.on_progress is not None:
            self.options.on_progress(self)


def build_plant_node(bus, scenario: Scenario, grid_s: float | None) -> PlantNode:
    """The PLANT node a scenario asks for (``grid_s``: the lockstep tick; None: realtime)."""
    return PlantNode(bus, scenario.plant_config(), mapping=scenario.mapping, sensor_period_s=scenario.sensor_period_s,
                     truth_period_s=scenario.truth_period_s, command_period_s=scenario.Ts,
                     grid_s=grid_s if grid_s is not None else scenario.realtime_grid_s)


def build_ecu_node(bus, scenario: Scenario) -> EcuNode:
    """The soft ECU node a scenario asks for."""
    design = DesignModel.from_plant_config(scenario.plant_config())
    return EcuNode(bus, design, scenario.Ts, mapping=scenario.mapping, computation_delay=scenario.ecu["computation_delay"],
                   controller=scenario.ecu.get("controller", "paper"),
                   sensor_period_s=scenario.sensor_period_s, status_period_s=scenario.status_period_s)


def _write(path: Path, text: str) -> None:
    try:
        path.write_text(text)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write: {exc.strerror or exc}") from exc


def _bounded(what: str, step: Callable[[], None], limit_s: float, notes: list[str]) -> BaseException | None:
    """Run one cleanup step in a helper thread and wait for it at most ``limit_s``.

    Returns the exception the step raised (also noted), or None. A step that does not finish in
    time is noted and abandoned (its thread is a daemon): the bench ends anyway.
    """
    box: dict[str, BaseException] = {}

    def target():
        try:
            step()
        except BaseException as exc:  # reported below; a cleanup step must not take the bench down
            box["exc"] = exc

    thread = threading.Thread(target=target, daemon=True, name=f"cleanup: {what}")
    thread.start()
    thread.join(limit_s)
    if thread.is_alive():
        notes.append(f"{what} did not finish within {limit_s:g} s; the bench went on without it")
        log.warning("%s did not finish within %g s; going on without it", what, limit_s)
        return TimeoutError(what)
    exc = box.get("exc")
    if exc is not None:
        notes.append(f"{what} failed: {exc}")
    return exc
