"""Fixed-step plant kernel (docs/model.md 5.2), compiled with numba.

``advance_kernel`` is a pure function of flat float64 arrays, in the style of
scipy's ``rk_step``: it takes the state vector, the held current demand, the
packed parameters and precomputed line matrices/tables, advances ``n_steps``
steps of size h in place and writes the truth at the end of the call.

State vector layout (``S_*`` indices): i, zI, xv, vv, p2, x, v, mode, then the
algebraic memory p1, q1, q2 of the last step (p1 feeds the next Bernoulli
force), then the 2n modal line states. ``mode`` is +1 slip forward, -1 slip
backward, 0 stick (including resting on an end stop).

The faults of docs/faults.md live in a block at the end of ``p`` (``P_F_*``): the kernel reads
them once per call, every fault branch of the loop is behind the one flag ``P_F_ON``, and with
that flag 0 the loop computes exactly what it computes without the block.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from clutch_physics.orifice import orifice_series
from clutch_physics.tables import interp, interp_hint
from plant_emulator.config import PlantConfig
from plant_emulator.pipeline import DiscreteLine, discretise, rest_modes

__all__ = ["advance_kernel", "pack", "rest_state", "truth_of_state", "interp", "interp_hint", "orifice_series"]

# state indices
S_I, S_ZI, S_XV, S_VV, S_P2, S_X, S_V, S_MODE, S_P1, S_Q1, S_Q2, S_Z = range(12)

# parameter indices
(P_M, P_A, P_B, P_V0, P_BETA, P_MV, P_F0, P_K, P_KF, P_BV, P_R, P_L, P_KPI, P_KII,
 P_VMAX, P_KB, P_CDK, P_PS, P_P0, P_XVD, P_XVF, P_XVMAX, P_XMAX, P_H, P_D, P_REFF,
 P_NZ, P_AF_OFF, P_AF_N, P_AD_OFF, P_AD_N, P_F0_OFF, P_F0_N, P_FC_OFF, P_FC_N) = range(35)
N_PARAMS_NOMINAL = 35

# fault block of ``p`` (docs/faults.md; written by ``Plant.inject``/``clear``, all 0 = no fault).
# P_F_ON gates every fault branch of the loop; P_F_PS_K and P_F_PL are fault states the kernel
# updates in place (steps since a supply ramp began, pressure trapped by a blocked line).
(P_F_ON, P_F_PS_RAMP, P_F_PS_START, P_F_PS_RATE, P_F_PS_FLOOR, P_F_PS_K, P_F_COIL_OPEN, P_F_ILIM,
 P_F_JAM, P_F_XV_JAM, P_F_LEAK, P_F_BLOCK, P_F_VB, P_F_PL) = range(N_PARAMS_NOMINAL, N_PARAMS_NOMINAL + 14)
N_PARAMS = N_PARAMS_NOMINAL + 14

# truth output indices
O_X, O_V, O_P1, O_P2, O_XV, O_VV, O_Q1, O_Q2, O_I, O_MODE = range(10)
N_OUT = 10

# accumulator indices: int q1 dt, int q2 dt, int A*v dt (all in the kernel's own discretisation),
# int q_leak dt (the chamber leak of a CHAMBER_LEAK fault)
A_Q1, A_Q2, A_AV, A_QL = range(4)
N_ACC = 4


class Packed:
    """Flat arrays handed to the kernel (built once per configuration)."""

    __slots__ = ("p", "lin", "tab", "line", "n_state")

    def __init__(self, p: np.ndarray, lin: np.ndarray, tab: np.ndarray, line: DiscreteLine):
        self.p, self.lin, self.tab, self.line = p, lin, tab, line
        self.n_state = S_Z + 2 * lin.shape[0]


# columns of the per-mode line table ``lin`` (one row per mode)
L_FPP, L_FPE, L_FEP, L_FEE, L_GPP, L_GPQ, L_GEP, L_GEQ, L_SIG = range(9)
N_LIN = 9


def pack(cfg: PlantConfig, h: float | None = None) -> Packed:
    """Convert a configuration into the kernel's flat arrays.

    ``lin`` has one row per line mode i: the 2x2 block of Phi acting on
    (pi_i, eta_i), the 2x2 block of Gamma (columns p2, q1) and sigma_i. The line
    is block diagonal (``pipeline.discretise``), so this is the whole of Phi/Gamma.
    ``tab`` concatenates the x and y columns of the Af, Ad, f0, fc tables;
    offsets and lengths are in ``p``.
    """
    h = cfg.h if h is None else h
    line = discretise(cfg, h)
    n = cfg.n_modes
    lin = line_table(line)
    parts, offsets = [], []
    off = 0
    for xs, ys in (cfg.Af_table, cfg.Ad_table, cfg.f0_table, cfg.fc_table):
        offsets.append((off, len(xs)))
        parts += [np.asarray(xs, float), np.asarray(ys, float)]
        off += 2 * len(xs)
    tab = np.concatenate(parts)
    p = np.zeros(N_PARAMS)
    p[[P_M, P_A, P_B, P_V0, P_BETA, P_MV, P_F0, P_K, P_KF, P_BV, P_R, P_L]] = (
        cfg.m, cfg.A, cfg.b, cfg.V0, cfg.beta, cfg.mv, cfg.F0, cfg.k, cfg.Kf, cfg.bv,
        cfg.r_coil, cfg.L)
    p[[P_KPI, P_KII, P_VMAX, P_KB, P_CDK, P_PS, P_P0]] = (
        cfg.Kpi, cfg.Kii, cfg.Vmax, cfg.KB, cfg.Cd * np.sqrt(2.0 / cfg.rho0), cfg.ps, cfg.p0)
    p[[P_XVD, P_XVF, P_XVMAX, P_XMAX, P_H, P_D, P_REFF, P_NZ]] = (
        cfg.xvd, cfg.xvf, cfg.xv_max, cfg.x_max, h, cfg.d_ff, line.R_eff, 2 * n)
    for j, (o, k) in enumerate(offsets):
        p[P_AF_OFF + 2 * j] = o
        p[P_AF_N + 2 * j] = k
    return Packed(p, lin, tab, line)


def line_table(line: DiscreteLine) -> np.ndarray:
    """The per-mode table ``lin`` of a discretised line (layout ``L_*``, see ``pack``)."""
    n = line.Phi.shape[0] // 2
    lin = np.zeros((n, N_LIN))
    for i in range(n):
        a, e = i, n + i
        lin[i, :4] = line.Phi[a, a], line.Phi[a, e], line.Phi[e, a], line.Phi[e, e]
        lin[i, 4:8] = line.Gamma[a, 0], line.Gamma[a, 1], line.Gamma[e, 0], line.Gamma[e, 1]
        lin[i, L_SIG] = line.s_row[e]
    return lin


def rest_state(cfg: PlantConfig, n_state: int) -> np.ndarray:
    """Rest equilibrium of docs/model.md 2.8 as a kernel state vector."""
    st = np.zeros(n_state)
    p2 = cfg.p2_rest
    st[S_P2] = p2
    st[S_P1] = p2
    st[S_XV] = cfg.xv_rest
    st[S_I] = cfg.i_rest
    st[S_ZI] = cfg.r_coil * cfg.i_rest
    st[S_Z:] = rest_modes(cfg, p2)
    return st


def truth_of_state(state: np.ndarray, out: np.ndarray) -> None:
    """Write the truth vector (``O_*`` layout) of a kernel state into ``out``."""
    out[:] = (state[S_X], state[S_V], state[S_P1], state[S_P2], state[S_XV], state[S_VV],
              state[S_Q1], state[S_Q2], state[S_I], state[S_MODE])


@njit(cache=True, error_model="numpy", fastmath={"contract", "arcp"})
def advance_kernel(state, i_star, n_steps, driver_on, p, lin, tab, out, acc):
    """Advance the plant ``n_steps`` fixed steps holding the current demand ``i_star``.

    Args:
        state: float64 state vector (layout in the module docstring), updated in place.
        i_star: held current demand [A].
        n_steps: number of steps of size p[P_H].
        driver_on: if False the coil driver is disabled: V = 0, the PI integrator is frozen.
        p: packed parameters (``pack``); the fault states in its fault block (``P_F_PS_K``,
            ``P_F_PL``, and ``P_PS`` during a supply ramp) are updated in place.
        lin: per-mode discrete line table (``pack``).
        tab: packed tables (``pack``).
        out: float64[N_OUT], receives the truth at the end of the call.
        acc: float64[N_ACC], volume integrals accumulated in place.
    """
    m = p[P_M]
    A = p[P_A]
    b = p[P_B]
    V0 = p[P_V0]
    beta = p[P_BETA]
    mv = p[P_MV]
    F0 = p[P_F0]
    kv = p[P_K]
    Kf = p[P_KF]
    bv = p[P_BV]
    rc = p[P_R]
    Lc = p[P_L]
    Kpi = p[P_KPI]
    Kii = p[P_KII]
    Vmax = p[P_VMAX]
    KB = p[P_KB]
    CdK = p[P_CDK]
    ps = p[P_PS]
    p0 = p[P_P0]
    xvd = p[P_XVD]
    xvf = p[P_XVF]
    xvmax = p[P_XVMAX]
    xmax = p[P_XMAX]
    h = p[P_H]
    d = p[P_D]
    Reff = p[P_REFF]
    nz = int(p[P_NZ])
    af_o = int(p[P_AF_OFF])
    af_n = int(p[P_AF_N])
    ad_o = int(p[P_AD_OFF])
    ad_n = int(p[P_AD_N])
    f0_o = int(p[P_F0_OFF])
    f0_n = int(p[P_F0_N])
    fc_o = int(p[P_FC_OFF])
    fc_n = int(p[P_FC_N])
    # faults (docs/faults.md): every fault branch below is behind ``faulty``
    faulty = p[P_F_ON] != 0.0
    ps_ramp = p[P_F_PS_RAMP] != 0.0
    ps_start = p[P_F_PS_START]
    ps_rate_h = p[P_F_PS_RATE] * h
    ps_floor = p[P_F_PS_FLOOR]
    ramp_k = p[P_F_PS_K]
    coil_open = p[P_F_COIL_OPEN] != 0.0
    ilim = p[P_F_ILIM]
    jam = p[P_F_JAM] != 0.0
    xv_jam = p[P_F_XV_JAM]
    leak_K = p[P_F_LEAK]
    blocked = p[P_F_BLOCK] != 0.0
    h_beta_vb = h * beta / p[P_F_VB] if blocked else 0.0
    pL = p[P_F_PL]

    i = state[S_I]
    zI = state[S_ZI]
    xv = state[S_XV]
    vv = state[S_VV]
    p2 = state[S_P2]
    x = state[S_X]
    v = state[S_V]
    mode = state[S_MODE]
    p1 = state[S_P1]
    q1 = state[S_Q1]
    q2 = state[S_Q2]
    n = nz // 2

    h_L = h / Lc
    inv_den_i = 1.0 / (1.0 + h * rc / Lc)
    h_mv = h / mv
    inv_den_v = 1.0 / (1.0 + h * bv / mv)
    h_m = h / m
    inv_den_x = 1.0 / (1.0 + h * b / m)
    h_beta = h * beta
    hKii = h * Kii
    cgp_d = d
    for j in range(n):
        cgp_d += lin[j, L_GPP]
    # orifice area at the spool position of the previous step (its Bernoulli force uses it)
    s_af = (af_n - 1) // 2
    s_ad = (ad_n - 1) // 2
    s_f0 = (f0_n - 1) // 2
    s_fc = (fc_n - 1) // 2
    if xv > xvf:
        area, s_af = interp_hint(tab, af_o, af_n, xv, s_af)
    elif xv < xvd:
        area, s_ad = interp_hint(tab, ad_o, ad_n, xv, s_ad)
    else:
        area = 0.0
    q1_int = 0.0
    q2_int = 0.0
    av_int = 0.0
    ql_int = 0.0

    for _ in range(n_steps):
        if faulty and ps_ramp:  # SUPPLY_RAMP: ps(t) = max(ps_start - rate*(t - t_start), floor)
            ramp_k += 1.0
            ps = max(ps_start - ps_rate_h * ramp_k, ps_floor)

        # 1 current loop (PI with conditional integration), coil implicit in r/L
        if driver_on:
            e = i_star - i
            u = Kpi * e + zI
            V = min(max(u, -Vmax), Vmax)
            if abs(u) < Vmax or u * e < 0.0:
                zI += hKii * e
        else:
            V = 0.0
        i = (i + h_L * V) * inv_den_i
        if faulty:
            if coil_open:  # COIL_OPEN: no current whatever the driver does
                i = 0.0
            elif ilim > 0.0:  # COIL_SHORT: the driver's current limitation
                i = min(max(i, -ilim), ilim)

        # 2 spool, Bernoulli force from the previous p1 and spool position
        if xv > xvf:
            FB = -KB * area * abs(ps - p1)
        elif xv < xvd:
            FB = KB * area * abs(p1 - p0)
        else:
            FB = 0.0
        vv = (vv + h_mv * (-F0 - kv * xv + Kf * i + FB)) * inv_den_v
        xv += h * vv
        if xv < 0.0:
            xv = 0.0
            if vv < 0.0:
                vv = 0.0
        elif xv > xvmax:
            xv = xvmax
            if vv > 0.0:
                vv = 0.0
        if faulty and jam:  # SPOOL_STUCK: mechanically held
            xv = xv_jam
            vv = 0.0

        # 3 valve + line: closed-form implicit orifice flow, exact ZOH line update
        pd = p2  # pressure at the line's downstream end
        if faulty and blocked:  # LINE_BLOCKED: the line ends on the trapped volume
            pd = pL
        P_hat = cgp_d * pd
        for j in range(n):
            P_hat += lin[j, L_FPP] * state[S_Z + j] + lin[j, L_FPE] * state[S_Z + n + j]
        if xv > xvf:
            area, s_af = interp_hint(tab, af_o, af_n, xv, s_af)
            q1 = orifice_series(CdK * area, Reff, ps - P_hat)
        elif xv < xvd:
            area, s_ad = interp_hint(tab, ad_o, ad_n, xv, s_ad)
            q1 = -orifice_series(CdK * area, Reff, P_hat - p0)
        else:
            area = 0.0
            q1 = 0.0
        q2 = d * q1
        for j in range(n):
            zp = state[S_Z + j]
            ze = state[S_Z + n + j]
            zp_new = lin[j, L_FPP] * zp + lin[j, L_FPE] * ze + lin[j, L_GPP] * pd + lin[j, L_GPQ] * q1
            ze_new = lin[j, L_FEP] * zp + lin[j, L_FEE] * ze + lin[j, L_GEP] * pd + lin[j, L_GEQ] * q1
            state[S_Z + j] = zp_new
            state[S_Z + n + j] = ze_new
            q2 += lin[j, L_SIG] * ze_new
        p1 = P_hat + Reff * q1

        # 4 chamber
        if faulty and blocked:  # the line's outflow fills the trapped volume, none reaches the chamber
            pL += h_beta_vb * q2
            q2 = 0.0
        q1_int += q1
        q2_int += q2
        av_int += v
        if faulty and leak_K > 0.0:  # CHAMBER_LEAK: backward Euler in closed form (orifice + series c)
            c = h_beta / (V0 + A * x)
            a = p2 + c * (q2 - A * v)
            ql = orifice_series(leak_K, c, a - p0)
            p2 = a - c * ql
            ql_int += ql
        else:
            p2 += h_beta * (q2 - A * v) / (V0 + A * x)

        # 5 piston: Karnopp stick/slip on the Belleville hysteresis, end stops
        FH = A * p2
        stick = False
        if v > 0.0:
            fs, s_f0 = interp_hint(tab, f0_o, f0_n, x, s_f0)
        elif v < 0.0:
            fs, s_fc = interp_hint(tab, fc_o, fc_n, x, s_fc)
        else:
            f0x, s_f0 = interp_hint(tab, f0_o, f0_n, x, s_f0)
            fcx, s_fc = interp_hint(tab, fc_o, fc_n, x, s_fc)
            if FH > f0x:
                fs = f0x
            elif FH < fcx:
                fs = fcx
            else:
                stick = True
                fs = FH
        if stick:
            mode = 0.0
        else:
            vn = (v + h_m * (FH - fs)) * inv_den_x
            if v != 0.0 and v * vn < 0.0:
                vn = 0.0  # a reversal always passes through stick
            x += h * vn
            v = vn
            if x <= 0.0 and v <= 0.0:
                x = 0.0
                v = 0.0
            elif x >= xmax and v >= 0.0:
                x = xmax
                v = 0.0
            mode = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)

    state[S_I] = i
    state[S_ZI] = zI
    state[S_XV] = xv
    state[S_VV] = vv
    state[S_P2] = p2
    state[S_X] = x
    state[S_V] = v
    state[S_MODE] = mode
    state[S_P1] = p1
    state[S_Q1] = q1
    state[S_Q2] = q2
    acc[A_Q1] += h * q1_int
    acc[A_Q2] += h * q2_int
    acc[A_AV] += h * A * av_int
    if faulty:
        acc[A_QL] += h * ql_int
        p[P_F_PS_K] = ramp_k
        p[P_F_PL] = pL
        if ps_ramp:
            p[P_PS] = ps
    out[O_X] = x
    out[O_V] = v
    out[O_P1] = p1
    out[O_P2] = p2
    out[O_XV] = xv
    out[O_VV] = vv
    out[O_Q1] = q1
    out[O_Q2] = q2
    out[O_I] = i
    out[O_MODE] = mode
