"""Performance indexes of a gear shift (docs/model.md 8.2), from sampled signals.

The same functions serve the offline closed loop and the bench's on-bus metrics.

Thresholds, from docs/model.md's stroke (x_open = 8 mm, kiss point 4.5 mm):
    * opening time: from the start of the movement t0 until x first reaches x_open - 0.2 mm;
    * closing time: from the closing command (t0 + 0.45 T for a full shift, t0 for a close
      request) until x <= 0.2 mm;
    * traction interruption: total time with x > 4.25 mm (clutch open beyond the kiss-point
      region), from t0 to the end of the record.
Crossing times are interpolated linearly between samples.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from hil_common.shift import CLOSING_COMMAND_FRACTION, DURATION_FRACTION

X_OPEN = 8.0e-3
OPEN_TOLERANCE = 0.2e-3
CLOSED_THRESHOLD = 0.2e-3
KISS_THRESHOLD = 4.25e-3
TI_TARGET_S = 0.3  #: "typically below 300 ms" [P]

WINDOW_FRACTION = DURATION_FRACTION


@dataclass(frozen=True)
class ShiftIndexes:
    """Figures of one shift; times in s, positions in m, None when not applicable or not reached."""

    kind: str
    T: float
    t0: float
    rms_error: float
    max_error: float
    opening_time: float | None
    closing_time: float | None
    traction_interruption: float | None
    samples: int

    def as_dict(self) -> dict:
        return asdict(self)


def _first_crossing(t: np.ndarray, y: np.ndarray, level: float, t_from: float, rising: bool) -> float | None:
    """First time at or after ``t_from`` where y crosses ``level`` (interpolated)."""
    mask = t >= t_from
    tt, yy = t[mask], y[mask]
    if tt.size == 0:
        return None
    hit = yy >= level if rising else yy <= level
    idx = np.flatnonzero(hit)
    if idx.size == 0:
        return None
    k = int(idx[0])
    if k == 0:
        return float(tt[0])
    y0, y1 = yy[k - 1], yy[k]
    frac = (level - y0) / (y1 - y0) if y1 != y0 else 1.0
    return float(tt[k - 1] + frac * (tt[k] - tt[k - 1]))


def time_above(t: np.ndarray, y: np.ndarray, level: float, t_from: float = -math.inf,
               t_to: float = math.inf) -> float:
    """Total time with y > level within [t_from, t_to], crossings interpolated."""
    mask = (t >= t_from) & (t <= t_to)
    tt, yy = t[mask], y[mask] - level
    if tt.size < 2:
        return 0.0
    a, b, dt = yy[:-1], yy[1:], np.diff(tt)
    both = (a > 0) & (b > 0)
    one = (a > 0) ^ (b > 0)  # a crossing inside the interval: count the part above, interpolated
    above = np.where(a > 0, a, b)[one]
    return float(dt[both].sum() + (dt[one] * above / (np.abs(a[one]) + np.abs(b[one]))).sum())


def tracking_error(t: np.ndarray, x: np.ndarray, x_ref: np.ndarray, t_from: float, t_to: float) -> tuple[float, float, int]:
    """rms and max |x - x*| over [t_from, t_to], and the number of samples used."""
    mask = (t >= t_from - 1e-12) & (t <= t_to + 1e-12)
    e = x[mask] - x_ref[mask]
    if e.size == 0:
        return math.nan, math.nan, 0
    return float(np.sqrt(np.mean(e * e))), float(np.max(np.abs(e))), int(e.size)


def shift_indexes(t: np.ndarray, x: np.ndarray, x_ref: np.ndarray, *, kind: str, T: float, t0: float,
                  x_open: float = X_OPEN, t_until: float = math.inf) -> ShiftIndexes:
    """Indexes of one shift starting at ``t0`` (the first sample of the movement).

    ``t_until`` ends the search for crossings and the traction-interruption count (the next
    request, when shifts follow each other).
    """
    if kind not in WINDOW_FRACTION:
        raise ValueError(f"kind: expected one of {sorted(WINDOW_FRACTION)}, got {kind!r}")
    t, x, x_ref = (np.asarray(a, dtype=float) for a in (t, x, x_ref))
    inside = t <= t_until
    t, x, x_ref = t[inside], x[inside], x_ref[inside]
    rms, peak, n = tracking_error(t, x, x_ref, t0, t0 + WINDOW_FRACTION[kind] * T)
    opening = closing = ti = None
    if kind in ("full", "open"):
        hit = _first_crossing(t, x, x_open - OPEN_TOLERANCE, t0, rising=True)
        opening = None if hit is None else hit - t0
    if kind in ("full", "close"):
        t_cmd = t0 + CLOSING_COMMAND_FRACTION[kind] * T
        hit = _first_crossing(t, x, CLOSED_THRESHOLD, t_cmd, rising=False)
        closing = None if hit is None else hit - t_cmd
    if kind == "full":
        ti = time_above(t, x, KISS_THRESHOLD, t0, t_until)
    return ShiftIndexes(kind, T, t0, rms, peak, opening, closing, ti, n)
