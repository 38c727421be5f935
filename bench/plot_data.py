"""The plots' data, kept in memory that does not grow with the run.

Per shift the curves over its plot window (from 20 ms before the request to 1.3 T after a full
shift, 0.75 T after an open or close): a window is filled while the run goes (the 20 ms before
its request from a short history) and, once past, written to a spill file (a temporary file,
removed by :meth:`PlotData.close`; a killed run leaves it in the temporary folder) until the
report draws it, in this process or in the plot worker (:mod:`bench.plot_worker`, which reads
the spill file by its name). Over the whole run the tracking error x - x* (the ECU's reference
held at the truth instants, as the metrics use it) as a min/max envelope of at most
:data:`ENVELOPE_BUCKETS` time buckets, whose width doubles as the run grows: the plot shows
every excursion, however long the run.
"""

from __future__ import annotations

import math
import tempfile
from array import array
from collections import deque
from dataclasses import asdict
from types import SimpleNamespace

import numpy as np

#: the quantities drawn in a shift's plot
SHIFT_CURVES = ("true_position", "position_ref", "true_chamber_pressure", "line_pressure", "pressure_ref",
                "true_coil_current")
CURVE_SET = frozenset(SHIFT_CURVES)
BEFORE_S = 0.02  #: a shift's plot starts this long before its request
HISTORY_S = 0.05  #: how far back the history reaches (more than BEFORE_S)
ENVELOPE_BUCKETS = 2048
FIRST_BUCKET_S = 1e-3


def plot_span(kind: str, T: float) -> float:
    """How long after its request a shift's plot goes on."""
    return (1.3 if kind == "full" else 0.75) * T


class _Window:
    """One shift's curves over [t0, t1] (absolute times)."""

    def __init__(self, record, history: dict[str, deque]):
        self.record = record
        self.t0 = record.t_request - BEFORE_S
        self.t1 = record.t_request + plot_span(record.kind, record.T)
        self.curves = {q: (array("d"), array("d")) for q in SHIFT_CURVES}
        for q, samples in history.items():
            ts, ys = self.curves[q]
            for t, y in samples:
                if t >= self.t0:
                    ts.append(t)
                    ys.append(y)


class Envelope:
    """Min and max of a signal per time bucket, at most ``buckets`` buckets (see the module docstring)."""

    def __init__(self, buckets: int = ENVELOPE_BUCKETS, width: float = FIRST_BUCKET_S):
        self.buckets, self.width = buckets, width
        self.origin: float | None = None
        self.index: list[int] = []
        self.lo: list[float] = []
        self.hi: list[float] = []

    def add(self, t: float, y: float) -> None:
        if self.origin is None:
            self.origin = t
        k = int((t - self.origin) // self.width)
        if self.index and k == self.index[-1]:
            if y < self.lo[-1]:
                self.lo[-1] = y
            elif y > self.hi[-1]:
                self.hi[-1] = y
            return
        self.index.append(k)
        self.lo.append(y)
        self.hi.append(y)
        if len(self.index) > self.buckets:
            self._coarsen()

    def _coarsen(self) -> None:
        """Double the bucket width: merge the buckets that now fall together."""
        self.width *= 2
        index, lo, hi = [], [], []
        for k, a, b in zip(self.index, self.lo, self.hi):
            k //= 2
            if index and index[-1] == k:
                lo[-1], hi[-1] = min(lo[-1], a), max(hi[-1], b)
            else:
                index.append(k)
                lo.append(a)
                hi.append(b)
        self.index, self.lo, self.hi = index, lo, hi

    def series(self) -> tuple[np.ndarray, np.ndarray]:
        """(t, y) through each bucket's min and max in turn: one line that covers the signal's band."""
        if self.origin is None:
            return np.zeros(0), np.zeros(0)
        t = self.origin + (np.array(self.index, dtype=float) + 0.5) * self.width
        return np.repeat(t, 2), np.column_stack((self.lo, self.hi)).ravel()


class PlotData:
    """What the report's plots draw (see the module docstring)."""

    def __init__(self):
        self.history: dict[str, deque] = {q: deque() for q in SHIFT_CURVES}
        self.open: list[_Window] = []
        self.tracking = Envelope()
        self._spill = None
        self._spilled: list[tuple[object, int]] = []  #: (record, offset in the spill file)
        self.seen: set[str] = set()  #: the quantities with samples (the accumulator's)

    def start_shift(self, record) -> None:
        """A request: its plot window opens (with the history before it)."""
        self.open.append(_Window(record, self.history))

    def add(self, t: float, values: dict) -> None:
        """The quantities of one frame at ``t``."""
        if self.open and t > self.open[0].t1:
            self._close(t)
        for q, y in values.items():
            if q not in CURVE_SET or y != y:
                continue
            h = self.history[q]
            h.append((t, y))
            while h[0][0] < t - HISTORY_S:
                h.popleft()
            for w in self.open:
                if t <= w.t1:
                    ts, ys = w.curves[q]
                    ts.append(t)
                    ys.append(y)

    def add_samples(self, t: np.ndarray, curves: dict[str, np.ndarray]) -> None:
        """Samples in time order (non-decreasing ``t``): per quantity its values at those times,
        NaN where a sample does not carry it. The same as :meth:`add` on each sample in turn."""
        if not t.size:
            return
        for q, ys in curves.items():
            if q not in CURVE_SET:
                continue
            ok = ys == ys
            qt, qy = t[ok], ys[ok]
            if not qt.size:
                continue
            for w in self.open:  # a window takes the samples up to its end (it is closed at the next)
                upto = int(np.searchsorted(qt, w.t1, side="right"))
                ts, ys_ = w.curves[q]
                ts.frombytes(qt[:upto].tobytes())
                ys_.frombytes(qy[:upto].tobytes())
            h = self.history[q]  # what add leaves: the samples within HISTORY_S of the last
            cut = float(qt[-1]) - HISTORY_S
            while h and h[0][0] < cut:
                h.popleft()
            new = int(np.searchsorted(qt, cut, side="left"))
            h.extend(zip(qt[new:].tolist(), qy[new:].tolist()))
        at = 0
        while self.open:  # add closes the windows past their end at the first sample after the first one's
            at += int(np.searchsorted(t[at:], self.open[0].t1, side="right"))
            if at >= t.size:
                break
            self._close(float(t[at]))

    def errors(self, t: np.ndarray, x: np.ndarray, x_ref: np.ndarray) -> None:
        """True-position samples with the reference held at their instants: :meth:`error` on each."""
        ok = x_ref == x_ref
        add = self.tracking.add
        for t_, e in zip(t[ok].tolist(), (x[ok] - x_ref[ok]).tolist()):
            add(t_, e)

    def error(self, t: float, x: float, x_ref: float) -> None:
        """A true-position sample with the ECU's reference held at its instant."""
        if not math.isnan(x_ref):
            self.tracking.add(t, x - x_ref)

    def _close(self, t: float) -> None:
        still = []
        for w in self.open:
            if t > w.t1:
                self._write(w)
            else:
                still.append(w)
        self.open = still

    def _write(self, window: _Window) -> None:
        if self._spill is None:
            self._spill = tempfile.NamedTemporaryFile(prefix="clutch-plots-", suffix=".npy")
        offset = self._spill.seek(0, 2)
        for ts, ys in window.curves.values():
            np.save(self._spill, np.frombuffer(ts, dtype=float) if len(ts) else np.zeros(0))
            np.save(self._spill, np.frombuffer(ys, dtype=float) if len(ys) else np.zeros(0))
        self._spilled.append((window.record, offset))

    def finish(self) -> None:
        """The record has ended: every window is complete."""
        for w in self.open:
            self._write(w)
        self.open = []

    def shifts(self):
        """(shift record, {quantity: (t, y)}) of every shift, in order; read back one at a time."""
        for record, offset in self._spilled:
            self._spill.seek(offset)
            curves = {}
            for q in SHIFT_CURVES:
                t = np.load(self._spill)
                curves[q] = (t, np.load(self._spill))
            yield record, curves

    def close(self) -> None:
        """Drop the spill file."""
        if self._spill is not None:
            self._spill.close()  # a NamedTemporaryFile: removed with it
            self._spill = None

    def to_request(self) -> dict:
        """Everything a plot worker needs, as JSON-able data (the spill file by name)."""
        self.finish()
        if self._spill is not None:
            self._spill.flush()
        env = self.tracking
        return {"seen": sorted(self.seen), "spill": self._spill.name if self._spill is not None else None,
                "windows": [(asdict(record), offset) for record, offset in self._spilled],
                "tracking": {"origin": env.origin, "width": env.width, "index": env.index, "lo": env.lo,
                             "hi": env.hi}}

    @classmethod
    def from_request(cls, request: dict) -> "PlotData":
        """The plot data :meth:`to_request` describes (in the plot worker; the spill file read only)."""
        data = cls()
        data.seen = set(request["seen"])
        # the records' fields as attributes (the shift's own module needs the catalogue's: a heavy import)
        data._spilled = [(SimpleNamespace(**record), offset) for record, offset in request["windows"]]
        if request["spill"] is not None:
            data._spill = open(request["spill"], "rb")
        env = request["tracking"]
        data.tracking.origin, data.tracking.width = env["origin"], env["width"]
        data.tracking.index, data.tracking.lo, data.tracking.hi = env["index"], env["lo"], env["hi"]
        return data
