"""The two drivers of a run: lockstep (virtual time) and realtime (one loop, absolute deadlines).

Both step the nodes the bench hosts itself (always the BENCH node; the plant and the ECU when they
are hosted, :mod:`bench.node_host`) in the order of the run's phase schedule, and both hand every
frame of the bench's handle to the same two takers: the recorder (a python-can listener: every
frame, the bench's own included) and the bench node (the frames it receives).

* :class:`LockstepDriver`: :class:`hil_common.lockstep.LockstepScheduler` tick by tick; nodes
  elsewhere follow LOCKSTEP_SYNC. With ``bus_timing`` the embedded bus delivers each frame after its
  wire time (:mod:`hil_common.wire`).
* :class:`RealtimeDriver`: :class:`hil_common.clock.RealtimeRunner` with every hosted node on one
  thread (the ACT nodes due :data:`PHASE_OFFSET_FRACTION` of a period after the SENSE nodes), and
  the run's housekeeping (flushing the log, the dashboard's snapshot, watching node
  processes and silence, the stop flag) in the slack before each deadline, each task only when
  its measured cost fits the slack (or when it is overdue), never in another thread.
"""

from __future__ import annotations

import gc
import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

from hil_common.bus_faults import install as install_bus_faults
from hil_common.clock import RealtimeRunner, node_receiver
from hil_common.contract import ECU, PLANT, messages_received_by, messages_sent_by
from hil_common.embedded_bus import channel_of
from hil_common.errors import BenchError, ConfigError, NodeFailure, RunInterrupted
from hil_common.lockstep import LockstepMaster, LockstepScheduler, node_taker
from hil_common.quantities import COMMANDS, REQUEST, SENSORS, STATUS
from hil_common.realtime_gc import no_gc_pauses
from hil_common.realtime_os import RealtimeOptions, apply, restore
from hil_common.wire import WireModel

log = logging.getLogger(__name__)

#: lockstep: every this many ticks node processes are checked, progress shown, and the log flushed
#: when FLUSH_PERIOD_S of wall time passed since its last flush (a flush is a system call: once per
#: tick it cost more than the plant's model; every 50 ticks, a loop at 20x real time would flush every 2.5 ms)
FLUSH_TICKS = 50
FLUSH_PERIOD_S = 0.05  #: at most this much wall time unflushed in lockstep
#: realtime: the "flush log" task's period: a flush writes the ASC lines of the frames since the
#: last (about 1.4 us a frame) in the loop's slack, which must hold it: 10 ms of frames is ~70 us
FLUSH_PERIOD_REALTIME_S = 0.01
#: realtime: the "progress" task's period; with a dashboard that copies a snapshot a piece at a time
#: (RunOptions.progress_pieces), the period between its pieces
PROGRESS_PERIOD_REALTIME_S, PROGRESS_PIECE_PERIOD_S = 0.1, 0.002
#: the log copies (BLF, MF4) of a realtime run: a piece every 1 ms of slack while a chunk waits;
#: forced when this many chunks (64 frames each) wait, so that memory stays bounded
COPY_PERIOD_REALTIME_S, COPIES_PENDING_URGENT = 0.001, 8
BENCH_PERIOD_S = 1e-3  #: the bench node's step period in realtime (its events are on a 1 ms grid)
#: the ACT phase's offset after the SENSE deadlines, as a fraction of the shortest node period: the
#: ECU samples 250 us after the plant's 1 ms deadline, once the plant and bench have done their work
#: (about 100 us), so its start waits on its own deadline, not behind the other nodes' steps
PHASE_OFFSET_FRACTION = 0.25
#: what ``--bus-timing`` puts on the timed wire: the ECU's traffic (what it sends and receives; the
#: bench's own instrumentation, truth and plant status, as if on a channel of its own), or every frame
BUS_TIMING_SCOPES = ("ecu", "all")


def bench_taker(bench, recorder) -> Callable:
    """What takes a frame of the bench's handle: the recorder always, the bench node what it receives.

    On the embedded bus a frame's ``is_rx`` is the bus's own (False for the bench's echoed frames).
    On a shared bus the direction is decided by the identifier: a frame the bench sends is one of
    its own messages (:func:`own_keys`). SocketCAN cannot tell: python-can marks every frame made
    on the local host as sent (``MSG_DONTROUTE``), so on vcan, where every node is local, every
    frame would look like the bench's own.
    """
    record, handle = recorder.on_message_received, bench.handle_frame
    if channel_of(bench.bus) is not None:
        def take(msg, arrival_ns: int) -> None:
            record(msg)
            if msg.is_rx:
                handle(msg, arrival_ns, int(msg.timestamp * 1e9))

        def take_all(frames, stamp_s: float, stamp_ns: int) -> None:  # the lockstep scheduler's batch form
            stamp_frame_ns = int(stamp_s * 1e9)
            for msg in frames:
                record(msg)
                if msg.is_rx:
                    ts = msg.timestamp
                    if ts == stamp_s:
                        handle(msg, stamp_ns, stamp_frame_ns)
                    else:
                        handle(msg, int(round(ts * 1e9)), int(ts * 1e9))

        take.take_all = take_all
        return take
    own = own_keys(bench)

    def take_shared(msg, arrival_ns: int) -> None:
        sent = (msg.arbitration_id, bool(msg.is_extended_id)) in own
        msg.is_rx = not sent  # a received frame is this handle's own object: setting it is safe
        record(msg)
        if not sent:
            handle(msg, arrival_ns, int(msg.timestamp * 1e9))

    return take_shared


def own_keys(bench) -> frozenset[tuple[int, bool]]:
    """(identifier, extended) of every message the bench sends on its handle: its node's and the lockstep sync."""
    from hil_common.clock import SYNC_MESSAGE

    sync = bench.codec[SYNC_MESSAGE]
    return frozenset({(e.frame_id, bool(e.is_extended)) for e in bench.tx.values()} | {(sync.frame_id, False)})


def ecu_traffic(mapping, own_db) -> list[str]:
    """The messages the ECU sends or receives: the mapping's sensor, command, status and request
    messages, and the bench's own messages the ECU receives (PLANT_STATUS), lockstep excluded."""
    names = [spec.name for group in (SENSORS, COMMANDS, STATUS, REQUEST) for spec in mapping.messages_of(group)]
    names += [m.name for m in messages_sent_by(ECU, own_db) + messages_received_by(ECU, own_db)
              if m.name in mapping.catalogue.own and m.name not in mapping.messages]
    return [n for n in dict.fromkeys(names) if not n.startswith("LOCKSTEP_")]


# -- lockstep ---------------------------------------------------------------------------------
class LockstepDriver:
    """Virtual time, tick by tick, for every node of the run (see the module docstring).

    Args:
        run: the orchestrator (scenario, options, host, bench, recorder, codec, stop event).
        bus_timing: deliver frames after their wire time at the bus's bitrates (embedded bus only):
            None, or one of :data:`BUS_TIMING_SCOPES`.
    """

    def __init__(self, run, *, bus_timing: str | None = None):
        self.run, self.bus_timing = run, bus_timing
        self.wire: WireModel | None = None
        self.faults = None  #: the bus faults' layer on the channel (hil_common.bus_faults), if any
        self.stop_sent = False
        self.scheduler: LockstepScheduler | None = None
        #: the tick loop's cost: wall and CPU seconds (this thread) and ticks run (benchmarks read it)
        self.loop_figures: dict = {"wall_s": 0.0, "cpu_s": 0.0, "ticks": 0}

    def execute(self) -> None:
        run = self.run
        bench, recorder, host, options = run.bench, run.recorder, run.host, run.options
        channel = channel_of(bench.bus)
        take = bench_taker(bench, recorder)
        receivers = [(bench.bus, take, bench.NAME)] + [(n.bus, node_taker(n), n.NAME) for n in host.hosted]
        master = None
        if host.remote:
            master = LockstepMaster(bench.bus, run.tick_s, host.remote, codec=run.codec,
                                    on_frame=lambda m: take(m, self.scheduler.arrival_ns(m)),
                                    ack_timeout_s=options.ack_timeout_s, liveness=host.liveness,
                                    stop=run.stop_event)
        self.scheduler = sched = LockstepScheduler(run.tick_s, host.schedule(bench), [bench] + host.hosted,
                                                   receivers=receivers, master=master, channel=channel,
                                                   frame_time="stamp" if channel is not None else "tick")
        if channel is None:
            recorder.use_clock(lambda: sched.now_ns * 1e-9)
        if self.bus_timing:
            self.wire = self._wire(channel)
        if run.scenario.bus_faults:
            if channel is None or host.remote:
                raise ConfigError("[[bus_fault]] steps need the embedded bus with every node hosted by the bench")
            self.faults = install_bus_faults(channel, run.scenario.bus_faults, tick_s=run.tick_s)
        ticks = int(math.ceil(run.scenario.duration / run.tick_s - 1e-9)) + 1
        recorder.start_clock()
        stopped, pace, run_tick = run.stop_event.is_set, options.pace, sched.tick
        # The heap built so far (numpy, numba, cantools, the run's nodes) out of the collector's scans while
        # the loop runs: a full collection of it in the loop cost ~110 ms of CPU (a run in three had one)
        # and every young collection a few times more. The collector stays on for what the loop allocates.
        # A caller that froze the heap itself keeps its own arrangement (nothing is frozen or thawed here).
        freeze = gc.get_freeze_count() == 0
        if freeze:
            gc.freeze()
        wall0, cpu0 = time.monotonic(), time.thread_time()
        tick, flushed = 0, -math.inf
        try:
            for tick in range(ticks):
                if stopped():
                    raise RunInterrupted(f"stopped at lockstep tick {tick} (t = {tick * sched.tick_ns * 1e-9:.6f} s)")
                if pace:
                    run.stop_event.wait(max(0.0, wall0 + tick * sched.tick_ns * 1e-9 / pace - time.monotonic()))
                run_tick(tick)
                if tick % FLUSH_TICKS == 0:
                    if time.monotonic() - flushed >= FLUSH_PERIOD_S:
                        recorder.flush()
                        flushed = time.monotonic()
                    host.check()
                    run.progress()
        finally:
            self.loop_figures = {"wall_s": time.monotonic() - wall0, "cpu_s": time.thread_time() - cpu0,
                                 "ticks": tick + 1}
            if freeze:
                gc.unfreeze()
            # the run's own outcome matters more than a failed goodbye
            self.stop_sent = run.bounded("the lockstep STOP", sched.stop) is None
        run.progress()

    def _wire(self, channel) -> WireModel:
        run = self.run
        if channel is None or run.host.remote:
            raise ConfigError("`--bus-timing` needs the embedded bus with every node hosted by the bench (no node "
                              "processes, nothing attached): a shared bus has its own timing")
        bitrate = run.settings.config.get("bitrate")
        if bitrate is None:
            raise ConfigError("`--bus-timing` needs the bus's bitrate: give --bitrate (and --data-bitrate for CAN FD)")
        catalogue = run.scenario.mapping.catalogue  # the ECU's catalogue joined with the bench's own messages
        deadlines = {catalogue.message(name).frame_id: period for name, period in run.periods.items()}
        timed = None
        if self.bus_timing == "ecu":
            timed = {catalogue.message(name).frame_id for name in ecu_traffic(run.scenario.mapping, run.codec.db)}
        wire = WireModel(bitrate, run.settings.config.get("data_bitrate"), deadlines, timed)
        channel.use_wire(wire)
        return wire

    def timing_summary(self) -> dict | None:
        """Per message (by name): delivered, missed, late, queueing delay and latency; None without a wire."""
        if self.wire is None:
            return None
        summary = self.wire.summary()
        by_id = {m.frame_id: m.name for m in self.run.scenario.mapping.catalogue.messages}
        summary["messages"] = {by_id.get(i, hex(i)): t for i, t in summary["messages"].items()}
        return summary


# -- realtime ---------------------------------------------------------------------------------
@dataclass
class Task:
    """Housekeeping of the realtime loop: run every ``period_s``, when its cost fits the slack.

    Its cost fits when twice its worst cost so far (plus the margin) does; a task made of pieces of
    unlike cost (``by_mean``) is judged by twice its mean instead: its worst piece, the rarest, would
    never fit. A task with ``waiting`` is due only while that says work waits, and overdue when
    ``urgent`` says so (instead of four periods after it was due)."""

    name: str
    period_s: float
    run: Callable[[], None]
    waiting: Callable[[], bool] | None = None
    urgent: Callable[[], bool] | None = None
    by_mean: bool = False
    due_ns: int = 0
    runs: int = 0
    cost_max_ns: int = 0
    cost_total_ns: int = 0
    forced: int = 0  #: runs without the slack for it (overdue: four periods, or ``urgent``)

    def need_ns(self) -> int:
        """The slack this task wants before it runs unforced (the margin aside)."""
        if self.by_mean and self.runs:
            return 2 * self.cost_total_ns // self.runs
        return 2 * self.cost_max_ns

    def overdue(self, now_ns: int) -> bool:
        if self.urgent is not None:
            return self.urgent()
        return now_ns - self.due_ns > 4 * self.period_s * 1e9

    def summary(self) -> dict:
        return {"runs": self.runs, "forced": self.forced, "cost_mean_s": self.cost_total_ns / self.runs * 1e-9
                if self.runs else None, "cost_max_s": self.cost_max_ns * 1e-9 if self.runs else None}


@dataclass
class Housekeeping:
    """The realtime loop's ``idle`` hook: at most one task per call (see :class:`Task`)."""

    tasks: list[Task]
    margin_ns: int = 50_000
    halt: threading.Event = field(default_factory=threading.Event)
    error: BaseException | None = None

    def __call__(self, now_ns: int, slack_ns: int) -> None:
        for task in self.tasks:
            if now_ns < task.due_ns or (task.waiting is not None and not task.waiting()):
                continue
            overdue = task.overdue(now_ns)
            if not overdue and slack_ns < task.need_ns() + self.margin_ns:
                continue
            start = time.monotonic_ns()
            try:
                task.run()
            except BenchError as exc:
                self.error = exc
                self.halt.set()
            cost = time.monotonic_ns() - start
            task.runs += 1
            task.forced += overdue
            task.cost_total_ns += cost
            task.cost_max_ns = max(task.cost_max_ns, cost)
            task.due_ns = now_ns + int(task.period_s * 1e9)
            return


class RealtimeDriver:
    """Every hosted node on one realtime loop, the bench's housekeeping in its slack.

    Args:
        run: the orchestrator.
        rt: the bench PC's options (priority, affinity, memory lock, spin finish).
    """

    def __init__(self, run, rt: RealtimeOptions | None = None):
        self.run = run
        self.rt = rt or RealtimeOptions()
        self.runner: RealtimeRunner | None = None
        self.housekeeping: Housekeeping | None = None
        self.applied = None
        self._no_gc = None

    def prepare(self) -> None:
        """The loop's slow set-up, to be done before the run's t = 0 is fixed (the orchestrator does).

        A full garbage collection before freezing the heap (~100 ms with numpy, scipy, numba and
        cantools loaded) and ``mlockall`` (~100 ms more) would otherwise come after t = 0: every
        node's first deadlines would be missed, counted as overruns, and the plant would start with
        its valve command already timed out. Undone by :meth:`release`.
        """
        if self._no_gc is not None:
            return
        self._no_gc = no_gc_pauses()
        self._no_gc.__enter__()
        self.applied = apply(self.rt)  # on this thread: the one that runs the loop

    def release(self) -> None:
        """Undo :meth:`prepare` (idempotent; the orchestrator calls it however the run ended)."""
        if self.applied is not None and self._no_gc is not None:
            restore(self.applied)
        if self._no_gc is not None:
            no_gc, self._no_gc = self._no_gc, None
            no_gc.__exit__(None, None, None)

    def execute(self) -> None:
        run = self.run
        bench, recorder, host = run.bench, run.recorder, run.host
        nodes = [bench] + host.hosted
        periods = {bench.NAME: BENCH_PERIOD_S, **{n.NAME: n.grid_ns * 1e-9 for n in host.hosted}}
        receivers = [(bench.bus, bench_taker(bench, recorder), bench.NAME)] + [node_receiver(n) for n in host.hosted]
        self.housekeeping = hk = Housekeeping([
            Task("stop flag", 0.01, lambda: hk.halt.set() if run.stop_event.is_set() else None),
            Task("flush log", FLUSH_PERIOD_REALTIME_S, recorder.flush, by_mean=True),  # its lines vary in number
            Task("log copies", COPY_PERIOD_REALTIME_S, recorder.copy_step, by_mean=True,
                 waiting=lambda: recorder.copies_pending() > 0,
                 urgent=lambda: recorder.copies_pending() >= COPIES_PENDING_URGENT),
            Task("watch nodes", 0.05, self._watch),
            self._progress_task(),
        ])
        offset = PHASE_OFFSET_FRACTION * min(periods.values())
        self.runner = runner = RealtimeRunner(nodes, periods=periods, schedule=host.schedule(bench),
                                              receivers=receivers, spin_s=self.rt.spin_s, idle=hk,
                                              phase_offset_s=offset)
        epoch = run.epoch
        mono0 = runner.start_clock(run.epoch_monotonic_ns)
        channel = channel_of(bench.bus)
        if channel is not None:  # one clock: the nodes' monotonic time, as seconds since 1970
            channel.set_clock(lambda: epoch + (time.monotonic_ns() - mono0) * 1e-9)
        self.prepare()  # a no-op when the orchestrator did it before t = 0
        try:
            runner.run(hk.halt, run.scenario.duration)
        finally:
            self.release()
            recorder.flush()
        if hk.error is not None:
            raise hk.error
        if run.stop_event.is_set():
            raise RunInterrupted(f"stopped at t = {runner.now_ns() * 1e-9:.3f} s")

    def _progress_task(self) -> Task:
        """The dashboard's task: a piece of a snapshot whenever one waits (judged by the pieces' mean
        cost: each piece fits the slack that the whole snapshot never fitted), or plain progress."""
        run = self.run
        pieces = run.options.progress_pieces
        if pieces is None:
            return Task("progress", PROGRESS_PERIOD_REALTIME_S, run.progress)
        return Task("progress", PROGRESS_PIECE_PERIOD_S, run.progress, waiting=pieces.due, urgent=pieces.late,
                    by_mean=True)

    def _watch(self) -> None:
        self.run.host.check()
        self._check_silence()

    def _check_silence(self) -> None:
        """A node whose main message has not arrived for the silence limit has fallen silent."""
        run = self.run
        now_ns = self.runner.now_ns()
        limit = run.options.silence_limit_s
        mapping = run.scenario.mapping  # the plant's truth and the ECU's command: each node's main message
        watched = [(PLANT, mapping.binding("true_position").message), (ECU, mapping.binding("current_demand").message)]
        if ECU in run.host.attached_names:  # watched through the plant's truth and the bench's checks
            watched = watched[:1]
        for node, message in watched:
            last = run.bench.monitors[message].last_arrival_ns
            silent_s = (now_ns - last) * 1e-9 if last is not None else now_ns * 1e-9
            if silent_s > (limit if last is not None else max(5.0, 10 * limit)):
                raise NodeFailure(f"{node} fell silent: no {message} for {silent_s:.2f} s "
                                  "(CLUTCH_BENCH_SILENCE_LIMIT sets this bound)", node=node)

    def live(self) -> dict:
        """Per node: steps, overruns, worst lateness so far (what a dashboard shows, cheap to copy)."""
        if self.runner is None:
            return {}
        return {name: stats.live() for name, stats in self.runner.all_stats().items()}

    def summary(self) -> dict:
        """Per node: the lateness and compute distributions; the housekeeping's costs; the options."""
        if self.runner is None:
            return {}
        out = {"nodes": {name: s.summary() for name, s in self.runner.all_stats().items()},
               "options": self.rt.describe(), "phase_offset_s": self.runner.phase_offset_ns * 1e-9}
        if self.applied is not None:
            out["effective"] = self.applied.effective
            out["not_applied"] = self.applied.notes
        if self.housekeeping is not None:
            out["housekeeping"] = {t.name: t.summary() for t in self.housekeeping.tasks}
        return out
