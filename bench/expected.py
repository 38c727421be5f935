"""What a shift should look like: the bench's own expected position reference (docs/model.md 8.1, 7.1).

The bench judges an ECU it did not write, so it derives the expected trajectory of every shift
from the scenario alone (the kind of shift and its time T; the request's instant from the bus),
with its own implementation of the benchmark's raw set-point (8.1, the half shifts of
docs/departures.md D15) and of the reference filter (7.1: the second-order nonlinear filter of
Zanasi, Guarino Lo Bianco and Tonielli, then the jerk stage, a moving average of its output
integrated exactly). Nothing here comes from the soft ECU: a reference bug in an ECU, the soft one
included, shows up as an error against this trajectory. ``tests/bench/test_expected.py`` holds the
two implementations equal.

The generator runs at Tr = 0.1 ms from rest at the shift's starting position; the expected x* at a
time t after the request is the generator's output at the latest instant k Tr <= t.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hil_common.shift import CLOSE_FRACTION, DURATION_FRACTION, OPEN_FRACTION, SETTLE_FRACTION, SHIFT_KINDS

TR = 1e-4  #: the generator's period [s] (7.1: 0.1 ms whatever the ECU's Ts)
X_OPEN = 8.0e-3  #: disengaged position [m] (8.1)
X_KISS = 4.5e-3  #: kiss point [m]
X_SLIP_END = 1.0e-3  #: end of the modulated engagement [m]
#: a time within this of a segment boundary is on the later segment: the shift time travels rounded
#: (0.7 s decodes as 0.7000000000000001 s), and a boundary must not move by one Tr because of it
SEGMENT_SLACK_S = 1e-9


def filter_bounds(T: float, x_open: float = X_OPEN) -> tuple[float, float, float]:
    """(vmax, amax, Tj) of 8.1: 3 x_open/T, 60 x_open/T^2, 0.03 T."""
    return 3.0 * x_open / T, 60.0 * x_open / (T * T), 0.03 * T


def setpoint(kind: str, T: float, t: float, x_start: float) -> float:
    """The raw set-point r at time ``t`` after the request of a ``kind`` shift of time ``T``.

    A full shift is 8.1 with tau = t/T; "open" is its opening part held; "close" its closing part
    started at the request, from ``x_start`` (its kiss and slip levels never above x_start).
    """
    edge = SEGMENT_SLACK_S
    if t < -edge:
        return x_start
    if kind == "open" or (kind == "full" and t < OPEN_FRACTION * T - edge):
        return X_OPEN
    since = t - OPEN_FRACTION * T if kind == "full" else t  # time since the closing began
    s = since / T if kind == "close" else t / T - OPEN_FRACTION
    kiss, slip = (min(X_KISS, x_start), min(X_SLIP_END, x_start)) if kind == "close" else (X_KISS, X_SLIP_END)
    if since < 0.25 * T - edge:  # the fast return to the kiss point: tau in [0.45, 0.70) of the full shift
        return kiss
    if since < 0.45 * T - edge:  # modulated engagement: tau in [0.70, 0.90)
        return kiss - (kiss - slip) * (s - 0.25) / 0.20
    if since < CLOSE_FRACTION * T - edge:  # final closing: tau in [0.90, 1)
        return slip * (CLOSE_FRACTION - s) / 0.10
    return 0.0


def reference_filter(r: np.ndarray, vmax: float, amax: float, Tj: float, x0: float, Tr: float = TR) -> np.ndarray:
    """x* at every generator instant for the raw set-points ``r`` (7.1 (a) then (b)), from rest at x0.

    Row k is the output at instant k (before the step's update), as the ECU samples it.
    """
    n_avg = max(1, int(round(Tj / Tr)))
    U = amax
    xf, vf, r_prev = x0, 0.0, x0  # the filter at rest at x0
    x, v, a = x0, 0.0, 0.0  # the jerk stage's integrator
    ring, pos, window = [0.0] * n_avg, 0, n_avg * Tr
    out = np.empty(len(r))
    for k, rk in enumerate(r):
        # (a) the second-order sliding-mode filter: u is its acceleration
        e, e_dot = xf - rk, vf - (rk - r_prev) / Tr
        z = (e / Tr + e_dot / 2.0) / (Tr * U)
        z_dot = e_dot / (Tr * U)
        m = math.floor((1.0 + math.sqrt(1.0 + 8.0 * abs(z))) / 2.0)
        sg = z_dot + z / m + (m - 1.0) / 2.0 * _sign(z)
        u = -U * max(-1.0, min(1.0, sg)) * (1.0 + _sign(vf * _sign(sg) + vmax - Tr * U)) / 2.0
        v_next = vf + Tr * u
        xf, vf, r_prev = xf + Tr / 2.0 * (vf + v_next), v_next, rk
        # (b) the moving average of u over Tj, integrated exactly (piecewise-constant jerk)
        jerk = (u - ring[pos]) / window
        ring[pos] = u
        pos = (pos + 1) % n_avg
        out[k] = x
        x, v, a = (x + Tr * v + Tr * Tr / 2.0 * a + Tr ** 3 / 6.0 * jerk, v + Tr * a + Tr * Tr / 2.0 * jerk,
                   a + Tr * jerk)
    return out


def _sign(u: float) -> float:
    return 1.0 if u > 0.0 else (-1.0 if u < 0.0 else 0.0)


@dataclass(frozen=True)
class ExpectedShift:
    """The expected x* of one shift, at Tr from its request (t = 0) until it has settled."""

    kind: str
    T: float
    x_start: float
    x_ref: np.ndarray  #: x* at k Tr, k = 0..n-1
    Tr: float = TR

    def at(self, t: np.ndarray) -> np.ndarray:
        """Expected x* at times ``t`` after the request (x_start before it; the last value after the end)."""
        t = np.asarray(t, dtype=float)
        k = np.clip(np.floor(t / self.Tr + 1e-6).astype(np.int64), 0, self.x_ref.size - 1)
        return np.where(t >= 0.0, self.x_ref[k], self.x_start)


def expected_shift(kind: str, T: float, x_start: float | None = None) -> ExpectedShift:
    """What a ``kind`` shift of time ``T`` served at its request should look like.

    Args:
        kind: "full", "open" or "close".
        T: the shift time [s].
        x_start: the position it starts from; default the engaged clutch (0), or the open one
            (X_OPEN) for a close.
    """
    if kind not in SHIFT_KINDS:
        raise ValueError(f"`kind` must be one of {SHIFT_KINDS}, got {kind!r}.")
    if isinstance(T, bool) or not isinstance(T, (int, float)) or not math.isfinite(T) or T <= 0:
        raise ValueError(f"`T` must be positive and finite, got {T!r}.")
    if x_start is None:
        x_start = X_OPEN if kind == "close" else 0.0
    t_end = (DURATION_FRACTION[kind] + SETTLE_FRACTION) * T
    n = int(math.ceil(t_end / TR - 1e-9)) + 1
    r = np.array([setpoint(kind, T, k * TR, x_start) for k in range(n)])
    vmax, amax, Tj = filter_bounds(T)
    return ExpectedShift(kind, float(T), float(x_start), reference_filter(r, vmax, amax, Tj, x_start))


__all__ = ["ExpectedShift", "expected_shift", "setpoint", "reference_filter", "filter_bounds", "TR", "X_OPEN",
           "X_KISS", "X_SLIP_END", "SEGMENT_SLACK_S"]
