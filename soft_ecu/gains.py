"""Controller gains (docs/model.md 7.8) and the linear error model of 7.6.

Gain rule [E]:

    w_x = min(w1/7, 1/(2 Ts), 250 rad/s)
    kp  = 2 w_x
    kx  = w_x (k_h0 + b kp)/kp,   k_h0 = beta A^2/V0

Every term can be overridden (`w_x=`, `kp=`, `kx=`), and `Gains` can also be
built directly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from soft_ecu.design_model import DesignModel

W_X_MAX = 250.0  #: absolute bandwidth cap [rad/s] (1.6 x the slow spool pole)
W1_DIVISOR = 7.0  #: w_x <= w1/7
KP_RATIO = 2.0  #: kp = 2 w_x


def _check_finite_positive(name: str, val: float) -> float:
    if isinstance(val, bool) or not isinstance(val, (int, float, np.floating)) or not math.isfinite(val) or val <= 0:
        raise ValueError(f"`{name}` must be positive and finite, got {val!r}.")
    return float(val)


@dataclass(frozen=True)
class Gains:
    """Position and pressure loop gains."""

    kx: float  #: position feedback gain [N/m]
    kp: float  #: pressure feedback gain [1/s]
    w_x: float  #: target position-error bandwidth [rad/s] (informative)

    def __post_init__(self) -> None:
        for name in ("kx", "kp", "w_x"):
            object.__setattr__(self, name, _check_finite_positive(name, getattr(self, name)))


def design_gains(design: DesignModel, Ts: float, *, w_x: float | None = None, kp: float | None = None,
                 kx: float | None = None, w_max: float = W_X_MAX, w1_divisor: float = W1_DIVISOR,
                 kp_ratio: float = KP_RATIO, exact_root: bool = False) -> Gains:
    """Gains of 7.8 for `design` at sampling time `Ts`; keyword arguments override each step.

    Args:
        design: the ECU's model (uses w1, beta, A, V0, b).
        Ts: controller period [s].
        w_x: imposed bandwidth instead of min(w1/w1_divisor, 1/(2 Ts), w_max).
        kp: imposed pressure gain instead of kp_ratio*w_x.
        kx: imposed position gain instead of w_x (k_h0 + b kp)/kp.
        exact_root: place the slowest root of 7.6 (x = 0, df_bar/dx = 0) exactly at -w_x:
            kx = w_x (k_h0 + b kp - (m kp + b) w_x + m w_x^2)/kp. The default rule of 7.8 is
            its low-frequency approximation; it makes the slowest root faster than -w_x by
            6% at w_x = 50 rad/s and by 35% at w_x = 250 rad/s.
    """
    Ts = _check_finite_positive("Ts", Ts)
    if w_x is None:
        w_x = min(design.w1 / _check_finite_positive("w1_divisor", w1_divisor), 1.0 / (2.0 * Ts),
                  _check_finite_positive("w_max", w_max))
    w_x = _check_finite_positive("w_x", w_x)
    kp = kp_ratio * w_x if kp is None else kp
    kp = _check_finite_positive("kp", kp)
    if kx is None:
        kx = w_x * (design.k_h0 + design.b * kp) / kp
        if exact_root:
            kx -= w_x * w_x * (design.m * kp + design.b - design.m * w_x) / kp
    return Gains(kx=kx, kp=kp, w_x=w_x)


def characteristic_polynomial(design: DesignModel, gains: Gains, x: float = 0.0,
                              dfb: float | None = None) -> np.ndarray:
    """Coefficients (highest first) of m s^3 + (m kp + b) s^2 + (b kp + k_h + dfb) s + kx kp (7.6).

    `dfb` defaults to df_bar/dx(x) of the design model; pass 0 for the [V] check.
    """
    m, b = design.m, design.b
    if dfb is None:
        dfb = design.df_bar(x)
    return np.array([m, m * gains.kp + b, b * gains.kp + design.k_h(x) + dfb, gains.kx * gains.kp])


def closed_loop_roots(design: DesignModel, gains: Gains, x: float = 0.0, dfb: float | None = None) -> np.ndarray:
    """Roots of the 7.6 polynomial, sorted by real part (dominant, i.e. slowest, last)."""
    roots = np.roots(characteristic_polynomial(design, gains, x, dfb))
    return roots[np.argsort(-np.abs(roots.real))]
