"""The enhanced law (issue 14) as a law of the compiled controller kernel: per-sample function,
its blocks of the packed arrays, its tuning and how it is packed.

Its equations and design choices are in :mod:`soft_ecu.enhanced`. It is registered in
:mod:`soft_ecu.control_kernel` as ``"enhanced"`` (``LAW_ENHANCED``) and runs only through
``control_step``, which calls :func:`enhanced_law` and applies the computation delay, so the ECU
node, ``ClutchController(law="enhanced")`` and the batch closed loop run this one function.

Packed arrays (the common blocks are documented in :mod:`soft_ecu.control_layout`):

``p``: the common block (Ts, Tr, the delay switch, m, A, b, V0, 1/beta, Rl, kx, kp, the valve
inversion's Kq, p0, Delta_min, q_eps, i_max, i_rest, xv_rest, xv_max, k, F0, Kf and its area
tables), then the law's block at ``p[int(p[P_LAW_OFF]) + E_*]``:

    E_CL_FF    Cl in the feed-forward [m^3/Pa] (0: off)     E_KB  flow-force coefficient (0: off)
    E_KI       integral gain [N/(m s)]                       E_Z_MAX  limit of each integrator [N]
    E_PREVIEW  look-ahead tau [s]                            E_WINDOW  averaging window: Ts, or Tr when off [s]
    E_V_BRANCH velocity scale of the branch choice [m/s]     E_HYST  1: hysteresis branch, 0: f_bar
    E_PREDICT  1: predict p2_tilde over the computation delay
    E_P_HOLD   rest dead-band on p2_tilde while the reference rests [Pa] (0: off): entered below
               E_P_HOLD/2, left above E_P_HOLD
    E_OF, E_NF offset and length of the spring tables in ``tab``

``tab``: after the common tables, at E_OF the spring grid xs[NF], f0(xs)[NF], fc(xs)[NF] (both
branches on the union of their breakpoints: exact for piecewise-linear tables). The inversion
uses the common filling/dumping area tables, restricted to (xvf, xv_max] and [0, xvd).

``state``: S_PENDING (common, the delayed output), then S_INT_OPEN, S_INT_CLOSE (integrator
force of the opening / closing branch [N]), S_SATURATED (1 if the last sample saturated:
anti-windup), S_Q_FB_PENDING (feedback flow of the command not yet applied: delay predictor
[m^3/s]), S_HOLD (1 while the rest dead-band holds the valve in its dead zone).

``out``: the common signals (the paper's names and xv_ref), then ``SIGNAL_NAMES`` from O_LAW.

``ref``: the reference rows (x*, v*, a*, j*) at t = i*Tr; the law looks up to tau + window (+ Ts
with the delay) ahead of row k, and past row k_end - 1 extrapolates that row with its constant
jerk (a settled reference holds; a single row is a Taylor preview).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any, Mapping, NamedTuple

import numpy as np
from numba import njit

from clutch_physics.tables import interp_clamped
from soft_ecu import control_layout as L
from soft_ecu.gains import Gains, design_gains

# ---------------------------------------------------------------------------- the law's blocks
(E_CL_FF, E_KB, E_KI, E_Z_MAX, E_PREVIEW, E_WINDOW, E_V_BRANCH, E_HYST, E_PREDICT, E_P_HOLD,
 E_OF, E_NF) = range(12)
N_PARAMS = 12

S_INT_OPEN, S_INT_CLOSE, S_SATURATED, S_Q_FB_PENDING, S_HOLD = range(L.S_LAW, L.S_LAW + 5)
N_STATE = 5

#: the law's own signals, logged after the common ones
SIGNAL_NAMES = ("q_ff", "p2_ff", "branch", "f_spring", "z_int", "f_flow")
O_Q_FF, O_P2_FF, O_BRANCH, O_F_SPRING, O_Z_INT, O_F_FLOW = range(L.O_LAW, L.O_LAW + len(SIGNAL_NAMES))


class EnhancedSample(NamedTuple):
    """Immutable copy of every signal of one sample: the paper controller's, xv_ref, then the extras."""

    x_ref: float
    v_ref: float
    a_ref: float
    j_ref: float
    x_tilde: float
    p2_ref: float
    p2_tilde: float  #: with the computation delay: predicted at the output instant
    xi: float  #: rate of the feed-forward pressure over the window [Pa/s]
    q_ref: float
    p1_est: float
    i_ref: float
    i_out: float
    saturated: bool
    xv_ref: float  #: spool position asked of the valve [m]
    q_ff: float  #: feed-forward flow [m^3/s]
    p2_ff: float  #: feed-forward chamber pressure P*(t_k) [Pa]
    branch: float  #: s = tanh(v*/v_branch): +1 opening branch f0, -1 closing branch fc
    f_spring: float  #: spring force used in p2_ref [N]
    z_int: float  #: integral force in p2_ref [N]
    f_flow: float  #: flow force compensated in the current [N]


# ---------------------------------------------------------------------------- tuning
W1_DIVISOR = 3.0  #: w_x <= w1/3
TS_PRODUCT = 0.4  #: w_x <= 0.4/Ts
W_X_MAX = 250.0  #: [rad/s]


def enhanced_gains(design, Ts: float, *, w_x: float | None = None, kp: float | None = None,
                   kx: float | None = None) -> Gains:
    """The enhanced law's gains: w_x = min(w1/3, 0.4/Ts, 250), kp = 2 w_x, kx of docs/model.md 7.8.

    Keyword arguments override each step (as ``gains.design_gains``).
    """
    if isinstance(Ts, bool) or not isinstance(Ts, (int, float)) or not math.isfinite(Ts) or Ts <= 0:
        raise ValueError(f"`Ts` must be positive and finite, got {Ts!r}.")
    if w_x is None:
        w_x = min(design.w1 / W1_DIVISOR, TS_PRODUCT / Ts, W_X_MAX)
    return design_gains(design, Ts, w_x=w_x, kp=2.0 * w_x if kp is None else kp, kx=kx)


@dataclass(frozen=True)
class EnhancedTuning:
    """Design choices and gains of the enhanced law; each lever can be switched off.

    Attributes:
        gains: position/pressure gains; None: `enhanced_gains(design, Ts)`.
        w_i_ratio, w_i_max: integral corner w_i = min(w_i_ratio w_x, w_i_max) [rad/s],
            ki = w_i kx; 0 switches the integral action off.
        z_max: limit of each integrator [N].
        preview: look-ahead tau of the feed-forward [s].
        v_branch: velocity scale of the smooth hysteresis-branch choice [m/s].
        interval_average: feed-forward averaged over the coming sample interval (else over Tr).
        hysteresis_branch: spring force on the branch of the motion (else the mean f_bar).
        flow_force: flow force in the valve inversion.
        line_compliance: the line's compliance Cl in the feed-forward.
        delay_predictor: with a computation delay, predict the pressure error over it.
        rest_deadband: while the reference is at rest, a pressure error below this [Pa] leaves
            the valve in its dead zone (no filling/dumping chatter on sensor noise); 0: off.

    The valve inversion's Delta_min and q_eps are the controller's (``ControlOptions``), as for
    the paper's law.
    """

    gains: Gains | None = None
    w_i_ratio: float = 0.8
    w_i_max: float = 40.0
    z_max: float = 400.0
    preview: float = 6e-3
    v_branch: float = 1e-3
    interval_average: bool = True
    hysteresis_branch: bool = True
    flow_force: bool = True
    line_compliance: bool = True
    delay_predictor: bool = True
    rest_deadband: float = 50e3

    def __post_init__(self) -> None:
        if self.gains is not None and not isinstance(self.gains, Gains):
            raise ValueError(f"`gains` must be a Gains instance or None, got {type(self.gains).__name__}.")
        for name in NUMBERS:
            val = getattr(self, name)
            strict = name in STRICTLY_POSITIVE
            if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val) \
                    or (val <= 0 if strict else val < 0):
                raise ValueError(f"`{name}` must be a finite number {'>' if strict else '>='} 0, got {val!r}.")
        for name in SWITCHES:
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"`{name}` must be True or False, got {getattr(self, name)!r}.")

    def with_(self, **changes) -> EnhancedTuning:
        """Copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def params(self) -> dict[str, Any]:
        """The law parameters of this tuning (every field but the gains), for ``law_params``."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "gains"}


NUMBERS = ("w_i_ratio", "w_i_max", "z_max", "preview", "v_branch", "rest_deadband")
STRICTLY_POSITIVE = ("v_branch",)
SWITCHES = ("interval_average", "hysteresis_branch", "flow_force", "line_compliance", "delay_predictor")


def tuning_from_params(params: Mapping[str, Any]) -> EnhancedTuning:
    """The tuning of ``law_params`` (an `EnhancedTuning`'s fields but gains; a switch also as 0 or 1).

    Raises:
        ValueError: an unknown name or a bad value (named).
    """
    known = NUMBERS + SWITCHES
    values: dict[str, Any] = {}
    for name, val in params.items():
        if name not in known:
            raise ValueError(f"controller 'enhanced': unknown parameter `{name}`; expected one of {sorted(known)} "
                             "(the gains are w_x, kp, kx)")
        if name in SWITCHES and not isinstance(val, bool):
            if isinstance(val, (int, float)) and val in (0, 1):
                val = bool(val)
            else:
                raise ValueError(f"controller 'enhanced': `{name}` must be true/false or 0/1, got {val!r}")
        values[name] = val
    try:
        return EnhancedTuning(**values)
    except ValueError as exc:
        raise ValueError(f"controller 'enhanced': {exc}") from None


def pack_enhanced(design, gains: Gains, options, tables) -> np.ndarray:
    """The law's parameter block (``Law.pack_law``); adds the spring tables to ``tables``."""
    tuning = tuning_from_params(options.law_params)
    (x0s, y0s), (xcs, ycs) = design.f0_table, design.fc_table
    xs = sorted(set(x0s) | set(xcs))
    e = np.zeros(N_PARAMS)
    e[E_OF] = tables.add(xs, [interp_clamped(x0s, y0s, x) for x in xs], [interp_clamped(xcs, ycs, x) for x in xs])
    e[E_NF] = len(xs)
    e[E_CL_FF] = design.Cl if tuning.line_compliance else 0.0
    e[E_KB] = design.KB if tuning.flow_force else 0.0
    e[E_KI] = min(tuning.w_i_ratio * gains.w_x, tuning.w_i_max) * gains.kx
    e[E_Z_MAX] = tuning.z_max
    e[E_PREVIEW] = tuning.preview
    e[E_WINDOW] = options.Ts if tuning.interval_average else options.Tr
    e[E_V_BRANCH] = tuning.v_branch
    e[E_HYST] = 1.0 if tuning.hysteresis_branch else 0.0
    e[E_PREDICT] = 1.0 if tuning.delay_predictor else 0.0
    e[E_P_HOLD] = tuning.rest_deadband
    return e


# ---------------------------------------------------------------------------- helpers
@njit(cache=True, inline="always")
def _lookup(tab, ox, oy, n, x):
    """Piecewise-linear table tab[oy:oy+n] over the grid tab[ox:ox+n], clamped outside."""
    if x <= tab[ox]:
        return tab[oy]
    if x >= tab[ox + n - 1]:
        return tab[oy + n - 1]
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if tab[ox + mid] <= x:
            lo = mid
        else:
            hi = mid
    x0 = tab[ox + lo]
    return tab[oy + lo] + (tab[oy + lo + 1] - tab[oy + lo]) * (x - x0) / (tab[ox + lo + 1] - x0)


@njit(cache=True, inline="always")
def _inverse(tab, ox, oy, n, a):
    """x with table(x) = a, for a monotonic table (rising or falling) and a inside its range."""
    rising = tab[oy + n - 1] > tab[oy]
    for j in range(n - 1):
        y0, y1 = tab[oy + j], tab[oy + j + 1]
        if (rising and y0 <= a <= y1 and y1 > y0) or (not rising and y1 <= a <= y0 and y0 > y1):
            return tab[ox + j] + (a - y0) * (tab[ox + j + 1] - tab[ox + j]) / (y1 - y0)
    return tab[ox + n - 1] if rising else tab[ox]


def lookahead_s(p: np.ndarray) -> float:
    """How far past its sample's row the law reads the reference [s] (its second window end)."""
    e = p[int(p[L.P_LAW_OFF]):]
    return float(e[E_PREVIEW] + (p[L.P_TS] if p[L.P_DELAY] != 0.0 else 0.0) + e[E_WINDOW])


@njit(cache=True, inline="always")
def _reference_ahead(ref, k, k_end, ahead, Tr):
    """(x*, v*, a*) at t_k + ahead: the row at or before, advanced exactly with its constant jerk.

    Beyond row k_end - 1 that row is extrapolated the same way (a settled reference holds). The
    time from the row is counted from row k, so the result does not depend on where the rows of
    this shift start in ``ref``.
    """
    kk = k + int(math.floor(ahead / Tr + 1e-9))
    if kk > k_end - 1:
        kk = k_end - 1
    if kk < k:
        kk = k
    dt = ahead - (kk - k) * Tr
    x, v, a, j = ref[kk, L.R_X], ref[kk, L.R_V], ref[kk, L.R_A], ref[kk, L.R_J]
    return (x + v * dt + a * dt * dt / 2.0 + j * dt * dt * dt / 6.0, v + a * dt + j * dt * dt / 2.0, a + j * dt)


@njit(cache=True, inline="always")
def _spring(e, tab, x, s):
    """Spring force on the branch s in [-1, 1]: (1 + s)/2 f0(x) + (1 - s)/2 fc(x)."""
    of, nf = int(e[E_OF]), int(e[E_NF])
    f0 = _lookup(tab, of, of + nf, nf, x)
    fc = _lookup(tab, of, of + 2 * nf, nf, x)
    return 0.5 * (1.0 + s) * f0 + 0.5 * (1.0 - s) * fc


@njit(cache=True, inline="always")
def _branch(e, v):
    """Smooth direction of motion tanh(v/v_branch), scaled by the hysteresis switch (0: f_bar)."""
    return e[E_HYST] * math.tanh(v / e[E_V_BRANCH])


@njit(cache=True, inline="always")
def _pressure_ff(p, e, tab, x, v, a):
    """Chamber pressure that moves the piston along (x*, v*, a*) on its hysteresis branch [Pa]."""
    return (_spring(e, tab, x, _branch(e, v)) + p[L.P_B] * v + p[L.P_M] * a) / p[L.P_A]


# ---------------------------------------------------------------------------- the law
@njit(cache=True)
def enhanced_law(ref, k, k_end, x_m, p2_m, ps_m, p, tab, state, out):  # pragma: no cover - compiled
    """One sample of the enhanced law; returns i_ref [A] (the kernel applies the delay). See soft_ecu.enhanced."""
    o = int(p[L.P_LAW_OFF])
    e = p[o:o + N_PARAMS]
    Ts, Tr, A, m, b = p[L.P_TS], p[L.P_TR], p[L.P_A], p[L.P_M], p[L.P_B]
    V0, inv_beta = p[L.P_V0], p[L.P_INV_BETA]
    delayed = p[L.P_DELAY] != 0.0
    xr, vr, ar, jr = ref[k, L.R_X], ref[k, L.R_V], ref[k, L.R_A], ref[k, L.R_J]

    # 1 feed-forward flow: the oil volume the reference needs over the window the command acts on
    lead = e[E_PREVIEW] + (Ts if delayed else 0.0)
    win = e[E_WINDOW]
    x1, v1, a1 = _reference_ahead(ref, k, k_end, lead, Tr)
    x2, v2, a2 = _reference_ahead(ref, k, k_end, lead + win, Tr)
    P1 = _pressure_ff(p, e, tab, x1, v1, a1)
    P2 = _pressure_ff(p, e, tab, x2, v2, a2)
    c_ff = (V0 + A * 0.5 * (x1 + x2)) * inv_beta + e[E_CL_FF]
    xi = (P2 - P1) / win
    q_ff = A * (x2 - x1) / win + c_ff * xi

    # 2 position loop: hysteresis branch of the reference's direction, integral action while it moves
    s = _branch(e, vr)
    f_s = _spring(e, tab, x_m, s)
    x_tilde = x_m - xr
    # one integrator per hysteresis branch, each learning only while the reference moves its way
    if abs(vr) > e[E_V_BRANCH] and state[S_SATURATED] < 0.5:  # anti-windup: frozen after a saturated sample
        dz = -e[E_KI] * x_tilde * Ts
        z_max = e[E_Z_MAX]
        zo = state[S_INT_OPEN] + 0.5 * (1.0 + s) * dz
        zc = state[S_INT_CLOSE] + 0.5 * (1.0 - s) * dz
        state[S_INT_OPEN] = z_max if zo > z_max else (-z_max if zo < -z_max else zo)
        state[S_INT_CLOSE] = z_max if zc > z_max else (-z_max if zc < -z_max else zc)
    z = 0.5 * (1.0 + s) * state[S_INT_OPEN] + 0.5 * (1.0 - s) * state[S_INT_CLOSE]
    p2_ref = (f_s + b * vr + m * ar - p[L.P_KX] * x_tilde + z) / A
    p2_tilde = p2_m - p2_ref

    # 3 pressure loop: chamber compliance only (the line's would destabilise the loop)
    c = (V0 + A * x_m) * inv_beta
    if delayed:  # predict the error at the output instant: the pending command's feedback acts first
        p2_tilde += state[S_Q_FB_PENDING] * Ts / c * e[E_PREDICT]
    q_fb = -p[L.P_KP] * c * p2_tilde
    state[S_Q_FB_PENDING] = q_fb
    q_ref = q_ff + q_fb
    # rest dead-band with hysteresis: while the reference rests, a small pressure error leaves the
    # valve in its dead zone (enter below E_P_HOLD/2, leave above E_P_HOLD), no chatter on noise
    hold = False
    if abs(q_ff) <= p[L.P_Q_EPS] and abs(vr) <= e[E_V_BRANCH]:
        hold = abs(p2_tilde) <= e[E_P_HOLD] * (1.0 if state[S_HOLD] > 0.5 else 0.5)
    state[S_HOLD] = 1.0 if hold else 0.0
    if hold:
        q_ref = 0.0

    # 4 valve inversion with the spool's force balance, at the pressure expected over the window
    p2_ff = _pressure_ff(p, e, tab, xr, vr, ar)
    p1_est = p2_m + 0.5 * (P1 + P2) - p2_ff + p[L.P_RL] * q_ref
    Kq, KB, dmin = p[L.P_KQ], e[E_KB], p[L.P_DELTA_MIN]
    saturated = False
    f_flow = 0.0
    if q_ref > p[L.P_Q_EPS]:
        delta = ps_m - p1_est
        if delta < dmin:
            delta = dmin
        area = q_ref / (Kq * math.sqrt(delta))
        oa, n = int(p[L.P_AF_OFF]), int(p[L.P_AF_N])
        if area >= tab[oa + 2 * n - 1]:
            xv, saturated, i_ref = p[L.P_XV_MAX], True, p[L.P_I_MAX]
        else:
            xv = tab[oa] if area <= tab[oa + n] else _inverse(tab, oa, oa + n, n, area)
            f_flow = KB * area * delta  # the jet pulls the spool closed: add it to the magnet's force
            i_ref = (p[L.P_K] * xv + p[L.P_F0] + f_flow) / p[L.P_KF]
    elif q_ref < -p[L.P_Q_EPS]:
        delta = p1_est - p[L.P_P0]
        if delta < dmin:
            delta = dmin
        area = -q_ref / (Kq * math.sqrt(delta))
        oa, n = int(p[L.P_AD_OFF]), int(p[L.P_AD_N])
        if area >= tab[oa + n]:
            xv, saturated, i_ref = 0.0, True, 0.0
        else:
            xv = tab[oa + n - 1] if area <= tab[oa + 2 * n - 1] else _inverse(tab, oa, oa + n, n, area)
            f_flow = -KB * area * delta
            i_ref = (p[L.P_K] * xv + p[L.P_F0] + f_flow) / p[L.P_KF]
    else:
        xv, i_ref = p[L.P_XV_REST], p[L.P_I_REST]
    if i_ref < 0.0:
        i_ref, saturated = 0.0, True
    elif i_ref > p[L.P_I_MAX]:
        i_ref, saturated = p[L.P_I_MAX], True
    state[S_SATURATED] = 1.0 if saturated else 0.0

    out[L.O_X_REF], out[L.O_V_REF], out[L.O_A_REF], out[L.O_J_REF] = xr, vr, ar, jr
    out[L.O_X_TILDE], out[L.O_P2_REF], out[L.O_P2_TILDE], out[L.O_XI] = x_tilde, p2_ref, p2_tilde, xi
    out[L.O_Q_REF], out[L.O_P1_EST] = q_ref, p1_est
    out[L.O_SAT] = 1.0 if saturated else 0.0
    out[L.O_XV_REF] = xv
    out[O_Q_FF], out[O_P2_FF], out[O_BRANCH], out[O_F_SPRING] = q_ff, p2_ff, s, f_s
    out[O_Z_INT], out[O_F_FLOW] = z, f_flow
    return i_ref
