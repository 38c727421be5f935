"""Reference solution of the full plant model by scipy's solve_ivp (validation only).

The same model as the fixed-step kernel, but continuous: the line is the
continuous (Ap, Bp, Cp, Dp) and the valve-line algebraic loop is solved by the
closed form of docs/model.md 2.6 with R = Rc. The hybrid parts are handled by
terminal events and restarts:

* ZOH instants of the current profile: integration is split at every change.
* Piston stick/slip (Karnopp rule, docs/model.md 2.7) and end stops: mode ``pm``.
* Spool end stops: mode ``sm``.
* Valve region changes (xv crossing xvd, xvf) and current-driver saturation
  (u crossing +-Vmax, where the anti-windup switches the integrator): restarts
  at the kinks/jumps of the right-hand side, tracked by directional events.

State y = [i, zI, xv, vv, pi_1..pi_n, eta_1..eta_n, p2, x, v].
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np
from numba import njit
from scipy.integrate import solve_ivp

from plant_emulator import kernel as K
from plant_emulator.config import PlantConfig
from plant_emulator.pipeline import modal_line, rest_modes

#: Event thresholds that keep a freshly started slip/free phase from re-triggering
#: its own terminal event at the restart instant.
V_EPS = 1e-9     # [m/s]
XV_EPS = 1e-12   # [m]


class RefResult(NamedTuple):
    """Reference trajectory sampled at ``t`` (columns as ``plant.Truth`` without mode)."""

    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    p1: np.ndarray
    p2: np.ndarray
    xv: np.ndarray
    vv: np.ndarray
    q1: np.ndarray
    q2: np.ndarray
    i: np.ndarray
    n_events: int
    nfev: int


@njit(cache=True)
def _valve(y, p, tab, Rc, nz):
    """Returns (p1, q1, q2_modal_part_plus_feedthrough) for the continuous model."""
    n = nz // 2
    xv = y[2]
    p2 = y[4 + nz]
    d = p[K.P_D]
    P_hat = d * p2
    q2 = 0.0
    for j in range(n):
        P_hat += y[4 + j]
        q2 += (1.0 if j % 2 == 0 else -1.0) * y[4 + n + j]
    CdK = p[K.P_CDK]
    if xv > p[K.P_XVF]:
        q1 = K.orifice_series(CdK * K.interp(tab, int(p[K.P_AF_OFF]), int(p[K.P_AF_N]), xv),
                              Rc, p[K.P_PS] - P_hat)
    elif xv < p[K.P_XVD]:
        q1 = -K.orifice_series(CdK * K.interp(tab, int(p[K.P_AD_OFF]), int(p[K.P_AD_N]), xv),
                               Rc, P_hat - p[K.P_P0])
    else:
        q1 = 0.0
    return P_hat + Rc * q1, q1, q2 + d * q1


@njit(cache=True)
def _spool_force(y, i, p1, p, tab):
    """Net spool force without damping: -F0 - k xv + Kf i + FB."""
    xv = y[2]
    if xv > p[K.P_XVF]:
        FB = -p[K.P_KB] * K.interp(tab, int(p[K.P_AF_OFF]), int(p[K.P_AF_N]), xv) * abs(p[K.P_PS] - p1)
    elif xv < p[K.P_XVD]:
        FB = p[K.P_KB] * K.interp(tab, int(p[K.P_AD_OFF]), int(p[K.P_AD_N]), xv) * abs(p1 - p[K.P_P0])
    else:
        FB = 0.0
    return -p[K.P_F0] - p[K.P_K] * xv + p[K.P_KF] * i + FB


@njit(cache=True)
def _rhs(y, istar, pm, sm, p, tab, Ap, Rc, nz):
    dy = np.zeros_like(y)
    i = y[0]
    zI = y[1]
    e = istar - i
    u = p[K.P_KPI] * e + zI
    Vmax = p[K.P_VMAX]
    V = min(max(u, -Vmax), Vmax)
    if abs(u) < Vmax or u * e < 0.0:
        dy[1] = p[K.P_KII] * e
    dy[0] = (V - p[K.P_R] * i) / p[K.P_L]
    p1, q1, q2 = _valve(y, p, tab, Rc, nz)
    if sm == 0:
        dy[2] = y[3]
        dy[3] = (_spool_force(y, i, p1, p, tab) - p[K.P_BV] * y[3]) / p[K.P_MV]
    n = nz // 2
    p2 = y[4 + nz]
    for r in range(nz):
        acc = 0.0
        for c in range(nz):
            acc += Ap[r, c] * y[4 + c]
        dy[4 + r] = acc
    cl2 = -Ap[0, n] / (np.pi / 4.0)         # 2/Cl from Ap(1, n+1) = -2*kappa_1/Cl
    il2 = Ap[n, 0] / (np.pi / 4.0)          # 2/Il from Ap(n+1, 1) = +2*kappa_1/Il
    for j in range(n):
        dy[4 + j] += cl2 * q1
        dy[4 + n + j] -= (1.0 if j % 2 == 0 else -1.0) * il2 * p2
    A = p[K.P_A]
    x = y[5 + nz]
    v = y[6 + nz]
    dy[4 + nz] = p[K.P_BETA] * (q2 - A * v) / (p[K.P_V0] + A * x)
    if pm != 0:
        if pm > 0:
            f = K.interp(tab, int(p[K.P_F0_OFF]), int(p[K.P_F0_N]), x)
        else:
            f = K.interp(tab, int(p[K.P_FC_OFF]), int(p[K.P_FC_N]), x)
        dy[5 + nz] = v
        dy[6 + nz] = (A * p2 - f - p[K.P_B] * v) / p[K.P_M]
    return dy


class _Model:
    """Packed arrays and the mode bookkeeping of one reference run."""

    def __init__(self, cfg: PlantConfig):
        self.cfg = cfg
        packed = K.pack(cfg)
        self.p, self.tab = packed.p, packed.tab
        self.Ap = modal_line(cfg).Ap
        self.Rc = cfg.Rc
        self.nz = 2 * cfg.n_modes
        self.iy_p2, self.iy_x, self.iy_v = 4 + self.nz, 5 + self.nz, 6 + self.nz

    def rest(self) -> np.ndarray:
        cfg = self.cfg
        y = np.zeros(7 + self.nz)
        y[0] = cfg.i_rest
        y[1] = cfg.r_coil * cfg.i_rest
        y[2] = cfg.xv_rest
        y[4:4 + self.nz] = rest_modes(cfg, cfg.p2_rest)
        y[self.iy_p2] = cfg.p2_rest
        return y

    def f0(self, x: float) -> float:
        return float(np.interp(x, *self.cfg.f0_table))

    def fc(self, x: float) -> float:
        return float(np.interp(x, *self.cfg.fc_table))

    def classify_piston(self, y: np.ndarray) -> int:
        v, x = y[self.iy_v], y[self.iy_x]
        if v > 0:
            return 1
        if v < 0:
            return -1
        fh = self.cfg.A * y[self.iy_p2]
        if fh > self.f0(x) and x < self.cfg.x_max:
            return 1
        if fh < self.fc(x) and x > 0:
            return -1
        return 0

    def u_of(self, y: np.ndarray, istar: float) -> float:
        return self.cfg.Kpi * (istar - y[0]) + y[1]

    def events(self, istar: float, pm: int, sm: int, region: int, sat: int) -> list:
        """Terminal directional events active in the given modes, each tagged with a name."""
        cfg, iv, ix, ip2 = self.cfg, self.iy_v, self.iy_x, self.iy_p2
        A = cfg.A
        evs = []

        def add(name, fun, direction):
            fun.terminal, fun.direction, fun.tag = True, direction, name
            evs.append(fun)

        if pm > 0:
            add("v0", lambda t, y: y[iv] + V_EPS, -1.0)
            add("xmax", lambda t, y: y[ix] - cfg.x_max, 1.0)
        elif pm < 0:
            add("v0", lambda t, y: y[iv] - V_EPS, 1.0)
            add("x0", lambda t, y: y[ix], -1.0)
        else:
            if self._stuck_x < cfg.x_max:
                add("break_fwd", lambda t, y: A * y[ip2] - self.f0(self._stuck_x), 1.0)
            if self._stuck_x > 0:
                add("break_back", lambda t, y: A * y[ip2] - self.fc(self._stuck_x), -1.0)
        p, tab, Rc, nz = self.p, self.tab, self.Rc, self.nz
        if sm == 0:
            add("xv_low", lambda t, y: y[2] + XV_EPS, -1.0)
            add("xv_high", lambda t, y: y[2] - cfg.xv_max - XV_EPS, 1.0)
            if region >= 0:
                add("region_f", lambda t, y: y[2] - cfg.xvf, -1.0 if region > 0 else 1.0)
            if region <= 0:
                add("region_d", lambda t, y: y[2] - cfg.xvd, 1.0 if region < 0 else -1.0)
        elif sm < 0:
            add("xv_release", lambda t, y: _spool_force(y, y[0], _valve(y, p, tab, Rc, nz)[0], p, tab), 1.0)
        else:
            add("xv_release", lambda t, y: _spool_force(y, y[0], _valve(y, p, tab, Rc, nz)[0], p, tab), -1.0)
        if sat >= 0:
            add("sat_hi", lambda t, y: self.u_of(y, istar) - cfg.Vmax, -1.0 if sat > 0 else 1.0)
        if sat <= 0:
            add("sat_lo", lambda t, y: self.u_of(y, istar) + cfg.Vmax, 1.0 if sat < 0 else -1.0)
        return evs

    def transition(self, tag: str, y: np.ndarray, modes: list[int]) -> None:
        """Apply the state reset and mode change of event ``tag`` in place."""
        cfg, iv, ix = self.cfg, self.iy_v, self.iy_x
        if tag == "v0":
            y[iv] = 0.0
            modes[0] = self.classify_piston(y)
        elif tag in ("x0", "xmax"):
            y[ix] = 0.0 if tag == "x0" else cfg.x_max
            y[iv] = 0.0
            modes[0] = 0
        elif tag == "break_fwd":
            modes[0] = 1
        elif tag == "break_back":
            modes[0] = -1
        elif tag in ("xv_low", "xv_high"):
            y[2] = 0.0 if tag == "xv_low" else cfg.xv_max
            y[3] = 0.0
            modes[1] = -1 if tag == "xv_low" else 1
        elif tag == "xv_release":
            modes[1] = 0
        elif tag == "region_f":
            modes[2] = 0 if modes[2] > 0 else 1
        elif tag == "region_d":
            modes[2] = 0 if modes[2] < 0 else -1
        elif tag == "sat_hi":
            modes[3] = 0 if modes[3] > 0 else 1
        elif tag == "sat_lo":
            modes[3] = 0 if modes[3] < 0 else -1
        if modes[0] == 0:
            self._stuck_x = y[ix]

    def initial_modes(self, y: np.ndarray, istar: float) -> list[int]:
        cfg = self.cfg
        pm = self.classify_piston(y)
        sm = -1 if y[2] <= 0 else (1 if y[2] >= cfg.xv_max else 0)
        region = 1 if y[2] > cfg.xvf else (-1 if y[2] < cfg.xvd else 0)
        u = self.u_of(y, istar)
        sat = 1 if u >= cfg.Vmax else (-1 if u <= -cfg.Vmax else 0)
        self._stuck_x = y[self.iy_x]
        return [pm, sm, region, sat]


def simulate_reference(cfg: PlantConfig, switch_times: Sequence[float], currents: Sequence[float],
                       t_end: float, t_eval: np.ndarray, method: str = "Radau",
                       rtol: float = 1e-9, atol_scale: float = 1e-9, max_events: int = 100000) -> RefResult:
    """Integrate the plant from rest with a piecewise-constant current demand.

    Args:
        cfg: plant parameters.
        switch_times: increasing instants [s], the first one 0; ``currents[k]`` is held on
            [switch_times[k], switch_times[k+1]).
        currents: current demands [A].
        t_end: final time [s].
        t_eval: output instants in [0, t_end], increasing.
        method: "Radau" or "LSODA" (or "BDF").
        rtol: relative tolerance.
        atol_scale: absolute tolerance as a fraction of each state's typical magnitude.
        max_events: safety limit on the number of hybrid restarts.
    """
    if len(switch_times) != len(currents) or switch_times[0] != 0.0:
        raise ValueError("switch_times: expected the same length as currents, starting at 0.0")
    mdl = _Model(cfg)
    y = mdl.rest()
    scale = np.concatenate([[1.0, 10.0, 1e-3, 0.1], np.full(cfg.n_modes, 1e6),
                            np.full(cfg.n_modes, 1e-4), [1e6, 1e-2, 0.1]])
    atol = atol_scale * scale
    t_eval = np.asarray(t_eval, float)
    ys = np.empty((t_eval.size, y.size))
    k_out = 0
    n_events = nfev = 0
    bounds = list(switch_times[1:]) + [t_end]
    t = 0.0
    for istar, t_stop in zip(currents, bounds):
        t_stop = min(t_stop, t_end)
        modes = mdl.initial_modes(y, istar)
        while t < t_stop:
            evs = mdl.events(istar, *modes)
            sel = t_eval[k_out:]
            sel = sel[sel <= t_stop]
            n_user = sel.size
            if n_user == 0 or sel[-1] != t_stop:
                sel = np.append(sel, t_stop)  # always get the state at the segment end
            sol = solve_ivp(lambda tt, yy, pm=modes[0], sm=modes[1]: _rhs(yy, istar, pm, sm, mdl.p, mdl.tab,
                                                                           mdl.Ap, mdl.Rc, mdl.nz),
                            (t, t_stop), y, method=method, rtol=rtol, atol=atol, t_eval=sel,
                            events=evs, dense_output=False)
            if sol.status < 0:
                raise RuntimeError(f"solve_ivp failed at t = {t!r}: {sol.message}")
            nfev += sol.nfev
            nt = min(len(sol.t), n_user)  # sol.t is an empty list when no t_eval point was reached
            if nt:
                ys[k_out:k_out + nt] = sol.y.T[:nt]
            k_out += nt
            if sol.status == 1:
                fired = [j for j, te in enumerate(sol.t_events) if te.size]
                j = fired[0]
                t = float(sol.t_events[j][0])
                y = sol.y_events[j][0].copy()
                mdl.transition(evs[j].tag, y, modes)
                n_events += 1
                if n_events > max_events:
                    raise RuntimeError(f"reference: more than {max_events} hybrid events by t = {t!r}")
            else:
                t = t_stop
                y = sol.y[:, -1].copy()
        if t >= t_end:
            break
    return _result(mdl, t_eval[:k_out], ys[:k_out], n_events, nfev)


def _result(mdl: _Model, t: np.ndarray, ys: np.ndarray, n_events: int, nfev: int) -> RefResult:
    p1 = np.empty(t.size)
    q1 = np.empty(t.size)
    q2 = np.empty(t.size)
    for k in range(t.size):
        p1[k], q1[k], q2[k] = _valve(ys[k], mdl.p, mdl.tab, mdl.Rc, mdl.nz)
    return RefResult(t, ys[:, mdl.iy_x], ys[:, mdl.iy_v], p1, ys[:, mdl.iy_p2], ys[:, 2], ys[:, 3],
                     q1, q2, ys[:, 0], n_events, nfev)
