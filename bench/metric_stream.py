"""The run's figures computed frame by frame, in memory that does not grow with the run.

:class:`RunAccumulator` is fed every frame of a run in time order (:meth:`RunAccumulator.add`),
or a chunk of them as columns (:meth:`RunAccumulator.add_chunk`, the same figures, the work done
per message and per quantity over the chunk with numpy): the recorder feeds it chunks while the run
goes, ``clutch-bench report`` feeds it the frames of a log, so the live and rebuilt figures come
from one implementation. What it keeps is bounded:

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

import numpy as np

from bench.plot_data import SHIFT_CURVES, PlotData
from bench.recorder import EXTENDED, Frame
from bench.shift_window import ShiftRecord, ShiftWindow, prepare_expected
from hil_common.binding_codegen import UNMAPPED
from hil_common.codec import Codec
from hil_common.fastcodec import field_layout, supports
from hil_common.mapping import Mapping
from hil_common.quantities import QUANTITIES
from hil_common.shift import KIND_OF_COMMAND

SAME_INSTANT_S = 1e-12  #: frames this close in time are one instant (the hold's tolerance)
#: quantities the figures follow (the rest of a frame is decoded for its unmapped values only)
REFERENCES = ("position_ref", "pressure_ref", "ecu_state", "fault_code")
TRUTHS = ("true_position", "true_chamber_pressure")
REQUESTS = ("shift_command", "shift_time", "request_id")
FOLLOWED = frozenset(REFERENCES + TRUTHS + REQUESTS + SHIFT_CURVES)
_UNSET = object()


class MessageStats:
    """Counts, rate, cycle statistics and timeouts of one periodic message, frame by frame."""

    __slots__ = ("period", "limit", "n", "first", "last", "timeouts", "mean", "m2", "dt_min", "dt_max", "e2e",
                 "profile", "_e2e_rows")

    def __init__(self, period: float, limit: float, e2e=None, profile: str | None = None):
        self.period, self.limit, self.e2e, self.profile = period, limit, e2e, profile
        self.n, self.first, self.last, self.timeouts = 0, 0.0, 0.0, 0
        self.mean = self.m2 = 0.0
        self.dt_min, self.dt_max = math.inf, -math.inf
        self._e2e_rows = _UNSET  #: the compiled E2E check's layout (hil_common.frame_kernel.e2e_layout), once needed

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

    def add_rows(self, chunk, rows: np.ndarray, compiled: bool) -> None:
        """The frames ``rows`` of a :class:`bench.recorder.FrameChunk` (all of this message, of its
        length), in turn: :meth:`add` on each, or the same in compiled loops (:mod:`bench.metric_kernels`)."""
        if not compiled:
            add, data = self.add, chunk.data
            for t, r in zip(chunk.t[rows].tolist(), rows.tolist()):
                add(t, data[r])
            return
        from bench.metric_kernels import cycle_stats_many

        acc = np.array([self.n, self.first, self.last, self.timeouts, self.mean, self.m2, self.dt_min,
                        self.dt_max], np.float64)
        cycle_stats_many(chunk.t[rows], acc, self.limit + 1e-9)
        n, self.first, self.last, timeouts, self.mean, self.m2, self.dt_min, self.dt_max = acc.tolist()
        self.n, self.timeouts = int(n), int(timeouts)
        if self.e2e is None:
            return
        if self._e2e_rows is _UNSET:
            from hil_common.frame_kernel import e2e_layout

            self._e2e_rows = e2e_layout(self.e2e)
        if self._e2e_rows is not None:
            from hil_common.frame_kernel import count_e2e

            count_e2e(self.e2e, self._e2e_rows, chunk.payloads(8)[rows])
        else:  # a profile the kernels do not check: the library's, frame by frame
            check, data = self.e2e.check, chunk.data
            for r in rows.tolist():
                check(data[r])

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
        compiled: take a chunk's per-frame recurrences (cycle figures, E2E) in compiled loops, the
            same numbers: for a process whose nodes run numba's kernels anyway (a lockstep run with
            its nodes in-process); in one that runs none (``clutch-bench report``, a bench whose
            nodes are processes) numba's first call would cost more (0.4-0.5 s) than the loops save
            (0.6 us a frame).
    """

    def __init__(self, scenario, *, timeout_factor: float, plots: bool = True, codec: Codec | None = None,
                 compiled: bool = False):
        self.scenario = scenario
        self.compiled = compiled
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
        self._readers_by_name = {name: values for name, _, values in self._readers.values()}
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
        #: message -> its quantities decoded column-wise from a chunk's payloads (None: the decoder's values())
        self._columns = {name: _ColumnDecoder.of(d, self.mapping.catalogue.message(name))
                         for name, d in self._decoders.items()}
        if compiled:  # the chunks' compiled loops loaded here, not at a run's first chunk, inside its tick loop
            from bench.metric_kernels import warm_up

            warm_up()
        self.plot_data = PlotData() if plots else None
        if self.plot_data is not None:
            self.plot_data.seen = self.seen
        prepare_expected(scenario.shifts)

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
        """The frames of a :class:`bench.recorder.FrameChunk`, in order: the same as :meth:`add` on
        each, the work done per message and per quantity over the chunk's rows (numpy), not per frame.
        A chunk whose times step back is taken frame by frame."""
        n = len(chunk)
        t = chunk.t
        if not n:
            return
        if (self.frames and t[0] < self.t_last) or (n > 1 and bool((t[1:] < t[:-1]).any())):
            for frame in chunk.frames():
                self.add(frame)
            return
        if self.t_start is None:
            self.t_start = float(t[0])
        self.frames += n
        self.t_last = float(t[-1])
        rows_of, columns_of, payloads = [], [], None
        for name, rows in self._messages(chunk):
            stats = self.stats.get(name)
            if stats is not None:
                stats.add_rows(chunk, rows, self.compiled)
            if self._readers_by_name[name] is not None:
                if payloads is None and self._columns[name] is not None:
                    payloads = chunk.payloads(8)
                rows, columns = self._decode(name, chunk, rows, payloads)
                rows_of.append(rows)
                columns_of.append(columns)
        self._take_samples(*self._samples(t, rows_of, columns_of))

    def _messages(self, chunk):
        """(message name, its rows of the right length) of a chunk; unknown ids and wrong lengths counted,
        in the order their first frames came (the counters' order is metrics.json's)."""
        key = chunk.arbitration_id.astype(np.int64) | (chunk.flag(EXTENDED).astype(np.int64) << 32)
        keys, first, inverse = np.unique(key, return_index=True, return_inverse=True)
        lengths = chunk.lengths
        unknown, wrong, out = [], [], []
        for u in np.argsort(first, kind="stable").tolist():
            k = int(keys[u])
            rows = np.flatnonzero(inverse == u)
            reader = self._readers.get((k & 0xFFFFFFFF, bool(k >> 32)))
            if reader is None:
                unknown.append((int(first[u]), hex(k & 0xFFFFFFFF) + ("x" if k >> 32 else ""), rows.size))
                continue
            name, length = reader[0], reader[1]
            good = lengths[rows] == length
            if not good.all():
                wrong.append((int(rows[~good][0]), name, int((~good).sum())))
                rows = rows[good]
            if rows.size:
                out.append((name, rows))
        for _, label, count in sorted(unknown):
            self.unknown_ids[label] += count
        for _, name, count in sorted(wrong):
            self.wrong_length[name] += count
        return out

    def _decode(self, name: str, chunk, rows: np.ndarray, payloads) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """The rows that yield quantities and each quantity's values there (NaN: not carried)."""
        columns = self._columns[name]
        if columns is not None:
            return rows, columns.decode(payloads[rows], self._decoders[name].unmapped)
        values = self._readers_by_name[name]
        decoded = [(r, values(chunk.data[r])) for r in rows.tolist()]  # the decoder's own (multiplexed, cantools)
        decoded = [(r, d) for r, d in decoded if d]
        out: dict[str, np.ndarray] = {}
        for i, (_, d) in enumerate(decoded):
            for q, v in d.items():
                if q not in out:
                    out[q] = np.full(len(decoded), np.nan)
                out[q][i] = v
        return np.array([r for r, _ in decoded], dtype=np.int64), out

    def _samples(self, t: np.ndarray, rows_of: list, columns_of: list) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """The chunk's samples in frame order after the pending instant's: times and quantity columns."""
        carried, self._instant = self._instant, []
        rows = np.concatenate([np.zeros(0, np.int64)] + rows_of)
        order = np.argsort(rows, kind="stable")
        c = len(carried)
        st = np.concatenate([np.array([ts for ts, _ in carried], dtype=np.float64), t[rows[order]]])
        columns: dict[str, np.ndarray] = {}
        place = np.empty(rows.size, np.int64)
        place[order] = np.arange(c, c + rows.size)  # where each message's samples go
        at = 0
        for message_rows, cols in zip(rows_of, columns_of):
            where = place[at:at + message_rows.size]
            at += message_rows.size
            for q, v in cols.items():
                if q not in columns:
                    columns[q] = np.full(st.size, np.nan)
                columns[q][where] = v
        for i, (_, values) in enumerate(carried):
            for q, v in values.items():
                if q not in columns:
                    columns[q] = np.full(st.size, np.nan)
                columns[q][i] = v
        return st, columns

    def _take_samples(self, st: np.ndarray, columns: dict[str, np.ndarray]) -> None:
        """Every whole instant of the samples, as :meth:`_take_instant` would take them one by one;
        the last instant (more of it may come) is kept pending."""
        if not st.size:
            return
        starts = _instant_starts(st.tolist())
        whole = starts[-1]  # samples of the whole instants: [0, whole)
        self._instant = [(float(st[i]), {q: float(v[i]) for q, v in columns.items() if v[i] == v[i]})
                         for i in range(whole, st.size)]
        if not whole:
            return
        st = st[:whole]
        columns = {q: v[:whole] for q, v in columns.items()}
        starts = np.array(starts[:-1], dtype=np.int64)
        ends = np.append(starts[1:], whole) - 1  # each instant's last sample
        instant = np.repeat(np.arange(starts.size), np.diff(np.append(starts, whole)))  # of each sample
        for q, v in columns.items():
            if (v == v).any():
                self.seen.add(q)
        held = {q: self._held_after(columns.get(q), ends, self.held[q]) for q in REFERENCES}  # per instant
        self._status_events(st, columns, starts, instant, held)
        self._serve(st, columns, starts, instant, held)
        for q in REFERENCES:
            self.held[q] = float(held[q][-1]) if held[q][-1] == held[q][-1] else self.held[q]

    @staticmethod
    def _held_after(column, ends: np.ndarray, before: float) -> np.ndarray:
        """A reference's held value after each instant (its last value so far; ``before`` until one)."""
        if column is None:
            return np.full(ends.size, before)
        latest = np.maximum.accumulate(np.where(column == column, np.arange(column.size), -1))[ends]
        return np.where(latest >= 0, column[np.maximum(latest, 0)], before)

    def _status_events(self, st, columns, starts, instant, held) -> None:
        """An event at each instant whose state or fault code changes what the last one said."""
        status = np.zeros(st.size, bool)
        for q in ("ecu_state", "fault_code"):
            if q in columns:
                status |= columns[q] == columns[q]
        samples = np.flatnonzero(status)
        if not samples.size:
            return
        instants, first = np.unique(instant[samples], return_index=True)
        state, fault = held["ecu_state"][instants], held["fault_code"][instants]
        # the instants whose pair differs from the one before (NaN equal to NaN); the first from the last one's
        changed = np.ones(instants.size, bool)
        changed[1:] = ~(_equal(state[1:], state[:-1]) & _equal(fault[1:], fault[:-1]))
        last = self._last_status
        for k in np.flatnonzero(changed).tolist():
            now = tuple(float(v) if v == v else math.nan for v in (state[k], fault[k]))
            if not _same_status(now, last):
                last = now
                self._status_event(float(st[samples[first[k]]]), now)
        self._last_status = last

    def _serve(self, st, columns, starts, instant, held) -> None:
        """The samples to the shifts' windows and the plots, a stretch between two requests at a time."""
        command = columns.get("shift_command")
        requests = np.flatnonzero(command == command) if command is not None else np.zeros(0, np.int64)
        bounds = sorted({0, *instant[requests].tolist()}) + [starts.size]
        now = st[starts]
        for k0, k1 in zip(bounds[:-1], bounds[1:]):
            self._close_windows(float(now[k0]))
            for s in requests[instant[requests] == k0].tolist():
                values = {q: float(v[s]) for q, v in columns.items() if v[s] == v[s]}
                self._request(float(st[s]), values["shift_command"], values)
            a, b = int(starts[k0]), (int(starts[k1]) if k1 < starts.size else st.size)
            self._stretch(st[a:b], {q: v[a:b] for q, v in columns.items()}, instant[a:b],
                          {q: h for q, h in held.items()})
            self._close_windows(float(now[k1 - 1]))

    def _stretch(self, st, columns, instant, held) -> None:
        x, p2 = columns.get("true_position"), columns.get("true_chamber_pressure")
        plots, empty = self.plot_data, np.zeros(0)
        positions = pressures = (empty, empty, empty, np.zeros(0, np.int64))
        if x is not None:
            ok = x == x
            positions = st[ok], x[ok], held["position_ref"][instant[ok]], instant[ok]
            if plots is not None:
                plots.errors(*positions[:3])
        if p2 is not None:
            ok = p2 == p2
            pressures = st[ok], p2[ok], held["pressure_ref"][instant[ok]], instant[ok]
        if positions[0].size or pressures[0].size:
            for w in self.windows:
                w.add_instants(positions, pressures)
        if plots is not None:
            plots.add_samples(st, columns)

    def _close_windows(self, now: float) -> None:
        """The shifts whose evaluation ended before ``now`` take no more samples."""
        finished = [w for w in self.windows if w.record.t_until < now]
        if finished:
            self.windows = [w for w in self.windows if w.record.t_until >= now]
            for w in finished:
                w.close()
            self.done += finished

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
            self._status_event(status_seen, self._last_status)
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

    def _status_event(self, t: float, status: tuple) -> None:
        """``status``: the held (state, fault code)."""
        from bench.metrics import status_label

        if self._tables is None:
            self._tables = {q: self.mapping.available(q) for q in ("ecu_state", "fault_code")}
        now = tuple(status_label(q, v, self._tables[q]) for q, v in zip(("ecu_state", "fault_code"), status))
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


def _instant_starts(times: list[float]) -> list[int]:
    """Where each instant starts among samples in time order (one instant: within SAME_INSTANT_S of its first)."""
    starts, first = [], None
    for i, t in enumerate(times):
        if first is None or t > first + SAME_INSTANT_S:
            starts.append(i)
            first = t
    return starts


def _equal(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a == b) | ((a != a) & (b != b))


def _same_status(a: tuple, b: tuple) -> bool:
    """Held (state, fault) pairs equal, NaN (not seen yet) equal to NaN (the held NaN is one object)."""
    return all(x == y or (x != x and y != y) for x, y in zip(a, b))


class _ColumnDecoder:
    """A message's quantities from rows of payloads, with numpy: the generated decoder's
    (:func:`hil_common.binding_codegen.compile_decoder`) arithmetic term for term, column-wise.
    For a message of at most 8 bytes the generated code carries, signals up to 52 bits (their raw
    values exact in a float); a frame at a time it costs about 1 us per message, dicts included."""

    def __init__(self, fields, length: int):
        self.fields = fields  #: (quantity, kind, layout, binding)
        self.length = length  #: the message's bytes

    @classmethod
    def of(cls, decoder, message) -> "_ColumnDecoder | None":
        if decoder.spec.multiplexer is not None or not supports(message) or decoder.length > 8 or not decoder.bindings:
            return None
        signals = {s.name: s for s in message.signals}
        fields = []
        for b in decoder.bindings:
            f = field_layout(signals[b.signal], decoder.length)
            if f.length > 52:
                return None
            fields.append((b.quantity.name, b.quantity.kind, f, b))
        return cls(fields, decoder.length)

    def decode(self, payloads: np.ndarray, unmapped: Counter) -> dict[str, np.ndarray]:
        """Each quantity's values (float) over the rows of ``payloads`` (n x 8 bytes); enumerated values
        without a bench name are UNMAPPED and counted in ``unmapped`` in frame order, as the decoder does."""
        words = {False: payloads.view("<u8")[:, 0]}
        out, missing = {}, []
        for index, (q, kind, f, b) in enumerate(self.fields):
            if f.big_endian not in words:
                words[True] = payloads.view(">u8")[:, 0] >> np.uint64(8 * (8 - self.length))
            raw = ((words[f.big_endian] >> np.uint64(f.shift)) & np.uint64((1 << f.length) - 1)).astype(np.int64)
            if f.signed:
                sign = 1 << (f.length - 1)
                raw = (raw ^ sign) - sign
            if kind == "real":
                physical = raw.astype(np.float64) if f.identity else raw * float(f.scale) + float(f.offset)
                out[q] = float(b.conversion.gain) * physical + float(b.conversion.offset)
            else:
                codes, inverse = np.unique(raw, return_inverse=True)
                physical = [int(r) if f.identity else int(r) * f.scale + f.offset for r in codes.tolist()]
                if kind == "enum":
                    values = [b.to_bench.get(p, UNMAPPED) for p in physical]
                    for k in np.flatnonzero(np.array(values) == UNMAPPED).tolist():
                        missing += [(int(r), index, (q, physical[k])) for r in np.flatnonzero(inverse == k)]
                else:
                    values = [int(p) for p in physical]
                out[q] = np.array(values, dtype=np.float64)[inverse]
        for _, _, key in sorted(missing):
            unmapped[key] += 1
        return out
