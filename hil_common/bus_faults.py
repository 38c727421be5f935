"""Bus faults: what the transport does to frames, modelled on the embedded bus's channel.

A bus fault happens between the senders and the receivers, so it is modelled there and not in the
nodes: every handle of the channel (the nodes and the bench's recorder alike) receives what the
faulty transport delivers, as every node on a real bus sees the same wire. The layer
(:class:`BusFaultLayer`) sits on an :class:`hil_common.embedded_bus.EmbeddedChannel`
(:meth:`~hil_common.embedded_bus.EmbeddedChannel.use_faults`): every frame a handle sends passes
through it before it takes the wire (with a :class:`hil_common.wire.WireModel`) or is delivered.

Kinds (:data:`KINDS`); each acts on one message of the ECU's catalogue, from ``at`` for
``duration`` seconds (None: to the end of the run), on the frames sent in that interval:

* ``drop``: each frame is lost with probability ``magnitude`` (0 < p <= 1; 1: every frame, a
  burst as long as the fault), drawn from a generator seeded with ``seed``.
* ``drop_burst``: the ``magnitude`` consecutive frames sent from ``at`` on are lost.
* ``delay``: each frame is delivered ``magnitude`` seconds after it was sent (a gateway's or a
  queue's latency). In lockstep a delayed frame arrives at the first tick at or after its due time.
* ``bad_crc``: the E2E CRC of each frame is wrong (its CRC byte inverted) with probability
  ``magnitude`` (default 1). The CAN CRC is not what this corrupts: a frame with a bad CAN CRC is
  destroyed on the wire and retransmitted, which is ``drop`` plus latency.
* ``counter_freeze``: each frame carries the E2E alive counter of the last frame before the fault,
  with a CRC valid over its new data (a sender whose counter stopped).
* ``counter_jump``: the alive counter advances by ``1 + magnitude`` per frame instead of 1
  (1 <= magnitude < the counter's modulo - 1), CRC valid.
* ``wrong_length``: each frame carries ``magnitude`` bytes instead of its catalogue length
  (truncated, or padded with zeros).
* ``reorder``: consecutive frames are delivered in swapped pairs (the later first, both at the
  later one's time).
* ``silent``: the node ``node`` (PLANT or ECU) sends nothing on the ECU's bus: every frame of the
  messages it sends in the ECU's catalogue is lost (the bench's own instrumentation, truth and
  plant status, is not the ECU's bus and goes on).
* ``babble``: a babbling node floods the bus with frames of identifier 0x000 (the highest
  priority) for ``magnitude`` of the wire's time (0 < share <= 1; 1 starves every other frame).
  It needs the wire model (``--bus-timing``): without a bitrate there is no wire to starve.

The layer is deterministic: it acts on the frames' timestamps (virtual time in lockstep) and its
generators are seeded, so the same scenario gives the same frames. It is for lockstep runs on the
embedded bus, where the channel's time is the run's time (:func:`check_placement`).
"""

from __future__ import annotations

import heapq
import math
import random
from dataclasses import dataclass, field
from typing import Any

import can

from hil_common.e2e_profiles import E2ESender, E2ESettings, _counter_access
from hil_common.embedded_bus import MAX_CLASSIC, SharedFrame, restamp, share
from hil_common.errors import ConfigError, must_be

KINDS = ("drop", "drop_burst", "delay", "bad_crc", "counter_freeze", "counter_jump", "wrong_length", "reorder",
         "silent", "babble")
#: kinds that need the message's E2E protection
E2E_KINDS = ("bad_crc", "counter_freeze", "counter_jump")
#: the nodes whose silence can be injected
SILENT_NODES = ("PLANT", "ECU")
BABBLE_ID = 0x000  #: the babbler's identifier: it wins every arbitration
MAX_TIME_S = 86400.0
MAX_DELAY_S = 10.0
_KEYS = ("at", "kind", "message", "node", "duration", "magnitude", "seed", "expect_fault")


@dataclass(frozen=True)
class BusFaultSpec:
    """One bus fault of a scenario (see the module docstring), resolved against the ECU's catalogue.

    Attributes:
        kind: one of :data:`KINDS`.
        at: start [s from the run's start].
        duration: [s]; None: to the end of the run (unused by ``drop_burst``).
        message: the message the fault acts on (None for ``silent`` and ``babble``).
        node: the silent node (``silent``), else None.
        magnitude: the kind's figure (probability, frames, seconds, bytes, counts or share).
        seed: the generator's seed (``drop``, ``bad_crc``).
        expect_fault: the ECU fault code the run must show (a name of ECU_STATUS.FaultCode), or None.
        frame_ids: the (identifier, extended) pairs the fault acts on.
        e2e: the message's E2E protection (the E2E kinds), else None.
        length: the message's catalogue length [bytes] (0 for ``silent`` and ``babble``).
    """

    kind: str
    at: float
    duration: float | None = None
    message: str | None = None
    node: str | None = None
    magnitude: float = 1.0
    seed: int = 0
    expect_fault: str | None = None
    frame_ids: frozenset = frozenset()
    e2e: E2ESettings | None = None
    length: int = 0

    @property
    def end(self) -> float:
        return math.inf if self.duration is None else self.at + self.duration

    def active(self, t: float) -> bool:
        return self.at - 1e-12 <= t < self.end - 1e-12

    @property
    def label(self) -> str:
        target = self.message or self.node or "bus"
        return f"{self.kind} {target}"


def parse_bus_faults(items: Any, mapping, fault_codes: tuple[str, ...] = ()) -> tuple[BusFaultSpec, ...]:
    """The ``[[bus_fault]]`` tables of a scenario, validated against ``mapping`` (the ECU's catalogue).

    Args:
        items: the array of tables (None: no bus fault).
        mapping: the scenario's :class:`hil_common.mapping.Mapping`.
        fault_codes: the names an ``expect_fault`` may take (ECU_STATUS.FaultCode's).

    Raises:
        ConfigError: naming the key (``bus_fault[k].key``) and what was expected.
    """
    if items is None:
        return ()
    if not isinstance(items, list):
        raise ConfigError(must_be("bus_fault", "an array of tables ([[bus_fault]])", items))
    return tuple(_parse_one(item, k, mapping, fault_codes) for k, item in enumerate(items))


def _parse_one(item: Any, k: int, mapping, fault_codes: tuple[str, ...]) -> BusFaultSpec:
    where = f"bus_fault[{k}]."
    if not isinstance(item, dict):
        raise ConfigError(must_be(where.rstrip("."), "a table", item))
    unknown = sorted(set(item) - set(_KEYS))
    if unknown:
        raise ConfigError(must_be(f"{where}{unknown[0]}", f"a known key (one of {sorted(_KEYS)})", "an unknown key",
                                  literal=True))
    kind = item.get("kind")
    if kind not in KINDS:
        raise ConfigError(must_be(f"{where}kind", f"one of {list(KINDS)}", kind))
    at = _number(item, "at", where, 0.0, MAX_TIME_S, required=True)
    duration = _number(item, "duration", where, 0.0, MAX_TIME_S, exclusive=True) if "duration" in item else None
    expect = item.get("expect_fault")
    if expect is not None and expect not in fault_codes:
        raise ConfigError(must_be(f"{where}expect_fault", f"one of {list(fault_codes)}", expect))
    seed = item.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(must_be(f"{where}seed", "an integer >= 0", seed))
    if seed and kind not in ("drop", "bad_crc"):
        raise ConfigError(must_be(f"{where}seed", f"absent ({kind} draws nothing at random)", seed))
    node, message, frame_ids, e2e, length = None, None, frozenset(), None, 0
    if kind == "silent":
        _absent(item, "message", where, kind)
        node = item.get("node")
        if node not in SILENT_NODES:
            raise ConfigError(must_be(f"{where}node", f"one of {list(SILENT_NODES)}", node))
        frame_ids = frozenset((m.frame_id, m.is_extended) for m in mapping.sent_by(node) if "truth" not in m.groups)
    elif kind == "babble":
        _absent(item, "message", where, kind)
        _absent(item, "node", where, kind)
    else:
        _absent(item, "node", where, kind)
        message = item.get("message")
        if not isinstance(message, str) or message not in mapping.messages or "truth" in mapping.messages[message].groups:
            ecu_bus = sorted(n for n, m in mapping.messages.items() if "truth" not in m.groups)
            raise ConfigError(must_be(f"{where}message", f"a message of the ECU's catalogue ({ecu_bus})", message))
        spec = mapping.messages[message]
        frame_ids, e2e, length = frozenset({(spec.frame_id, spec.is_extended)}), spec.e2e, spec.length
        if kind in E2E_KINDS and e2e is None:
            raise ConfigError(must_be(f"{where}message", f"an E2E-protected message for {kind}", f"{message} (not "
                                      "protected)", literal=True))
    magnitude = _magnitude(item, kind, where, e2e, length)
    return BusFaultSpec(kind, at, duration, message, node, magnitude, seed, expect, frame_ids, e2e, length)


def _magnitude(item: dict, kind: str, where: str, e2e: E2ESettings | None, length: int) -> float:
    key = f"{where}magnitude"
    if kind in ("counter_freeze", "reorder", "silent"):
        _absent(item, "magnitude", where, kind)
        return 0.0
    if kind in ("drop", "bad_crc", "babble"):
        value = _number(item, "magnitude", where, 0.0, 1.0, exclusive=True) if "magnitude" in item else 1.0
        return value
    value = _number(item, "magnitude", where, 0.0, math.inf, required=True, exclusive=kind == "delay")
    if kind == "delay":
        if value > MAX_DELAY_S:
            raise ConfigError(must_be(key, f"a delay in s, > 0 and <= {MAX_DELAY_S:g}", value))
        return value
    whole = value == int(value)
    if kind == "drop_burst" and not (whole and value >= 1):
        raise ConfigError(must_be(key, "a number of frames, a whole number >= 1", value))
    if kind == "counter_jump":
        modulo = e2e.spec.counter_modulo
        if not (whole and 1 <= value < modulo - 1):
            raise ConfigError(must_be(key, f"the extra counts per frame, a whole number in 1..{modulo - 2}", value))
    if kind == "wrong_length" and not (whole and 0 <= value <= MAX_CLASSIC and value != length):
        raise ConfigError(must_be(key, f"a frame length in bytes, 0..{MAX_CLASSIC} and not the message's own "
                                  f"{length}", value))
    return float(value)


def _absent(item: dict, key: str, where: str, kind: str) -> None:
    if key in item:
        raise ConfigError(must_be(f"{where}{key}", f"absent ({kind} does not use it)", item[key]))


def _number(item: dict, key: str, where: str, low: float, high: float, *, required: bool = False,
            exclusive: bool = False) -> float:
    if key not in item:
        if required:
            raise ConfigError(must_be(f"{where}{key}", "a number", "nothing", literal=True))
        return 0.0
    value = item[key]
    ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
    if not ok or (value <= low if exclusive else value < low) or value > high:
        bound = f"{'>' if exclusive else '>='} {low:g}" + (f" and <= {high:g}" if math.isfinite(high) else "")
        raise ConfigError(must_be(f"{where}{key}", f"a finite number {bound}", value))
    return float(value)


def check_placement(specs: tuple[BusFaultSpec, ...], *, clock: str, embedded: bool, all_hosted: bool,
                    bus_timing: bool) -> None:
    """Bus faults act on the embedded bus of a lockstep run with every node hosted; babble needs the wire.

    Raises:
        ConfigError: the run cannot carry these faults, saying why.
    """
    if not specs:
        return
    if clock != "lockstep" or not embedded or not all_hosted:
        raise ConfigError("[[bus_fault]] steps act on the embedded bus of a lockstep run with every node hosted by "
                          f"the bench (no --interface, no --attach, no --real-ecu), got a {clock} run"
                          f"{'' if embedded else ' on a shared bus'}")
    if any(s.kind == "babble" for s in specs) and not bus_timing:
        raise ConfigError("[[bus_fault]] kind babble needs the bus-timing model (--bus-timing with --bitrate): "
                          "without a wire there is no bandwidth to starve")


# -- the layer ------------------------------------------------------------------------------
@dataclass
class FaultCounts:
    """What one fault did (for the run's metrics)."""

    frames: int = 0  #: frames of its message sent while it was active
    dropped: int = 0
    delayed: int = 0
    corrupted: int = 0
    reordered: int = 0
    injected: int = 0  #: babble frames put on the wire

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class _State:
    spec: BusFaultSpec
    counts: FaultCounts = field(default_factory=FaultCounts)
    rng: random.Random | None = None
    held: tuple | None = None  #: reorder: the frame waiting for its successor (frame, sender)
    counter: int | None = None  #: counter_freeze: the frozen value; counter_jump: the last value sent
    burst_left: int = 0
    sender: E2ESender | None = None
    read_counter: Any = None


class _Babbler:
    """The babbling node's controller: one mailbox per frame it keeps in flight."""

    def __init__(self, index: int):
        self.name = f"babbler-{index}"


class BusFaultLayer:
    """The faulty transport of one embedded channel (see the module docstring).

    Args:
        specs: the faults, each with its own schedule.
        channel: the :class:`~hil_common.embedded_bus.EmbeddedChannel` it sits on.
        tick_s: the interval between two :meth:`advance` calls (a babbler fills that much wire each time).
    """

    def __init__(self, specs: tuple[BusFaultSpec, ...], channel, tick_s: float = 1e-3):
        self.channel = channel
        self.tick_s = tick_s
        self.states = [self._state(s) for s in specs]
        self._by_id: dict[tuple[int, bool], list[_State]] = {}
        for st in self.states:
            for key in st.spec.frame_ids:
                self._by_id.setdefault(key, []).append(st)
        self._babble = [st for st in self.states if st.spec.kind == "babble"]
        self._delayed: list[tuple[float, int, SharedFrame, object]] = []  #: heap by (due, order sent)
        self._seq = 0
        self._babblers = [_Babbler(k) for k in range(64)]
        self._babble_turn = 0

    @staticmethod
    def _state(spec: BusFaultSpec) -> _State:
        st = _State(spec, burst_left=int(spec.magnitude) if spec.kind == "drop_burst" else 0)
        if spec.kind in ("drop", "bad_crc"):
            st.rng = random.Random(spec.seed)
        if spec.kind in ("counter_freeze", "counter_jump"):
            st.sender = E2ESender(spec.e2e, spec.length)
            st.read_counter, _ = _counter_access(spec.e2e)
        return st

    # -- the channel's hooks (called under its lock) ------------------------------------
    def on_send(self, frame: SharedFrame, sender) -> None:
        """A frame a handle sent: what the faulty transport makes of it goes on (or not)."""
        states = self._by_id.get((frame.arbitration_id, frame.is_extended_id))
        if states is None:
            self.channel.forward(frame, sender)
            return
        out: list[tuple[SharedFrame, object]] = [(frame, sender)]
        t = frame.timestamp
        for st in states:
            nxt = []
            for f, s in out:
                nxt.extend(self._apply(st, f, s, t))
            out = nxt
        for f, s in out:
            self.channel.forward(f, s)

    def advance(self, seconds: float) -> None:
        """Virtual time reaches ``seconds``: delayed frames that are due go on; a babbler fills the wire."""
        delayed = self._delayed
        while delayed and delayed[0][0] <= seconds + 1e-12:
            due, _, frame, sender = heapq.heappop(delayed)
            self.channel.forward(restamp(frame, max(due, frame.timestamp), True), sender)
        for st in self.states:
            if st.held is not None and seconds >= st.spec.end - 1e-12:  # the fault ended with a frame held
                frame, sender = st.held
                st.held = None
                self.channel.forward(frame, sender)
        for st in self._babble:
            if st.spec.active(seconds):
                self._babble_until(st, seconds)

    # -- the kinds ----------------------------------------------------------------------
    def _apply(self, st: _State, frame: SharedFrame, sender, t: float) -> list:
        spec, counts = st.spec, st.counts
        kind = spec.kind
        if kind in ("counter_freeze", "counter_jump") and not spec.active(t):
            st.counter = st.read_counter(frame.data)  # the last counter before the fault
            return [(frame, sender)]
        if kind == "drop_burst":
            if t < spec.at - 1e-12 or st.burst_left <= 0:
                return [(frame, sender)]
            st.burst_left -= 1
            counts.frames += 1
            counts.dropped += 1
            return []
        if not spec.active(t):
            if kind == "reorder" and st.held is not None:  # the pair left open at the end
                held, st.held = st.held, None
                return [held, (frame, sender)]
            return [(frame, sender)]
        counts.frames += 1
        if kind in ("drop", "silent"):
            if kind == "silent" or st.rng.random() < spec.magnitude:
                counts.dropped += 1
                return []
            return [(frame, sender)]
        if kind == "delay":
            counts.delayed += 1
            heapq.heappush(self._delayed, (t + spec.magnitude, self._seq, frame, sender))
            self._seq += 1
            return []
        if kind == "reorder":
            if st.held is None:
                st.held = (frame, sender)
                return []
            held, st.held = st.held, None
            counts.reordered += 2
            return [(frame, sender), (restamp(held[0], frame.timestamp, True), held[1])]
        counts.corrupted += 1
        return [(self._corrupt(st, frame), sender)]

    def _corrupt(self, st: _State, frame: SharedFrame) -> SharedFrame:
        spec = st.spec
        data = bytearray(frame.data)
        if spec.kind == "bad_crc":
            if st.rng.random() >= spec.magnitude:
                st.counts.corrupted -= 1
                return frame
            data[spec.e2e.crc_byte] ^= 0xFF
        elif spec.kind == "counter_freeze":
            if st.counter is None:
                st.counter = st.read_counter(frame.data)
            st.sender.protect(data, st.counter)
        elif spec.kind == "counter_jump":
            modulo = spec.e2e.spec.counter_modulo
            last = st.read_counter(frame.data) - 1 if st.counter is None else st.counter
            st.counter = (last + 1 + int(spec.magnitude)) % modulo
            st.sender.protect(data, st.counter)
        elif spec.kind == "wrong_length":
            n = int(spec.magnitude)
            data = data[:n] + bytearray(max(0, n - len(data)))
        return _reframe(frame, bytes(data))

    def _babble_until(self, st: _State, seconds: float) -> None:
        """Keep the babbler's frames released so that it holds ``magnitude`` of the wire from now on."""
        wire = self.channel.wire
        tick = self.tick_s
        probe = _babble_frame(seconds, self.channel.name)
        n = max(1, math.ceil(st.spec.magnitude * tick / wire.duration(probe) - 1e-9))
        half = len(self._babblers) // 2
        base = half * self._babble_turn
        self._babble_turn ^= 1
        for k in range(min(n, half)):
            wire.release(_babble_frame(seconds, self.channel.name), self._babblers[base + k])
            st.counts.injected += 1

    def summary(self) -> list[dict]:
        """Per fault: its step and what it did."""
        return [{"kind": st.spec.kind, "message": st.spec.message, "node": st.spec.node, "at": st.spec.at,
                 "duration": st.spec.duration, "magnitude": st.spec.magnitude, **st.counts.as_dict()}
                for st in self.states]


def _reframe(frame: SharedFrame, data: bytes) -> SharedFrame:
    """``frame`` with another payload (its length and DLC follow)."""
    msg = can.Message(timestamp=frame.timestamp, arbitration_id=frame.arbitration_id,
                      is_extended_id=frame.is_extended_id, data=data, is_fd=frame.is_fd,
                      bitrate_switch=frame.bitrate_switch)
    return share(msg, frame.timestamp, frame.channel, True)


def _babble_frame(t: float, channel) -> SharedFrame:
    msg = can.Message(arbitration_id=BABBLE_ID, is_extended_id=False, data=b"\xff" * 8)
    return share(msg, t, channel, True)


def install(channel, specs: tuple[BusFaultSpec, ...], *, tick_s: float = 1e-3) -> BusFaultLayer | None:
    """Put the faults of a run on ``channel`` (None when there are none); babble needs its wire model.

    Raises:
        ConfigError: babble without a wire model.
    """
    if not specs:
        return None
    if any(s.kind == "babble" for s in specs) and channel.wire is None:
        raise ConfigError("[[bus_fault]] kind babble needs the bus-timing model (--bus-timing with --bitrate)")
    layer = BusFaultLayer(tuple(specs), channel, tick_s)
    channel.use_faults(layer)
    return layer
