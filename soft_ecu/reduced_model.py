"""Reduced-order control model of docs/model.md section 6, for tests and design checks.

    valve (9):    xv = (Kf i - F0)/k   (current-driven, no spool dynamics, no Bernoulli force)
    flow (10):    xv > xvf: q = +Kq Af(xv) sgn(ps - p1) sqrt|ps - p1|
                  xv < xvd: q = -Kq Ad(xv) sgn(p1 - p0) sqrt|p1 - p0|,   else q = 0
    line (7):     steady state, q1 = q2 = q, p1 = p2 + Rl q
    actuator:     x' = v,  m v' = -f_bar(x) - b v + A p2,  p2' = beta/(V0 + A x) (q - A v)

The orifice in series with Rl is solved in closed form (docs/model.md 2.6). No
end stops and no hysteresis: keep test trajectories inside the travel.
State vector y = (x, v, p2).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from clutch_physics.orifice import orifice_series as series_orifice_flow  # the shared closed form (2.6)
from clutch_physics.tables import interp_clamped
from soft_ecu.design_model import DesignModel


class ReducedModel:
    """Section 6 model of the plant, built from a `DesignModel` (the 'perfectly known' plant)."""

    def __init__(self, design: DesignModel, ps: float = 5.0e6, p0: float = 0.0) -> None:
        if not (math.isfinite(ps) and ps > 0):
            raise ValueError(f"`ps` must be positive and finite, got {ps!r}.")
        self.design = design
        self.ps = float(ps)
        self.p0 = float(p0)

    def flow(self, i: float, p2: float) -> tuple[float, float]:
        """(q, p1) for current i and chamber pressure p2, with the steady-state line."""
        d = self.design
        xv = d.spool_for_current(i)
        if xv > d.xvf:
            K = d.Kq * interp_clamped(d.Af_table[0], d.Af_table[1], xv)
            q = series_orifice_flow(K, d.Rl, self.ps - p2)
        elif xv < d.xvd:
            K = d.Kq * interp_clamped(d.Ad_table[0], d.Ad_table[1], xv)
            q = -series_orifice_flow(K, d.Rl, p2 - self.p0)
        else:
            q = 0.0
        return q, p2 + d.Rl * q

    def rhs(self, t: float, y, i: float) -> np.ndarray:
        """dy/dt for y = (x, v, p2) and coil current i."""
        d = self.design
        x, v, p2 = float(y[0]), float(y[1]), float(y[2])
        q, _ = self.flow(i, p2)
        return np.array([v, (-d.f_bar(x) - d.b * v + d.A * p2) / d.m, d.beta / (d.V0 + d.A * x) * (q - d.A * v)])

    def rest_state(self, x: float = 0.0) -> np.ndarray:
        """Equilibrium at x with zero flow: p2 = f_bar(x)/A."""
        return np.array([x, 0.0, self.design.f_bar(x) / self.design.A])


RefFun = Callable[[float], tuple[float, float, float, float]]


def closed_loop_rhs(model: ReducedModel, controller, reference: RefFun) -> Callable[[float, np.ndarray], np.ndarray]:
    """Continuous-time closed loop: the controller is evaluated inside the right-hand side.

    `controller` is a `ClutchController` without computation delay (the law is
    static, so calling it at arbitrary times is legitimate); `reference(t)`
    returns (x*, v*, a*, j*), e.g. `ReferenceTrajectory.evaluate`.
    """
    if getattr(controller, "computation_delay", False):
        raise ValueError("`controller` must not use a computation delay in continuous time.")

    def f(t: float, y: np.ndarray) -> np.ndarray:
        xr, vr, ar, jr = reference(t)
        i = controller.step(float(y[0]), float(y[2]), model.ps, xr, vr, ar, jr)
        return model.rhs(t, y, i)

    return f


def simulate_sampled(model: ReducedModel, controller, reference: RefFun, y0, t_end: float, h: float = 1e-5):
    """Sampled-data loop: controller every `controller.Ts`, ZOH current, RK4 with step h in between.

    Returns (t [n], y [n, 3], i_out [n]) at the plant steps. Ts must be a multiple of h.
    """
    from soft_ecu.controller import check_sampling_time

    n_sub = check_sampling_time(controller.Ts, h)
    n_samples = int(math.ceil(t_end / controller.Ts - 1e-9))
    y = np.array(y0, dtype=float)
    ts, ys, iis = [0.0], [y.copy()], [controller.i_rest]
    for k in range(n_samples):
        t = k * controller.Ts
        xr, vr, ar, jr = reference(t)
        i = controller.step(y[0], y[2], model.ps, xr, vr, ar, jr)
        for s in range(n_sub):
            tt = t + s * h
            k1 = model.rhs(tt, y, i)
            k2 = model.rhs(tt + h / 2, y + h / 2 * k1, i)
            k3 = model.rhs(tt + h / 2, y + h / 2 * k2, i)
            k4 = model.rhs(tt + h, y + h * k3, i)
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            ts.append(tt + h)
            ys.append(y.copy())
            iis.append(i)
    return np.array(ts), np.array(ys), np.array(iis)
