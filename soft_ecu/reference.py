"""Reference generator (docs/model.md 7.1) and gear-shift set-points (8.1).

Two stages, both run at their own rate Tr = 0.1 ms, independent of the ECU
period Ts:

(a) `ZanasiFilter`: the discrete second-order nonlinear filter of Zanasi,
    Guarino Lo Bianco & Tonielli (2000), bounding velocity (vmax) and
    acceleration (amax). Per-step algorithm exactly as docs/model.md 7.1(a).
(b) `JerkStage`: a moving average of length Tj = N*Tr of the filter output,
    integrated exactly (piecewise-constant jerk), giving x*, v*, a*, j*.

`ReferenceGenerator` chains both per step (the API the ECU node calls every
Tr). `generate_reference` runs the same arithmetic over a whole raw set-point
array in a numba kernel, and `shift_reference` builds the benchmark reference
of a `ShiftProfile` as a `ReferenceTrajectory` that can be sampled at any
controller instant.

Shift profiles (`ShiftProfile`): "full" is 8.1 verbatim. The half shifts
"open" and "close" are the two halves of the same full shift, parameterised
by the *same* shift time T (so the filter bounds vmax = 3 x_open/T,
amax = 60 x_open/T^2, Tj = 0.03 T are identical and "open" followed by
"close" issued 0.45 T later reproduces "full"):

- "open":  r = x_start for tau < 0, x_open for tau >= 0 (the first 0.45 T of
  the full shift, then held).
- "close": r = x_start for tau < 0; then, with tau measured from the closing
  command, x_kp for 0 <= tau < 0.25, the ramp x_kp -> x_e over 0.25..0.45,
  x_e -> 0 over 0.45..0.55, and 0 afterwards (the last 0.55 T of the full
  shift). The kiss-point and slip levels are capped at x_start, so a close
  request never moves the clutch further open.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from hil_common.shift import CLOSE_FRACTION, DURATION_FRACTION, OPEN_FRACTION, SHIFT_KINDS

TR_DEFAULT = 1e-4  #: reference generator period Tr [s]
LAZY_CHUNK_ROWS = 256  #: rows a lazy ReferenceTrajectory makes at least per call (25.6 ms at Tr; ~10 us)
#: a time within this of a profile's segment boundary is on the later segment [s]. The boundaries
#: (t0 + 0.45 T, ...) often fall on a generator instant, where rounding of T would otherwise
#: decide the side: the DBC's ShiftTime decodes 0.7 s as 0.7000000000000001 s, which without the
#: slack steps the set-point one Tr later than 0.7 does.
BOUNDARY_SLACK_S = 1e-9


def _check_positive(name: str, val: float) -> float:
    if isinstance(val, bool) or not isinstance(val, (int, float, np.floating)) or not math.isfinite(val) or val <= 0:
        raise ValueError(f"`{name}` must be positive and finite, got {val!r}.")
    return float(val)


def _sgn(u: float) -> float:
    return 1.0 if u > 0.0 else (-1.0 if u < 0.0 else 0.0)


# --------------------------------------------------------------------------- stage (a)
class ZanasiFilter:
    """Discrete second-order nonlinear filter, bounds vmax and amax (7.1(a))."""

    __slots__ = ("vmax", "amax", "Tr", "xf", "vf", "r_prev")

    def __init__(self, vmax: float, amax: float, Tr: float = TR_DEFAULT, x0: float = 0.0) -> None:
        self.vmax = _check_positive("vmax", vmax)
        self.amax = _check_positive("amax", amax)
        self.Tr = _check_positive("Tr", Tr)
        self.reset(x0)

    def reset(self, x0: float = 0.0) -> None:
        """Rest at x0, with the previous raw set-point equal to x0."""
        self.xf = float(x0)
        self.vf = 0.0
        self.r_prev = float(x0)

    def step(self, r: float) -> tuple[float, float, float]:
        """Feed r_k; return (xf_k, vf_k, af_k) and advance to k+1."""
        Tr, U = self.Tr, self.amax
        xf, vf = self.xf, self.vf
        r_dot = (r - self.r_prev) / Tr
        e = xf - r
        e_dot = vf - r_dot
        z = (e / Tr + e_dot / 2.0) / (Tr * U)
        z_dot = e_dot / (Tr * U)
        mz = math.floor((1.0 + math.sqrt(1.0 + 8.0 * abs(z))) / 2.0)
        sg = z_dot + z / mz + (mz - 1.0) / 2.0 * _sgn(z)
        u = -U * max(-1.0, min(1.0, sg)) * (1.0 + _sgn(vf * _sgn(sg) + self.vmax - Tr * U)) / 2.0
        vf_new = vf + Tr * u
        self.xf = xf + Tr / 2.0 * (vf + vf_new)
        self.vf = vf_new
        self.r_prev = r
        return xf, vf, u


# --------------------------------------------------------------------------- stage (b)
class JerkStage:
    """Moving average of length N*Tr of the filter output, with exact derivatives (7.1(b))."""

    __slots__ = ("N", "Tr", "Tj", "x", "v", "a", "_buf", "_pos")

    def __init__(self, N: int, Tr: float = TR_DEFAULT, x0: float = 0.0) -> None:
        if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or N < 1:
            raise ValueError(f"`N` must be an integer >= 1, got {N!r}.")
        self.N = int(N)
        self.Tr = _check_positive("Tr", Tr)
        self.Tj = self.N * self.Tr
        self.reset(x0)

    def reset(self, x0: float = 0.0) -> None:
        self.x = float(x0)
        self.v = 0.0
        self.a = 0.0
        self._buf = [0.0] * self.N  # af_{k-N}..af_{k-1}, ring buffer
        self._pos = 0

    def step(self, af: float) -> tuple[float, float, float, float]:
        """Feed af_k; return (x*_k, v*_k, a*_k, j*_k) and advance to k+1."""
        Tr = self.Tr
        old = self._buf[self._pos]
        self._buf[self._pos] = af
        self._pos = (self._pos + 1) % self.N
        j = (af - old) / self.Tj
        x, v, a = self.x, self.v, self.a
        self.x = x + Tr * v + Tr * Tr / 2.0 * a + Tr**3 / 6.0 * j
        self.v = v + Tr * a + Tr * Tr / 2.0 * j
        self.a = a + Tr * j
        return x, v, a, j


def jerk_length(Tj: float, Tr: float = TR_DEFAULT) -> int:
    """Moving-average length N = max(1, round(Tj/Tr))."""
    _check_positive("Tj", Tj)
    return max(1, int(round(Tj / _check_positive("Tr", Tr))))


class ReferenceGenerator:
    """Both stages chained; call `step(r_k)` once every Tr.

    Attributes `x`, `v`, `a`, `j` hold the outputs of the last step.
    """

    __slots__ = ("filter", "jerk", "x", "v", "a", "j")

    def __init__(self, vmax: float, amax: float, Tj: float, Tr: float = TR_DEFAULT, x0: float = 0.0) -> None:
        self.filter = ZanasiFilter(vmax, amax, Tr, x0)
        self.jerk = JerkStage(jerk_length(Tj, Tr), Tr, x0)
        self.x, self.v, self.a, self.j = float(x0), 0.0, 0.0, 0.0

    @classmethod
    def for_shift_time(cls, T: float, x_open: float = 8.0e-3, Tr: float = TR_DEFAULT,
                       x0: float = 0.0) -> ReferenceGenerator:
        """Bounds of 8.1: vmax = 3 x_open/T, amax = 60 x_open/T^2, Tj = 0.03 T."""
        vmax, amax, Tj = shift_bounds(T, x_open)
        return cls(vmax, amax, Tj, Tr, x0)

    @property
    def Tr(self) -> float:
        return self.filter.Tr

    def reset(self, x0: float = 0.0) -> None:
        self.filter.reset(x0)
        self.jerk.reset(x0)
        self.x, self.v, self.a, self.j = float(x0), 0.0, 0.0, 0.0

    def step(self, r: float) -> tuple[float, float, float, float]:
        """Feed r_k; return (x*_k, v*_k, a*_k, j*_k)."""
        _, _, af = self.filter.step(r)
        self.x, self.v, self.a, self.j = out = self.jerk.step(af)
        return out


# --------------------------------------------------------------------------- batch kernel
#: the generator's state between two calls of _generate_rows: filter (xf, vf), the last raw
#: sample, the jerk integrator (x, v, a) and the jerk buffer's position
G_XF, G_VF, G_RPREV, G_X, G_V, G_A, G_POS = range(7)


@njit(cache=True)
def _generate_rows(r, vmax, amax, N, Tr, g, buf, out, k0, k1):  # pragma: no cover - compiled
    """Rows k0 .. k1-1 of the generator over r, from its state ``g`` and jerk buffer ``buf``
    (both updated): the rows in one call or in many are the same numbers."""
    U = amax
    xf, vf, r_prev = g[G_XF], g[G_VF], g[G_RPREV]
    x, v, a = g[G_X], g[G_V], g[G_A]
    pos = int(g[G_POS])
    Tj = N * Tr
    for k in range(k0, k1):
        rk = r[k]
        r_dot = (rk - r_prev) / Tr
        e = xf - rk
        e_dot = vf - r_dot
        z = (e / Tr + e_dot / 2.0) / (Tr * U)
        z_dot = e_dot / (Tr * U)
        mz = math.floor((1.0 + math.sqrt(1.0 + 8.0 * abs(z))) / 2.0)
        sz = 1.0 if z > 0.0 else (-1.0 if z < 0.0 else 0.0)
        sg = z_dot + z / mz + (mz - 1.0) / 2.0 * sz
        ssg = 1.0 if sg > 0.0 else (-1.0 if sg < 0.0 else 0.0)
        w = vf * ssg + vmax - Tr * U
        sw = 1.0 if w > 0.0 else (-1.0 if w < 0.0 else 0.0)
        u = -U * max(-1.0, min(1.0, sg)) * (1.0 + sw) / 2.0
        vf_new = vf + Tr * u
        xf = xf + Tr / 2.0 * (vf + vf_new)
        vf = vf_new
        r_prev = rk
        old = buf[pos]
        buf[pos] = u
        pos = (pos + 1) % N
        j = (u - old) / Tj
        out[k, 0] = x
        out[k, 1] = v
        out[k, 2] = a
        out[k, 3] = j
        x = x + Tr * v + Tr * Tr / 2.0 * a + Tr**3 / 6.0 * j
        v = v + Tr * a + Tr * Tr / 2.0 * j
        a = a + Tr * j
    g[G_XF], g[G_VF], g[G_RPREV] = xf, vf, r_prev
    g[G_X], g[G_V], g[G_A] = x, v, a
    g[G_POS] = pos


_KIND_CODE = {"open": 0, "full": 1, "close": 2}  #: ShiftProfile.kind as _raw_samples takes it


@njit(cache=True, inline="always")
def _closing_at(s, since, T, x_kp, x_e):  # pragma: no cover - compiled
    """The closing half of 8.1 at s = (time since the closing started)/T, which ends at CLOSE_FRACTION
    (the kiss point until 0.25, the modulated ramp until 0.45, the final closing); the segments are
    chosen on ``since`` [s], with BOUNDARY_SLACK_S."""
    edge = BOUNDARY_SLACK_S
    if since < 0.25 * T - edge:
        return x_kp
    if since < 0.45 * T - edge:
        return x_kp - (x_kp - x_e) * (s - 0.25) / 0.20
    if since < CLOSE_FRACTION * T - edge:
        return x_e * (CLOSE_FRACTION - s) / 0.10
    return 0.0


@njit(cache=True, inline="always")
def _raw_at(kind, T, t0, x_open, x_kp, x_e, x_start, t):  # pragma: no cover - compiled
    """The raw set-point of 8.1 at time ``t`` (each segment from BOUNDARY_SLACK_S before its boundary)."""
    elapsed = t - t0
    tau = elapsed / T
    if kind == 0:
        moving = x_open
    elif kind == 1:
        closing = _closing_at(tau - OPEN_FRACTION, elapsed - OPEN_FRACTION * T, T, x_kp, x_e)
        moving = x_open if elapsed < OPEN_FRACTION * T - BOUNDARY_SLACK_S else closing
    else:
        moving = _closing_at(tau, elapsed, T, min(x_kp, x_start), min(x_e, x_start))
    return x_start if elapsed < -BOUNDARY_SLACK_S else moving


@njit(cache=True)
def _raw_samples(kind, T, t0, x_open, x_kp, x_e, x_start, Tr, r, k0, k1):  # pragma: no cover - compiled
    """r[k] = the raw set-point at t_k = k * Tr (np.arange(n) * Tr's numbers) for k in k0 .. k1-1."""
    for k in range(k0, k1):
        r[k] = _raw_at(kind, T, t0, x_open, x_kp, x_e, x_start, k * Tr)


@njit(cache=True)
def _raw_of_times(kind, T, t0, x_open, x_kp, x_e, x_start, t, r):  # pragma: no cover - compiled
    """r[i] = the raw set-point at t[i]."""
    for i in range(t.size):
        r[i] = _raw_at(kind, T, t0, x_open, x_kp, x_e, x_start, t[i])


def _generator_state(x0: float, N: int) -> tuple[np.ndarray, np.ndarray]:
    """The generator at rest at x0: its state and its (empty) jerk buffer."""
    g = np.zeros(7)
    g[G_XF] = g[G_RPREV] = g[G_X] = x0
    return g, np.zeros(N)


def generate_reference(r: np.ndarray, vmax: float, amax: float, Tj: float, Tr: float = TR_DEFAULT,
                       x0: float | None = None) -> np.ndarray:
    """Run `ReferenceGenerator` over the raw samples r_k = r(k*Tr); return (n, 4) [x*, v*, a*, j*].

    `x0` defaults to r[0]. Same arithmetic as the per-step classes (compiled).
    """
    r = np.ascontiguousarray(r, dtype=np.float64)
    if r.ndim != 1 or r.size == 0 or not np.all(np.isfinite(r)):
        raise ValueError("`r` must be a non-empty finite 1-D array.")
    vmax = _check_positive("vmax", vmax)
    amax = _check_positive("amax", amax)
    N = jerk_length(Tj, Tr)
    out = np.empty((r.size, 4))
    g, buf = _generator_state(float(r[0] if x0 is None else x0), N)
    _generate_rows(r, vmax, amax, N, float(Tr), g, buf, out, 0, r.size)
    return out


# --------------------------------------------------------------------------- set-points (8.1)
def shift_bounds(T: float, x_open: float = 8.0e-3) -> tuple[float, float, float]:
    """(vmax, amax, Tj) of 8.1 for shift time T."""
    T = _check_positive("T", T)
    x_open = _check_positive("x_open", x_open)
    return 3.0 * x_open / T, 60.0 * x_open / T**2, 0.03 * T


@dataclass(frozen=True)
class ShiftProfile:
    """Raw set-point r(t) of a shift request (8.1; half shifts as in the module docstring)."""

    T: float  #: shift time [s]
    kind: str = "full"  #: "full", "open" or "close"
    t0: float = 0.05  #: start of the movement [s]
    x_open: float = 8.0e-3  #: disengaged position [m]
    x_kp: float = 4.5e-3  #: kiss point [m]
    x_e: float = 1.0e-3  #: end of modulated engagement [m]
    #: position before t0 [m]; None = 0 for "full"/"open", x_open for "close"
    x_start: float | None = None
    tail: float = 0.15  #: time simulated after the end of the movement [s]

    def __post_init__(self) -> None:
        _check_positive("T", self.T)
        if self.kind not in SHIFT_KINDS:
            raise ValueError(f"`kind` must be one of {SHIFT_KINDS}, got {self.kind!r}.")
        for name in ("t0", "tail"):
            v = getattr(self, name)
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"`{name}` must be finite and >= 0, got {v!r}.")
        if not 0 < self.x_e < self.x_kp < self.x_open:
            raise ValueError("`x_e`, `x_kp`, `x_open` must satisfy 0 < x_e < x_kp < x_open.")
        if self.x_start is None:
            object.__setattr__(self, "x_start", self.x_open if self.kind == "close" else 0.0)
        elif not (math.isfinite(self.x_start) and self.x_start >= 0):
            raise ValueError(f"`x_start` must be finite and >= 0, got {self.x_start!r}.")

    @property
    def bounds(self) -> tuple[float, float, float]:
        """(vmax, amax, Tj) of the filter."""
        return shift_bounds(self.T, self.x_open)

    @property
    def duration(self) -> float:
        """Length of the movement after t0 [s]: T, 0.45 T or 0.55 T."""
        return self.T * DURATION_FRACTION[self.kind]

    @property
    def t_end(self) -> float:
        """End of the simulation: t0 + duration + tail [s]."""
        return self.t0 + self.duration + self.tail

    def r(self, t: float) -> float:
        """Raw set-point at time t [m]."""
        return float(self.r_array(np.array([t], dtype=float))[0])

    def samples(self, Tr: float = TR_DEFAULT) -> tuple[np.ndarray, np.ndarray]:
        """(t_k, r_k) for k = 0 .. ceil(t_end/Tr)."""
        n = int(math.ceil(self.t_end / Tr - 1e-9)) + 1
        t = np.arange(n) * Tr
        return t, self.r_array(t)

    def r_array(self, t: np.ndarray) -> np.ndarray:
        """``r`` over an array of times (compiled: the same function the ECU's lazy reference runs)."""
        t = np.asarray(t, dtype=np.float64)
        r = np.empty(t.shape)  # a 0-d time gives a 0-d r, as numpy would
        _raw_of_times(*self.constants(), np.ascontiguousarray(t).reshape(-1), r.reshape(-1))
        return r

    def constants(self) -> tuple:
        """(kind code, T, t0, x_open, x_kp, x_e, x_start): the profile as the compiled set-point takes it."""
        return (_KIND_CODE[self.kind], float(self.T), float(self.t0), float(self.x_open), float(self.x_kp),
                float(self.x_e), float(self.x_start))


class ReferenceTrajectory:
    """A precomputed reference: row k holds (x*, v*, a*, j*) at t_k = k*Tr.

    A trajectory made by :meth:`lazy` computes its raw samples and runs its generator only as far
    as it is read, :data:`LAZY_CHUNK_ROWS` rows or more at a time (:meth:`rows_through`): the ECU's
    shift request then costs tens of microseconds instead of the whole shift's samples and rows at
    once (0.6-1.9 ms for the demo's shifts, inside one control sample). The numbers are the same
    either way (every step is elementwise or sequential); :attr:`xvaj` and :attr:`r` make whatever
    is left.
    """

    __slots__ = ("Tr", "n", "t_last", "_t", "_r", "_rows", "_filled", "_generator", "_profile")

    def __init__(self, Tr: float, t: np.ndarray, r: np.ndarray, xvaj: np.ndarray):
        self.Tr, self._t, self._r = Tr, t, r
        self.n, self.t_last = t.size, float(t[-1])  #: rows; t_{n-1} [s]
        self._rows, self._filled, self._generator, self._profile = xvaj, len(xvaj), None, None

    @classmethod
    def lazy(cls, profile: "ShiftProfile", x0: float, Tr: float = TR_DEFAULT) -> "ReferenceTrajectory":
        """The reference of ``profile`` at rate Tr with the generator at rest at ``x0``, made as it is read."""
        n = int(math.ceil(profile.t_end / Tr - 1e-9)) + 1
        vmax, amax, Tj = profile.bounds
        N = jerk_length(Tj, Tr)
        # not filled (np.empty: a request must not touch the whole shift's memory, 0.1-0.5 ms in a
        # sample): a row is read only once made, tests/ecu/test_ecu_logic.py holds the law to that
        trajectory = cls.__new__(cls)
        trajectory.Tr, trajectory._t, trajectory._r = Tr, None, np.empty(n)
        trajectory.n, trajectory.t_last = n, float((n - 1) * Tr)  # = np.arange(n)[-1] * Tr
        trajectory._rows = np.empty((n, 4))
        g, buf = _generator_state(float(x0), N)
        trajectory._filled = 0
        trajectory._profile = (*profile.constants(), float(Tr))  # as _raw_samples takes them
        trajectory._generator = (_check_positive("vmax", vmax), _check_positive("amax", amax), N, float(Tr), g, buf)
        return trajectory

    @property
    def t(self) -> np.ndarray:
        """The instants t_k = k Tr [s]."""
        if self._t is None:
            self._t = np.arange(self.n) * self.Tr
        return self._t

    @property
    def r(self) -> np.ndarray:
        """The raw set-point samples r_k."""
        self.rows_through(len(self._rows) - 1)
        return self._r

    @property
    def xvaj(self) -> np.ndarray:
        """Every row, shape (n, 4)."""
        return self.rows_through(len(self._rows) - 1)

    def rows_through(self, k: int) -> np.ndarray:
        """The rows (shape (n, 4)), made at least through row ``k``; rows past those made are not set."""
        if k >= self._filled and self._generator is not None:
            vmax, amax, N, Tr, g, buf = self._generator
            start, end = self._filled, min(len(self._rows), max(k + 1, self._filled + LAZY_CHUNK_ROWS))
            r = self._r
            _raw_samples(*self._profile, r, start, end)
            _generate_rows(r, vmax, amax, N, Tr, g, buf, self._rows, start, end)
            self._filled = end
            if end == len(self._rows):
                self._generator = None  # every row made
        return self._rows

    def index(self, t: float) -> int:
        """Latest k with t_k <= t (1e-6 Tr slack for float time stamps), clipped to the samples."""
        k = int(math.floor(t / self.Tr + 1e-6))
        return min(max(k, 0), self.n - 1)

    def sample(self, t: float) -> tuple[float, float, float, float]:
        """(x*, v*, a*, j*) at the latest generator instant <= t (exact at multiples of Tr)."""
        k = self.index(t)
        row = self.rows_through(k)[k]
        return float(row[0]), float(row[1]), float(row[2]), float(row[3])

    def evaluate(self, t: float) -> tuple[float, float, float, float]:
        """Continuous-time reference: exact polynomial between instants (j* constant per step)."""
        k = self.index(t)
        x, v, a, j = self.rows_through(k)[k]
        dt = t - k * self.Tr
        if k == self.n - 1:  # beyond the end: hold, at rest if the generator has settled
            dt = 0.0
        return (float(x + v * dt + a * dt * dt / 2 + j * dt**3 / 6), float(v + a * dt + j * dt * dt / 2),
                float(a + j * dt), float(j))


def shift_reference(profile: ShiftProfile, Tr: float = TR_DEFAULT) -> ReferenceTrajectory:
    """Reference of a shift profile at rate Tr, generator initialised at rest at r(0)."""
    t, r = profile.samples(Tr)
    vmax, amax, Tj = profile.bounds
    return ReferenceTrajectory(Tr, t, r, generate_reference(r, vmax, amax, Tj, Tr, x0=float(r[0])))


class ShiftReferenceStream:
    """On-line reference of a shift request started at absolute time `t_start`.

    `advance_to(t)` runs the per-step generator on r_K = profile.r(K*Tr - t_start) for every
    generator instant K*Tr <= t not yet computed, and returns (x*, v*, a*, j*) of the latest
    one. Sampled at t_start + k*Ts (Ts a multiple of Tr), it equals
    `shift_reference(profile).sample(k*Ts)`: the reference does not depend on Ts.
    """

    def __init__(self, profile: ShiftProfile, t_start: float = 0.0, Tr: float = TR_DEFAULT) -> None:
        if not math.isfinite(t_start):
            raise ValueError(f"`t_start` must be finite, got {t_start!r}.")
        self.profile = profile
        self.t_start = float(t_start)
        vmax, amax, Tj = profile.bounds
        self.generator = ReferenceGenerator(vmax, amax, Tj, Tr, x0=profile.r(0.0))
        self._k_next = 0  # next generator index, relative to t_start
        self.last = (profile.r(0.0), 0.0, 0.0, 0.0)

    @property
    def done(self) -> bool:
        """True once the profile's end time t_end has been generated."""
        return self._k_next * self.generator.Tr > self.profile.t_end

    def advance_to(self, t: float) -> tuple[float, float, float, float]:
        """Reference at the latest generator instant <= t (the last value again if t went back)."""
        Tr = self.generator.Tr
        k_last = int(math.floor((t - self.t_start) / Tr + 1e-6))
        step, r = self.generator.step, self.profile.r
        while self._k_next <= k_last:
            self.last = step(r(self._k_next * Tr))
            self._k_next += 1
        return self.last
