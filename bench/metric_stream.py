"""The run's figures computed frame by frame, in memory that does not grow with the run.

:class:`RunAccumulator` is fed every frame of a run in time order (:meth:`RunAccumulator.add`):
the recorder feeds it while the run goes, ``clutch-bench report`` feeds it the frames of a log,
so the live and rebuilt figures come from one implementation. What it keeps is bounded:

- per periodic message a few numbers (count, first and last time, cycle mean/variance by
  Welford's update, min/max, timeouts) and its E2E receiver;
- per shift the samples between its request and the next one, compacted into partial figures
  once its tracking window has passed (:class:`bench.shift_window.ShiftWindow`);
- the plots' data: a window of each shift's curves (handed to a spill file once complete) and a
  min/max envelope of the tracking error over the run (:mod:`bench.plot_data`).

Frames of one instant (within 1e-12 s, a lockstep tick) are taken together: the ECU's references
and status at that instant apply to the truth samples of the same instant, the zero-order hold
the figures use (a reference holds from its own time on).
"""

from __future__ import annotations

import math
from collections import Counter

from bench.plot_data import SHIFT_CURVES, PlotData
from bench.recorder import Frame
from bench.shift_window import ShiftRecord, ShiftWindow
from hil_common.codec import Codec
from hil_common.mapping import Mapping
from hil_common.quantities import QUANTITIES
from hil_common.shift import KIND_OF_COMMAND

SAME_INSTANT_S = 1e-12  #: frames this close in time are one instant (the hold's tolerance)
#: quantities the figures follow (the rest of a frame is decoded for its unmapped values only)
REFERENCES = ("position_ref", "pressure_ref", "ecu_state", "fault_code")
TRUTHS = ("true_position", "true_chamber_pressure")
REQUESTS = ("shift_command", "shift_time", "request_id")
FOLLOWED = frozenset(REFERENCES + TRUTHS + REQUESTS + SHIFT_CURVES)


class MessageStats:
    """Counts, rate, cycle statistics and timeouts of one periodic message, frame by frame."""

    __slots__ = ("period", "limit", "n", "first", "last", "timeouts", "mean", "m2", "dt_min", "dt_max", "e2e",
                 "profile")

    def __init__(self, period: float, limit: float, e2e=None, profile: str | None = None):
        self.period, self.limit, self.e2e, self.profile = period, limit, e2e, profile
        self.n, self.first, self.last, self.timeouts = 0, 0.0, 0.0, 0
        self.mean = self.m2 = 0.0
        self.dt_min, self.dt_max = math.inf, -math.inf

    def add(self, t: float, payload: bytes) -> None:
        """One frame at ``t``."""
        if self.n:
            dt = t - self.last
            if dt > self.limit + 1e-9:
                self.timeouts += 1
            delta = dt - self.mean
            self.mean += delta / self.n  # n frames so far: this is the n-th interval
            self.m2 += delta * (dt - self.mean)
            if dt < self.dt_min:
                self.dt_min = dt
            if dt > self.dt_max:
                self.dt_max = dt
        else:
            self.first = t
        self.last = t
        self.n += 1
        if self.e2e is not None:
            self.e2e.check(payload)

    def result(self, t_start: float, t_end: float) -> dict:
        """The message's entry of metrics.json over the record [t_start, t_end]."""
        n, limit = self.n, self.limit + 1e-9
        if n:
            timeouts = self.timeouts + (self.first - t_start > limit) + (t_end - self.last > limit)
        else:
            timeouts = int(t_end - t_start > limit)
        intervals = n - 1
        entry = {"period_s": self.period, "frames": n, "timeouts": int(timeouts),
                 "rate_hz": float(intervals / (self.last - self.first)) if n > 1 and self.last > self.first else 0.0,
                 "cycle_mean_s": float((self.last - self.first) / intervals) if intervals > 0 else None,
                 "cycle_std_s": float(math.sqrt(self.m2 / (intervals - 1))) if intervals > 1 else None,
                 "cycle_min_s": float(self.dt_min) if intervals > 0 else None,
                 "cycle_max_s": float(self.dt_max) if intervals > 0 else None}
        if self.e2e is not None:
            c = self.e2e.counters
            entry["e2e"] = {"profile": self.profile, "ok": c.ok, "crc_errors": c.crc_errors, "repeated": c.repeated,
                            "jumps": c.jumps, "lost_frames": c.lost_frames, "wrong_sequence": c.wrong_sequence,
                            "errors": c.errors}
        return entry


class RunAccumulator:
    """Every figure of a run, fed one frame at a time (see the module docstring).

    Args:
        scenario: what was run; its mapping decodes the frames, its periods and shifts judge them.
        timeout_factor: a silence longer than this many periods is a timeout.
        plots: keep the plots' data (:attr:`plot_data`); False for figures alone.
    """

    def __init__(self, scenario, *, timeout_factor: float, plots: bool = True, codec: Codec | None = None):
        self.scenario = scenario
        self.mapping: Mapping = scenario.mapping
        codec = codec or Codec()
        own = self.mapping.catalogue.own - set(self.mapping.messages)
        #: (id, extended) -> (message name, length, the decoder's values(), or None: the frame is only timed)
        self._readers: dict[tuple[int, bool], tuple[str, int, object]] = {}
        self._decoders = {name: self.mapping.decoder(name) for name in self.mapping.messages}
        for name, decoder in self._decoders.items():
            carried = self.mapping.messages[name].quantities
            # decoded when it carries a quantity the figures or plots follow, or a code that may
            # have no bench name (counted as unmapped); a message of measurements alone is only timed
            wanted = any(q in FOLLOWED or QUANTITIES[q].kind == "enum" for q in carried)
            self._readers[(decoder.frame_id, decoder.is_extended_id)] = (name, decoder.length,
                                                                         decoder.values if wanted else None)
        for m in codec.db.messages:
            if m.name in own:
                self._readers[(m.frame_id, bool(m.is_extended_frame))] = (m.name, m.length, None)
        self.stats: dict[str, MessageStats] = {}
        for name, period in sorted(scenario.periods.items()):
            spec = self.mapping.messages.get(name)
            e2e = spec.e2e if spec is not None else None
            receiver = self.mapping.decoder(name).e2e if e2e is not None else None  # the log's own sequence
            self.stats[name] = MessageStats(period, timeout_factor * period, receiver, e2e.profile if e2e else None)
        self.unknown_ids: Counter = Counter()
        self.wrong_length: Counter = Counter()
        self.frames = 0
        self.t_start: float | None = None
        self.t_last = 0.0
        self.seen: set[str] = set()  #: quantities with at least one sample
        self.held = {q: math.nan for q in REFERENCES}  #: the latest value of each reference (zero-order hold)
        self.records: list[ShiftRecord] = []
        self.windows: list[ShiftWindow] = []  #: the shifts still taking samples
        self.done: list[ShiftWindow] = []
        self.events: list[dict] = []
        self._last_event: tuple | None = None
        self._last_status: tuple = (None, None)  #: the raw state and fault code the last event check saw
        self._instant: list[tuple[float, dict]] = []  #: the quantity samples of the current instant
        self._tables = None
        self.plot_data = PlotData() if plots else None
        if self.plot_data is not None:
            self.plot_data.seen = self.seen

    # -- feeding -------------------------------------------------------------------------
    def add(self, frame: Frame) -> None:
        """One frame of the run, in time order."""
        t = frame.t
        if self.t_start is None:
            self.t_start = t
        self.frames += 1
        if self._instant and t > self._instant[0][0] + SAME_INSTANT_S:
            self._take_instant()
        self.t_last = t
        key = (frame.arbitration_id, frame.is_extended)
        reader = self._readers.get(key)
        if reader is None:
            self.unknown_ids[hex(frame.arbitration_id) + ("x" if key[1] else "")] += 1
            return
        name, length, values = reader
        if len(frame.data) != length:
            self.wrong_length[name] += 1
            return
        stats = self.stats.get(name)
        if stats is not None:
            stats.add(t, frame.data)
        if values is not None:
            decoded = values(frame.data)  # counts the ECU's values that have no bench name
            if decoded:
                self._instant.append((t, decoded))

    def add_chunk(self, chunk) -> None:
        """The frames of a :class:`bench.recorder.FrameChunk`, in order (the same as :meth:`add` on each)."""
        for frame in chunk.frames():
            self.add(frame)

    def _take_instant(self) -> None:
        """Apply one instant's samples: requests and references first, then the truth."""
        samples, self._instant = self._instant, []
        now = samples[0][0]
        self.windows, finished = ([w for w in self.windows if w.record.t_until >= now],
                                  [w for w in self.windows if w.record.t_until < now])
        for w in finished:
            w.close()
        self.done += finished
        status_seen = None
        held, seen = self.held, self.seen
        for t, values in samples:
            for q, v in values.items():
                if v != v:  # NaN: a page that does not carry it
                    continue
                seen.add(q)
                if q in held:
                    held[q] = v
                    if status_seen is None and q in ("ecu_state", "fault_code"):
                        status_seen = t
            command = values.get("shift_command")
            if command is not None and command == command:
                self._request(t, command, values)
        if status_seen is not None and (held["ecu_state"], held["fault_code"]) != self._last_status:
            self._last_status = (held["ecu_state"], held["fault_code"])
            self._status_event(status_seen)
        plots = self.plot_data
        for t, values in samples:
            x, p2 = values.get("true_position"), values.get("true_chamber_pressure")
            if x is not None and x == x:
                x_ref = held["position_ref"]
                for w in self.windows:
                    w.add_position(t, x, x_ref)
                if plots is not None:
                    plots.error(t, x, x_ref)
            if p2 is not None and p2 == p2:
                for w in self.windows:
                    w.add_pressure(t, p2, held["pressure_ref"])
            if plots is not None:
                plots.add(t, values)

    def _request(self, t: float, command: float, values: dict) -> None:
        kind = KIND_OF_COMMAND.get(int(command))
        if kind is None:
            return
        n = len(self.records)
        steps = self.scenario.shifts
        step = steps[n] if n < len(steps) else None
        thresholds = step.thresholds if step is not None else dict(self.scenario.thresholds)
        T, request_id = values.get("shift_time"), values.get("request_id")
        record = ShiftRecord(n, int(request_id) if request_id is not None and request_id == request_id else n + 1,
                             kind, float(T) if T is not None and T == T else (step.T if step else math.nan),
                             float(t), thresholds, expected=(step.command, step.T) if step is not None else None)
        if self.records:
            self.records[-1].t_until = record.t_request
        self.records.append(record)
        self.windows.append(ShiftWindow(record))
        if self.plot_data is not None:
            self.plot_data.start_shift(record)

    def _status_event(self, t: float) -> None:
        from bench.metrics import status_label

        if self._tables is None:
            self._tables = {q: self.mapping.available(q) for q in ("ecu_state", "fault_code")}
        now = tuple(status_label(q, self.held[q], self._tables[q]) for q in ("ecu_state", "fault_code"))
        if now != self._last_event and not any(v == "" for v in now):
            self.events.append({"t": float(t), "state": now[0], "fault": now[1]})
            self._last_event = now

    def finish(self) -> None:
        """The record has ended: take the last instant and close every shift."""
        if self._instant:
            self._take_instant()
        for w in self.windows:
            w.close()
        self.done += self.windows
        self.windows = []
        if self.plot_data is not None:
            self.plot_data.finish()

    # -- results -------------------------------------------------------------------------
    @property
    def bad(self) -> dict:
        """Frames not used: unknown ids, wrong lengths, and ECU values without a bench name."""
        unmapped: Counter = Counter()
        for decoder in self._decoders.values():
            for (q, value), n in decoder.unmapped.items():
                unmapped[f"{q}={value:g}"] += n
        return {"unknown_ids": dict(self.unknown_ids), "wrong_length": dict(self.wrong_length),
                "unmapped_values": dict(unmapped)}
