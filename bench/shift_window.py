"""One shift's samples, from its request to the next, reduced to its figures in bounded memory.

A shift's figures (docs/model.md 8.2, :mod:`bench.indexes`) need the true position with the ECU's
reference held at its instants, and the chamber pressure with its reference, from the request
until the next request (or the end of the record). The tracking window ends after
``DURATION_FRACTION * T``; past it only the first crossings not found yet and the traction
interruption still depend on new samples. So once the window has passed and :data:`CHUNK`
samples are buffered, the buffer is reduced to those partial figures and its last sample (the
start of the next chunk's first interval): a shift followed by an hour of idling costs no more
memory than a short one.
"""

from __future__ import annotations

import functools
import math
from array import array
from dataclasses import dataclass, field

import numpy as np

from bench.expected import X_OPEN, expected_shift
from bench.indexes import (CLOSED_THRESHOLD, KISS_THRESHOLD, OPEN_TOLERANCE, _first_crossing, time_above,
                           tracking_error)
from hil_common.shift import CLOSING_COMMAND_FRACTION, DURATION_FRACTION

CHUNK = 16384  #: samples buffered past the tracking window before they are reduced
EDGE_S = 1e-12  #: a sample this close before the request belongs to the shift (the indexes' tolerance)


def _extend(arrays: tuple[array, ...], values: tuple[np.ndarray, ...]) -> None:
    for a, v in zip(arrays, values):
        a.frombytes(np.ascontiguousarray(v, dtype=np.float64).tobytes())


@dataclass
class ShiftRecord:
    """What the bench knows of one request."""

    index: int
    request_id: int
    kind: str
    T: float
    t_request: float
    thresholds: dict[str, float] = field(default_factory=dict)
    t_until: float = math.inf  #: the next request (end of this shift's evaluation)
    expected: tuple[str, float] | None = None  #: (kind, T) the scenario asked for, when it names this shift

    @property
    def window_end(self) -> float:
        """The end of the tracking window (the indexes' rms and max errors)."""
        return self.t_request + DURATION_FRACTION[self.kind] * self.T


@functools.lru_cache(maxsize=64)
def _expected(kind: str, T: float, x_start: float):
    """The expected trajectory of a shift (a Python loop over its generator steps: computed once
    per kind and T, however many times a soak run repeats the shift)."""
    return expected_shift(kind, T, x_start)


def prepare_expected(steps) -> None:
    """Compute the expected trajectories of a scenario's shifts (its ``ShiftStep`` list) now, before the
    run: a realtime run would otherwise compute each (about 50 ms) in its loop, when the shift's
    window closes."""
    for step in steps:
        _expected(step.command, step.T, X_OPEN if step.command == "close" else 0.0)


class ShiftWindow:
    """The samples of one shift and its partial figures (see the module docstring)."""

    def __init__(self, record: ShiftRecord):
        self.record = record
        self.t, self.x, self.x_ref = array("d"), array("d"), array("d")  #: x* held, NaN before the first
        self.pt, self.p2, self.p2_ref = array("d"), array("d"), array("d")
        self.tracking: dict | None = None  #: the window's figures, once computed
        self.opening: float | None = None
        self.closing: float | None = None
        self.ti = 0.0
        self.reduced = False
        self._t_window_end = record.window_end + EDGE_S

    def add_position(self, t: float, x: float, x_ref: float) -> None:
        """A true-position sample with the ECU's reference held at its instant."""
        record = self.record
        if t < record.t_request - EDGE_S or t > record.t_until:
            return
        self.t.append(t)
        self.x.append(x)
        self.x_ref.append(x_ref)
        if len(self.t) >= CHUNK and t > self._t_window_end:
            self._reduce(keep_last=True)

    def add_pressure(self, t: float, p2: float, p2_ref: float) -> None:
        """A chamber-pressure sample with the ECU's pressure reference held at its instant (window only)."""
        if self.record.t_request - EDGE_S <= t <= min(self._t_window_end, self.record.t_until):
            self.pt.append(t)
            self.p2.append(p2)
            self.p2_ref.append(p2_ref)

    def add_instants(self, positions: tuple[np.ndarray, ...], pressures: tuple[np.ndarray, ...]) -> None:
        """The samples of whole instants in time order (non-decreasing): positions ``(t, x, x_ref,
        instant)`` and pressures ``(t, p2, p2_ref, instant)``, ``instant`` numbering the instants. The
        same as :meth:`add_position` on each of an instant's positions, then :meth:`add_pressure` on
        each of its pressures, instant by instant: a reduction sees the pressures of the instants before its own."""
        r = self.record
        t, x, x_ref, k = positions
        keep = (t >= r.t_request - EDGE_S) & (t <= r.t_until)
        if not keep.all():
            t, x, x_ref, k = t[keep], x[keep], x_ref[keep], k[keep]
        pt, p2, p2_ref, pk = pressures
        keep = (pt >= r.t_request - EDGE_S) & (pt <= min(self._t_window_end, r.t_until))
        pt, p2, p2_ref, pk = pt[keep], p2[keep], p2_ref[keep], pk[keep]
        while t.size:
            # the sample at which add_position would reduce: the buffer full and past the window
            at = max(CHUNK - len(self.t) - 1, int(np.searchsorted(t, self._t_window_end, side="right")))
            if at >= t.size:
                _extend((self.t, self.x, self.x_ref), (t, x, x_ref))
                break
            _extend((self.t, self.x, self.x_ref), (t[:at + 1], x[:at + 1], x_ref[:at + 1]))
            before = int(np.searchsorted(pk, k[at], side="left"))  # the pressures of the instants before
            _extend((self.pt, self.p2, self.p2_ref), (pt[:before], p2[:before], p2_ref[:before]))
            pt, p2, p2_ref, pk = pt[before:], p2[before:], p2_ref[before:], pk[before:]
            self._reduce(keep_last=True)
            t, x, x_ref, k = t[at + 1:], x[at + 1:], x_ref[at + 1:], k[at + 1:]
        _extend((self.pt, self.p2, self.p2_ref), (pt, p2, p2_ref))

    def close(self) -> None:
        """No more samples: reduce what is buffered."""
        self._reduce(keep_last=False)

    def _reduce(self, keep_last: bool) -> None:
        r = self.record
        t, x, x_ref = (np.array(a, dtype=float) for a in (self.t, self.x, self.x_ref))
        if self.tracking is None:
            self.tracking = self._tracking(t, x, x_ref)
        if r.kind in ("full", "open") and self.opening is None:
            hit = _first_crossing(t, x, X_OPEN - OPEN_TOLERANCE, r.t_request, rising=True)
            self.opening = None if hit is None else hit - r.t_request
        if r.kind in ("full", "close") and self.closing is None:
            t_cmd = r.t_request + CLOSING_COMMAND_FRACTION[r.kind] * r.T
            hit = _first_crossing(t, x, CLOSED_THRESHOLD, t_cmd, rising=False)
            self.closing = None if hit is None else hit - t_cmd
        if r.kind == "full":
            self.ti += time_above(t, x, KISS_THRESHOLD, r.t_request, r.t_until)
        self.reduced = True
        last = (t[-1], x[-1], x_ref[-1]) if keep_last and t.size else None
        for a in (self.t, self.x, self.x_ref):
            del a[:]
        if last is not None:
            self.t.append(last[0])
            self.x.append(last[1])
            self.x_ref.append(last[2])

    def _tracking(self, t: np.ndarray, x: np.ndarray, x_ref: np.ndarray) -> dict:
        """rms/max of x - x* and of x against the expected trajectory over the window, p2 - p2*."""
        r = self.record
        x_ref = np.nan_to_num(x_ref)
        rms, peak, n = tracking_error(t, x, x_ref, r.t_request, r.window_end)
        kind, T = r.expected or (r.kind, r.T)  # what the scenario asked for
        x_start = X_OPEN if kind == "close" else 0.0
        x_exp = _expected(kind, T, x_start).at(t - r.t_request)
        rms_exp, max_exp, _ = tracking_error(t, x, x_exp, r.t_request, r.window_end)
        pt, p2, p2_ref = (np.array(a, dtype=float)
                          for a in (self.pt, self.p2, self.p2_ref))
        rms_p, max_p, _ = tracking_error(pt, p2, np.nan_to_num(p2_ref), r.t_request, r.window_end)
        for a in (self.pt, self.p2, self.p2_ref):
            del a[:]
        return {"rms_error": rms, "max_error": peak, "samples": n, "rms_error_vs_expected": rms_exp,
                "max_error_vs_expected": max_exp, "rms_pressure_error": rms_p, "max_pressure_error": max_p}

    def figures(self) -> dict:
        """The shift's indexes (:class:`bench.indexes.ShiftIndexes` fields) and tracking figures."""
        r, tr = self.record, self.tracking or {}
        ti = self.ti if r.kind == "full" else None
        return {"kind": r.kind, "T": r.T, "t0": r.t_request, "rms_error": tr.get("rms_error", math.nan),
                "max_error": tr.get("max_error", math.nan), "opening_time": self.opening,
                "closing_time": self.closing, "traction_interruption": ti, "samples": tr.get("samples", 0),
                "rms_error_vs_expected": tr.get("rms_error_vs_expected", math.nan),
                "max_error_vs_expected": tr.get("max_error_vs_expected", math.nan),
                "rms_pressure_error": tr.get("rms_pressure_error", math.nan),
                "max_pressure_error": tr.get("max_pressure_error", math.nan)}
