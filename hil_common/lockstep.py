"""The bench's side of virtual time: the nodes it hosts, stepped directly, and nodes elsewhere, by sync.

Each tick runs the phases of the run's :class:`~hil_common.phases.PhaseSchedule` in order (SENSE:
the plant advances to the tick's time and publishes its measurements; ACT: the ECU computes from
them and publishes its command, which the plant holds over the next tick): a sampled-data loop
with an exact zero-order hold.

* **In-process nodes** (:class:`LockstepScheduler`) get their time as an argument: before a phase
  every hosted node is handed the frames queued for it, then the nodes acting in the phase step.
  No frame carries time to them, and nothing waits.
* **Nodes elsewhere** (node processes the bench started, nodes a user started and attached) follow
  LOCKSTEP_SYNC frames (:class:`LockstepMaster`): for each phase in which one of them acts, the
  master sends the sync and waits for every such node's LOCKSTEP_ACK; since a node sends its frames
  before its ack and the bus delivers in order, every frame of the phase has then arrived.

Virtual time does not depend on how fast the machine is, and neither may the outcome: the master
waits for a node that is alive as long as it takes, up to ``ack_timeout_s`` (generous,
configurable), and fails at once for a node that is dead (the ``liveness`` callback says so: a
process that exited, or one that has used no CPU for too long). While it waits it checks its
``stop`` event, so an interrupt ends the wait at once.

On the embedded bus every frame is stamped with the tick's virtual time by the bus itself
(:meth:`~hil_common.embedded_bus.EmbeddedChannel.set_time`); with a wire model (``--bus-timing``)
a frame still on the wire when a tick's phases end is delivered, stamped with the instant its last
bit left the wire, before the phases of the tick in which that instant falls (the nodes act only
at tick instants, so they see it at their next step; its delay is recorded exactly).
"""

from __future__ import annotations

import inspect
import threading
import time
from typing import Callable, Iterable

import can

from hil_common.clock import SYNC_MESSAGE, ack_message, ack_signals
from hil_common.codec import Codec
from hil_common.embedded_bus import channel_of
from hil_common.errors import BenchError, NodeFailure, RunInterrupted, must_be
from hil_common.node import NodeABC
from hil_common.phases import Phase, PhaseSchedule

MAX_TICK_PERIOD_US = 65535
DEFAULT_ACK_TIMEOUT_S = 600.0
POLL_S = 0.05  #: longest single wait on the bus, so the stop event and liveness are seen promptly

#: ``liveness(node, waiting_since)``: None while the node is alive, else why it is not.
Liveness = Callable[[str, float], "str | None"]
#: a bus handle, what takes its frames (``take(frame, arrival_ns)``) and whose they are (for a crash).
#: A taker may also carry ``take.take_all(frames, stamp_s, stamp_ns)``: a batch of an embedded handle's
#: frames in one call, a frame stamped ``stamp_s`` (the tick's time) arriving at ``stamp_ns``, any
#: other at its own stamp (what ``take`` one by one would be given, without a call per frame).
Receiver = tuple[can.BusABC, Callable[[can.Message, int], None], str]


def check_tick(tick_s: float) -> int:
    """The tick in whole microseconds.

    Raises:
        ValueError: not a whole number of microseconds in 1..65535 (what LOCKSTEP_SYNC carries).
    """
    if isinstance(tick_s, bool) or not isinstance(tick_s, (int, float)) or not 0 < tick_s < float("inf"):
        raise ValueError(must_be("tick_s", "a whole number of microseconds in 1..65535", tick_s))
    tick_us = tick_s * 1e6
    if not abs(tick_us - round(tick_us)) <= 1e-6 or not 1 <= round(tick_us) <= MAX_TICK_PERIOD_US:
        raise ValueError(must_be("tick_s", "a whole number of microseconds in 1..65535", tick_s))
    return int(round(tick_us))


class LockstepMaster:
    """Drive virtual time for nodes elsewhere (processes, attached nodes) by sync and acknowledgement.

    Args:
        bus: the bench's bus handle.
        tick_s: virtual time per tick, a whole number of microseconds in 1..65535.
        participants: node name -> the phase it acts in.
        on_frame: called with every frame received while waiting, acknowledgements included.
        codec: the contract's codec.
        ack_timeout_s: the longest wait for an acknowledgement from a node that is alive.
        on_sent: called with every sync sent.
        liveness: tells a dead remote node from a slow one (see :data:`Liveness`).
        stop: set to end the run; a wait then raises :class:`RunInterrupted`.
    """

    def __init__(
        self,
        bus: can.BusABC,
        tick_s: float,
        participants: dict[str, int],
        *,
        on_frame: Callable[[can.Message], None],
        codec: Codec | None = None,
        ack_timeout_s: float = DEFAULT_ACK_TIMEOUT_S,
        on_sent: Callable[[can.Message], None] | None = None,
        liveness: Liveness | None = None,
        stop: threading.Event | None = None,
    ):
        self.tick_us = check_tick(tick_s)
        if isinstance(ack_timeout_s, bool) or not ack_timeout_s > 0:
            raise ValueError(must_be("ack_timeout_s", "a duration > 0 s", ack_timeout_s))
        self.bus = bus
        self.participants = dict(participants)
        self.on_frame = on_frame
        self.on_sent = on_sent
        self.codec = codec or Codec()
        self.ack_timeout_s = ack_timeout_s
        self.liveness = liveness
        self.stop_event = stop
        self.last_tick = 0  #: the last tick advanced (STOP carries it)
        self._sync = self.codec[SYNC_MESSAGE]
        self._acks = {self.codec[ack_message(n)].frame_id: n for n in self.participants}
        self._ack_codec = {fid: self.codec.by_id[fid] for fid in self._acks}
        self._ack_names = {fid: ack_signals(n) for fid, n in self._acks.items()}

    def tick_ns(self, tick: int) -> int:
        return tick * self.tick_us * 1000

    def advance(self, tick: int) -> None:
        """Run every phase of ``tick`` in which a participant acts (nodes elsewhere only)."""
        for phase in (Phase.SENSE, Phase.ACT):
            self.run_phase(tick, phase)

    def run_phase(self, tick: int, phase: int) -> None:
        """Send the sync of ``(tick, phase)`` and wait for the participants acting in it (if any)."""
        self.last_tick = tick
        waiting = {n for n, p in self.participants.items() if p == phase}
        if waiting:
            self._send_sync(tick, phase)
            self._collect_acks(tick, phase, waiting)

    def stop(self) -> None:
        """Tell every node the run is over."""
        self._send_sync(self.last_tick, Phase.STOP)

    def _send_sync(self, tick: int, phase: int) -> None:
        data = self._sync.encode({"SyncTick": tick, "SyncPhase": phase, "TickPeriod": self.tick_us})
        msg = can.Message(arbitration_id=self._sync.frame_id, data=data, is_extended_id=False)
        self.bus.send(msg)
        if self.on_sent is not None:
            self.on_sent(msg)

    def _collect_acks(self, tick: int, phase: int, waiting: set[str]) -> None:
        since = time.monotonic()
        deadline = since + self.ack_timeout_s
        while waiting:
            if self.stop_event is not None and self.stop_event.is_set():
                raise RunInterrupted(f"stopped at lockstep tick {tick}")
            msg = self.bus.recv(timeout=min(POLL_S, max(0.0, deadline - time.monotonic())))
            if msg is None:
                self._check_alive(tick, phase, waiting, since)
                if time.monotonic() > deadline:
                    node = sorted(waiting)[0]
                    raise NodeFailure(
                        f"lockstep tick {tick} phase {phase}: no acknowledgement from {sorted(waiting)} within "
                        f"{self.ack_timeout_s:g} s although alive (hung?); on a machine this slow raise "
                        "--ack-timeout (CLUTCH_BENCH_ACK_TIMEOUT)", node=node)
                continue
            self.on_frame(msg)
            node = self._acks.get(msg.arbitration_id)
            if node is None or len(msg.data) != self._ack_codec[msg.arbitration_id].length:  # (never the bench's own: it sends no ack)
                continue
            ack = self._ack_codec[msg.arbitration_id].decode(bytes(msg.data))
            tick_signal, phase_signal = self._ack_names[msg.arbitration_id]
            if int(ack[tick_signal]) == tick and int(ack[phase_signal]) == phase:
                waiting.discard(node)

    def _check_alive(self, tick: int, phase: int, remote: set[str], since: float) -> None:
        if self.liveness is None:
            return
        for node in sorted(remote):
            reason = self.liveness(node, since)
            if reason is not None:
                raise NodeFailure(f"{node} {reason}; it did not acknowledge lockstep tick {tick} phase {phase}",
                                  node=node)


class LockstepScheduler:
    """One tick's phases for every node of a run: hosted nodes stepped directly, others by the master.

    Args:
        tick_s: virtual time per tick (whole microseconds).
        schedule: the phases and who acts in each (hosted and remote nodes alike).
        hosted: the nodes stepped in this thread.
        receivers: every hosted handle with what takes its frames (default: each node's own
            :meth:`~hil_common.node.NodeABC.handle_frame`); the bench adds its recorder here.
        master: drives the nodes that are not hosted (None when every node is hosted).
        channel: the embedded bus's channel (stamped with virtual time, and its wire model moved
            on); None on a shared bus.
        frame_time: the arrival of a received frame: ``"stamp"`` (its timestamp: the embedded bus
            stamps virtual time) or ``"tick"`` (the tick's time: a shared bus stamps wall time).
    """

    def __init__(self, tick_s: float, schedule: PhaseSchedule, hosted: Iterable[NodeABC], *,
                 receivers: Iterable[Receiver] | None = None, master: LockstepMaster | None = None,
                 channel=None, frame_time: str = "stamp"):
        self.tick_ns = check_tick(tick_s) * 1000
        self.schedule = schedule
        self.hosted = {n.NAME: n for n in hosted}
        self.master = master
        self.channel = channel
        if frame_time not in ("stamp", "tick"):
            raise ValueError(must_be("frame_time", "'stamp' or 'tick'", frame_time))
        self._stamped = frame_time == "stamp"
        remote = set(master.participants) if master is not None else set()
        unknown = set(schedule.names) - set(self.hosted) - remote
        if unknown:
            raise ValueError(must_be("schedule", "nodes that are hosted or driven by the master", sorted(unknown)))
        self._phases = [(phase, [self.hosted[n] for n in names if n in self.hosted], bool(remote & set(names)))
                        for phase, names in schedule.phases]
        receivers = list(receivers) if receivers is not None else [
            (n.bus, node_taker(n), n.NAME) for n in self.hosted.values()]
        #: (handle, taker, its batch taker or None, the handle's embedded channel or None, whose)
        self._receivers = [self._receiver(bus, take, name) for bus, take, name in receivers]
        #: every handle on the channel and every sender on this thread (all nodes hosted): a delivery
        #: with nothing sent since the last one has nothing to hand on (see :meth:`deliver`)
        self._counted = channel is not None and master is None and all(r[3] is channel for r in self._receivers)
        self._sent_before = -1  #: the channel's frames_sent when the last delivery began
        self.now_ns = 0
        self._stamp_s, self._stamp_ns = 0.0, 0  #: the stamp of the tick's frames, and as integer ns
        self.started = False

    def _receiver(self, bus, take, name: str) -> tuple:
        chan = channel_of(bus)
        take_all = getattr(take, "take_all", None) if chan is not None and self._stamped else None
        return bus, take, take_all, chan, name

    def tick(self, tick: int) -> None:
        """Run every phase of ``tick`` (the first call must be tick 0: the nodes start then)."""
        now = self.now_ns = tick * self.tick_ns
        stamp = self._stamp_s = now * 1e-9
        self._stamp_ns = int(round(stamp * 1e9))
        chan = self.channel
        if chan is not None:
            chan.set_time(stamp)
            if chan.wire is not None or chan.faults is not None:
                chan.advance_to(stamp)
        if not self.started:
            for node in self.hosted.values():
                node.start(now)
            self.started = True
        for phase, nodes, remote in self._phases:
            self.deliver()
            for node in nodes:
                try:
                    node.step(now)
                except BenchError:
                    raise
                except Exception as exc:  # a crash of a hosted node fails the run, naming the node
                    raise NodeFailure(f"{node.NAME} crashed: {exc!r}", node=node.NAME) from exc
            if remote:
                self.master.run_phase(tick, phase)
        self.deliver()

    def deliver(self) -> None:
        """Hand every hosted handle's queued frames to what takes them (an embedded handle's all at once).

        On the embedded bus with every sender on this thread, a frame is queued only by a send (which
        the channel counts) or by the wire model or bus faults (which deliver on their own time): when
        neither is in use and nothing was sent since the last delivery began, every queue is empty.
        """
        chan = self.channel
        if self._counted and chan.wire is None and chan.faults is None:
            sent = chan.frames_sent
            if sent == self._sent_before:
                return
            self._sent_before = sent
        now, stamped, stamp_s, stamp_ns = self.now_ns, self._stamped, self._stamp_s, self._stamp_ns
        for bus, take, take_all, chan, name in self._receivers:
            try:
                if take_all is not None:
                    sent = chan.frames_sent
                    frames = bus.take_pending()
                    while frames:
                        take_all(frames, stamp_s, stamp_ns)
                        if chan.frames_sent == sent:
                            break  # no taker sent a frame in reply: nothing more is queued
                        sent = chan.frames_sent
                        frames = bus.take_pending()
                elif chan is not None:
                    while frames := bus.take_pending():  # a frame a taker sends in reply is taken too
                        for msg in frames:
                            take(msg, int(round(msg.timestamp * 1e9)) if stamped else now)
                else:
                    while (msg := bus.recv(0)) is not None:
                        take(msg, int(round(msg.timestamp * 1e9)) if stamped else now)
            except BenchError:
                raise
            except Exception as exc:
                raise NodeFailure(f"{name} crashed: {exc!r}", node=name) from exc

    def arrival_ns(self, msg: can.Message) -> int:
        """The arrival time the scheduler gives a frame (see ``frame_time``)."""
        return int(round(msg.timestamp * 1e9)) if self._stamped else self.now_ns

    def stop(self) -> None:
        """The run is over: nodes elsewhere are told (hosted nodes simply are not stepped again)."""
        if self.master is not None:
            self.master.stop()
        self.deliver()


def node_taker(node: NodeABC) -> Callable[[can.Message, int], None]:
    """A node's frames to its :meth:`~hil_common.node.NodeABC.handle_frame`, arriving when they are stamped.

    Its batch form (``take_all``, see :data:`Receiver`) passes over the frames of messages of the
    catalogues the node does not consume (:func:`passed_over`): they cost the node a call that does
    nothing with them.
    """
    handle = node.handle_frame
    skip = passed_over(node)

    def take(msg: can.Message, arrival_ns: int) -> None:
        handle(msg, arrival_ns, arrival_ns)

    def take_all(frames, stamp_s: float, stamp_ns: int) -> None:
        for msg in frames:
            fid = msg.arbitration_id
            if (fid | _EXTENDED if msg.is_extended_id else fid) in skip and not (msg.is_error_frame or
                                                                                msg.is_remote_frame):
                continue
            ts = msg.timestamp
            arrival = stamp_ns if ts == stamp_s else int(round(ts * 1e9))
            handle(msg, arrival, arrival)

    take.take_all = take_all
    return take


def passed_over(node: NodeABC) -> frozenset[int]:
    """The frame keys (identifier, bit 31 set for an extended one) on which the node's
    :meth:`~hil_common.node.NodeABC.handle_frame` does nothing: data frames of messages of either
    catalogue it does not consume (another node's traffic: neither used nor counted as unknown).
    Empty for a node with a handle_frame of its own (a wrapper of NodeABC's made with
    ``functools.wraps``, a benchmark's timer, is not one)."""
    if inspect.unwrap(type(node).handle_frame) is not NodeABC.handle_frame:
        return frozenset()
    return node.passed_over_keys()


_EXTENDED = 1 << 31  #: a frame key's bit for an extended identifier (as hil_common.node's dispatch keys)
