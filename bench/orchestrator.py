"""One run of one scenario: check everything, start the nodes, drive the clock, stop, write the run folder.

A run is composed of two parts (and the recorder):

* a **node host** (:class:`bench.node_host.NodeHost`): the bench node always, and the plant and the
  soft ECU each hosted in this process, started as node processes on a shared bus, or attached
  (started by someone else: ``--attach``; ``--real-ecu`` is ``--attach ecu``);
* a **driver** (:mod:`bench.drivers`): lockstep (virtual time; the nodes elsewhere follow the
  bench's LOCKSTEP_SYNC) or realtime (one loop with absolute deadlines for every hosted node).

Both follow one phase schedule built from the nodes' ``PHASE`` (:mod:`hil_common.phases`), and
every frame of the bench's handle goes to the recorder, a python-can listener.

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
import threading
import time
import uuid
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

from bench.bench_node import BenchNode
from bench.bus_check import check_bus
from bench.drivers import BUS_TIMING_SCOPES, LockstepDriver, RealtimeDriver
from bench.metrics import accumulator, expected_periods, results
from bench.node_host import NodeHost, build_ecu_node, build_plant_node  # noqa: F401  (public here too)
from bench import prestart
from bench.plot_worker import PlotWorker
from bench.recorder import Recorder
from bench.report import write_report
from bench.runtime_report import runtime_verdicts
from bench.scenario import Scenario
from hil_common.bus import BusSettings, open_bus
from hil_common.bus_faults import check_placement
from hil_common.busload import DEFAULT_LOAD_LIMIT
from hil_common.codec import Codec
from hil_common.contract import BENCH, PLANT
from hil_common.errors import (BenchError, ConfigError, InfrastructureError, NodeFailure, OutputError,
                               RunInterrupted, must_be)
from hil_common.realtime_os import RealtimeOptions
from hil_common.textfile import check_output_folder

log = logging.getLogger(__name__)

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
    real_ecu: bool = False  #: a production ECU is on the bus (realtime): the same as attach=("ecu",)
    attach: tuple[str, ...] = ()  #: roles ("plant", "ecu") started by someone else on the bus
    processes: bool | None = None  #: None: processes exactly when the bus is shared
    #: lockstep on the embedded bus: frames take their wire time at --bitrate: None (off), "ecu" (the ECU's
    #: traffic; the bench's own instrumentation as if on a channel of its own) or "all" (True: "ecu")
    bus_timing: str | bool | None = None
    realtime: RealtimeOptions = field(default_factory=RealtimeOptions)  #: the bench PC's options
    on_progress: Callable[["Orchestrator"], None] | None = None
    #: realtime: a dashboard whose ``on_progress`` copies a snapshot a piece per call (a
    #: bench.dashboard.LiveDashboard with a renderer process): its ``due()`` says when a piece waits
    #: (the calls are made only then, when the slack fits one), its ``late()`` when the snapshot is so
    #: late that the next piece is made without the slack
    progress_pieces: object | None = None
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
    #: callables handed every frame the recorder logs, in order, besides the run's metrics (live tools, tests)
    frame_sinks: tuple[Callable, ...] = ()
    plot_worker: bool = True  #: lockstep: draw the plots in a worker process started with the run
    #: write bus.mf4 in a child process (bench.mf4_process): the CLI's ``run``, which has not imported
    #: asammdf (the import and the appends stay off the run's core); realtime runs always do
    mf4_process: bool = False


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
                              "cannot follow the lockstep clock (a soft ECU you started yourself can: --attach ecu).")
        self.attached = tuple(dict.fromkeys(tuple(options.attach) + (("ecu",) if options.real_ecu else ())))
        self.processes = (not settings.is_embedded) if options.processes is None else options.processes
        if self.processes and settings.is_embedded:
            raise ConfigError("`--interface` must name a shared bus for node processes (for example --interface "
                              "socketcan --channel vcan0), got the embedded bus.")
        self.bus_timing = "ecu" if options.bus_timing is True else (options.bus_timing or None)
        if self.bus_timing is not None:
            if self.bus_timing not in BUS_TIMING_SCOPES:
                raise ConfigError(must_be("--bus-timing", f"one of {list(BUS_TIMING_SCOPES)}", self.bus_timing))
            self._check_bus_timing()
        check_placement(scenario.bus_faults, clock=self.clock, embedded=settings.is_embedded,
                        all_hosted=not (self.processes or self.attached), bus_timing=self.bus_timing is not None)
        self.codec = Codec()
        self.bus_load = check_bus(scenario, settings, limit=options.bus_load_limit, force=options.force_bus_load,
                                  modelled=self.bus_timing)
        self.periods = expected_periods(scenario, self.codec)
        self.tick_s = scenario.lockstep_tick_s if self.clock == "lockstep" else None
        # validates what the nodes check, on no bus yet
        self.host = NodeHost(scenario, settings, self.clock, processes=self.processes, attached=self.attached,
                             stall_timeout_s=options.stall_timeout_s)
        check_output_folder(options.logs_dir, "--logs")
        self.stop_event = threading.Event() if options.stop is None else options.stop
        self.run_dir: Path | None = None
        self.bench: BenchNode | None = None
        self.recorder: Recorder | None = None
        self.accumulator = None  #: the run's metrics, fed by the recorder (bench.metric_stream.RunAccumulator)
        self.plotter: PlotWorker | None = None  #: lockstep: the plots' worker process, warming up during the run
        self.driver: LockstepDriver | RealtimeDriver | None = None
        self.epoch: float | None = None  #: realtime: t = 0 as seconds since 1970
        self.epoch_monotonic_ns: int | None = None  #: realtime: t = 0 on the monotonic clock
        self.cleanup_notes: list[str] = []
        self._buses = []
        self._run_info: dict = {}

    def _check_bus_timing(self) -> None:
        if self.clock != "lockstep":
            raise ConfigError("`--bus-timing` is for lockstep runs (a realtime bus has its own timing), got "
                              f"--clock {self.clock}")
        if not self.settings.is_embedded or self.processes or self.attached:
            raise ConfigError("`--bus-timing` needs the embedded bus with every node hosted by the bench (no "
                              "--interface, no --attach): a shared bus has its own timing")
        if self.settings.config.get("bitrate") is None:
            raise ConfigError("`--bus-timing` needs the bitrate to model: give --bitrate (and --data-bitrate for "
                              "CAN FD)")

    @property
    def local_nodes(self) -> list:
        """The plant and ECU nodes hosted in this process."""
        return self.host.hosted

    # -- the run -------------------------------------------------------------------------
    def run(self) -> RunResult:
        self.run_dir = make_run_dir(self.options.logs_dir, self.scenario, self.clock)
        status, error, recorder, internal = "completed", None, None, None
        try:
            self._write_run_info()
            if self.clock == "lockstep" and self.options.plot_worker:
                self.plotter = PlotWorker.start()
            else:  # a realtime run draws its plots itself: no worker warming up beside its deadlines
                prestart.discard(prestart.PLOTS)
            # the figures, frame by frame as they are logged; in lockstep a chunk at a time, compiled
            # where the nodes in this process have run numba's kernels already (its first call: 0.3-0.5 s)
            self.accumulator = accumulator(self.scenario, compiled=self.clock == "lockstep" and bool(self.host.hosted))
            recorder = self.recorder = Recorder(self.run_dir, lockstep=self.clock == "lockstep",
                                                log_epoch=self.options.log_epoch,
                                                sinks=(self.accumulator, *self.options.frame_sinks),
                                                fd=any(m.is_fd for m in self.scenario.mapping.catalogue.messages),
                                                mf4_process=self.options.mf4_process)
            self.host.probe(lambda settings: open_bus(settings))  # the bench's own trouble with the bus is told as such, before any node starts
            self.host.start(self.run_dir, self._open, ready_timeout_s=self.options.ready_timeout_s,
                            stop=self.stop_event)
            # The bench's handle opens when every node is ready: its queue holds nothing from before the
            # measurement (node processes in realtime send from READY on; a backlog of their start-up
            # would eat the run's time), and no frame it hears is older than the epoch.
            if self.clock == "realtime":
                self.driver = RealtimeDriver(self, self.options.realtime)
                recorder.wait_for_mf4_writer(self.stop_event)  # its child's imports done before the first deadline
                self._check_stop()
                self.driver.prepare()  # its slow set-up (a full collection, mlockall) before t = 0
                self.epoch = recorder.start_clock()  # t = 0 of frames and headers
                self.epoch_monotonic_ns = time.monotonic_ns()
            bus = self._open(self.settings, receive_own_messages=True)
            self.bench = BenchNode(bus, self.scenario, periods=self.periods, codec=self.codec)
            self._check_stop()
            if self.clock == "lockstep":
                self.driver = LockstepDriver(self, bus_timing=self.bus_timing)
            self.driver.execute()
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
            if isinstance(self.driver, RealtimeDriver):
                self.driver.release()
            self._stop_nodes()
        if recorder is None:
            if self.plotter is not None:
                self.plotter.stop()
            raise OutputError(error or f"{self.run_dir}: cannot write the run folder")
        try:
            result = self._finish(recorder, status, error)
        finally:
            if self.plotter is not None:
                self.plotter.stop()
        if internal is not None:
            raise internal
        return result

    def _finish(self, recorder: Recorder, status: str, error: str | None) -> RunResult:
        self._write_run_end(status, error)
        failure = self.bounded("closing the bus logs", recorder.close_frames, 60.0)
        metrics = results(self.accumulator, bus_load=self.bus_load)
        if self.plotter is not None:  # it draws while the MF4 copy is written
            self.plotter.send(self.run_dir, metrics, self.accumulator.plot_data)
        failure = self.bounded("writing the MF4 copy of the bus log", recorder.close_copies, 60.0) or failure
        if isinstance(failure, OutputError) and status != "error":
            status, error = "error", str(failure)
        metrics["log"] = {"complete": failure is None, "frames": recorder.frames,
                          "problem": None if failure is None else f"closing the logs: {failure!r}",
                          "notes": recorder.notes,
                          "times_clamped": recorder.times_clamped, "backward_steps": recorder.backward_steps,
                          "max_backward_s": recorder.max_backward_s}
        nodes = self.host.summaries()
        metrics["run"] = {"status": status, "error": error, "clock": self.clock, "bus": self.settings.describe(),
                          "processes": self.processes, "real_ecu": self.options.real_ecu,
                          "placement": self.host.describe(), "realtime": self._realtime_summary(nodes),
                          "tick_s": self.tick_s, "nodes": nodes, "cleanup": self.cleanup_notes}
        if isinstance(self.driver, LockstepDriver) and self.driver.wire is not None:
            metrics["bus_timing"] = self.driver.timing_summary()
        if isinstance(self.driver, LockstepDriver) and self.driver.faults is not None:
            metrics["bus_faults"] = self.driver.faults.summary()
        metrics["verdicts"] += runtime_verdicts(self.scenario.thresholds, metrics["run"]["realtime"], self.clock)
        metrics["passed"] = all(v["passed"] for v in metrics["verdicts"]) and metrics["passed"]
        if status != "completed":
            metrics["passed"] = False
        try:
            write_report(self.run_dir, metrics, self.accumulator.plot_data, self.plotter)
        finally:
            self.accumulator.plot_data.close()
        return RunResult(self.run_dir, metrics, status, error)

    def _realtime_summary(self, node_summaries: dict) -> dict:
        """Per node (hosted on the bench's loop, or in its own process): lateness and compute figures."""
        if self.clock != "realtime":
            return {}
        out = self.driver.summary() if isinstance(self.driver, RealtimeDriver) else {}
        nodes = dict(out.get("nodes", {}))
        for name, summary in node_summaries.items():
            if name not in nodes and isinstance(summary, dict) and "realtime" in summary:
                nodes[name] = summary["realtime"]
        out["nodes"] = nodes
        return out

    def realtime_live(self) -> dict:
        """Per hosted node on the realtime loop: steps, overruns, worst lateness (for the dashboard)."""
        return self.driver.live() if isinstance(self.driver, RealtimeDriver) else {}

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
                          "nodes": self.host.describe(), "bus_timing": self.bus_timing,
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
    def _stop_nodes(self) -> None:
        """Every step bounded in time: a hung step must not hang the bench."""
        stop_sent = isinstance(self.driver, LockstepDriver) and self.driver.stop_sent
        self.host.stop(told_to_stop=stop_sent)
        for bus in self._buses:
            self.bounded(f"shutting down {bus.channel_info}", bus.shutdown, 5.0)
        self._buses.clear()

    def progress(self) -> None:
        if self.options.on_progress is not None:
            self.options.on_progress(self)

    def bounded(self, what: str, step: Callable[[], None], limit_s: float = CLEANUP_STEP_S) -> BaseException | None:
        """Run one cleanup step, bounded in time (see :func:`_bounded`); its trouble goes to the cleanup notes."""
        return _bounded(what, step, limit_s, self.cleanup_notes)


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
