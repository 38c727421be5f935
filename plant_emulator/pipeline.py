"""Dissipative modal pipeline model (docs/model.md 2.5) and its exact ZOH discretisation.

State z = [pi_1..pi_n, eta_1..eta_n], input u = [p2, q1], output [p1, q2].
The steady-state correction is the residual-mode feed-through of 2.5.3,
generalised to n modes: d = 1 - S_n, Rc = Rl*(1 - T_n).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.linalg import expm

from plant_emulator.config import PlantConfig


class LineModel(NamedTuple):
    """Continuous state-space line model z' = Ap z + Bp u, y = Cp z + Dp u."""

    Ap: np.ndarray
    Bp: np.ndarray
    Cp: np.ndarray
    Dp: np.ndarray


class DiscreteLine(NamedTuple):
    """ZOH discretisation over one step h plus the one-step quantities of docs/model.md 5.2."""

    Phi: np.ndarray      #: expm(Ap*h)
    Gamma: np.ndarray    #: int_0^h expm(Ap*tau) dtau * Bp, columns (p2, q1)
    cPhi: np.ndarray     #: Cp[0] @ Phi
    cG: np.ndarray       #: Cp[0] @ Gamma = (cG_p, cG_q)
    s_row: np.ndarray    #: Cp[1]
    R_eff: float         #: Rc + cG_q, one-step resistance seen by the orifice


def modal_line(cfg: PlantConfig) -> LineModel:
    """Build (Ap, Bp, Cp, Dp) of docs/model.md 2.5.2 with the correction of 2.5.3."""
    n = cfg.n_modes
    kappa, sigma = cfg.kappa, cfg.sigma
    Ap = np.zeros((2 * n, 2 * n))
    Bp = np.zeros((2 * n, 2))
    Cp = np.zeros((2, 2 * n))
    idx = np.arange(n)
    Ap[idx, n + idx] = -2.0 * kappa / cfg.Cl
    Ap[n + idx, idx] = 2.0 * kappa / cfg.Il
    Ap[n + idx, n + idx] = -cfg.Rl / cfg.Il
    Bp[idx, 1] = 2.0 / cfg.Cl
    Bp[n + idx, 0] = -2.0 * sigma / cfg.Il
    Cp[0, idx] = 1.0
    Cp[1, n + idx] = sigma
    d = cfg.d_ff
    Dp = np.array([[d, cfg.Rc], [0.0, d]])
    return LineModel(Ap, Bp, Cp, Dp)


def zoh(Ap: np.ndarray, Bp: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation by the Van Loan augmented exponential.

    Returns:
        (Phi, Gamma) with Phi = expm(Ap*h), Gamma = int_0^h expm(Ap*t) dt Bp.
    """
    nz, nu = Bp.shape
    aug = np.zeros((nz + nu, nz + nu))
    aug[:nz, :nz] = Ap * h
    aug[:nz, nz:] = Bp * h
    e = expm(aug)
    return e[:nz, :nz].copy(), e[:nz, nz:].copy()


def discretise(cfg: PlantConfig, h: float | None = None) -> DiscreteLine:
    """Precompute the one-step line quantities for step h (default cfg.h).

    Ap couples pi_i only with eta_i, so Phi and Gamma are block diagonal. Each
    mode's 2x2 block is discretised by its own Van Loan exponential: this keeps
    the structural zeros exact (the full 10x10 exponential leaves round-off of
    the order of 1e-16 * |Phi| there) and agrees with ``zoh`` on the full model.
    """
    h = cfg.h if h is None else h
    line = modal_line(cfg)
    n = cfg.n_modes
    Phi = np.zeros_like(line.Ap)
    Gamma = np.zeros_like(line.Bp)
    for i in range(n):
        idx = np.array([i, n + i])
        Phi_i, Gamma_i = zoh(line.Ap[np.ix_(idx, idx)], line.Bp[idx], h)
        Phi[np.ix_(idx, idx)] = Phi_i
        Gamma[idx] = Gamma_i
    c = line.Cp[0]
    cG = c @ Gamma
    return DiscreteLine(Phi, Gamma, c @ Phi, cG, line.Cp[1].copy(), cfg.Rc + float(cG[1]))


def rest_modes(cfg: PlantConfig, p2: float) -> np.ndarray:
    """Modal state at rest with uniform pressure p2 and no flow (docs/model.md 2.8)."""
    return np.concatenate([cfg.sigma * p2 / cfg.kappa, np.zeros(cfg.n_modes)])


def stored_volume(cfg: PlantConfig, z: np.ndarray) -> float:
    """Oil volume stored by line compliance, (Cl/2)*sum(sigma_i*pi_i/kappa_i) [m^3].

    Its derivative is exactly q1 - q2 for the corrected modal model.
    """
    n = cfg.n_modes
    return 0.5 * cfg.Cl * float(np.sum(cfg.sigma * z[:n] / cfg.kappa))


# --------------------------------------------------------------------------- frequency responses
def state_space_tf(line: LineModel, s: np.ndarray) -> np.ndarray:
    """Transfer matrix Cp (sI - Ap)^-1 Bp + Dp at each complex s; shape (len(s), 2, 2)."""
    s = np.atleast_1d(np.asarray(s, dtype=complex))
    eye = np.eye(line.Ap.shape[0])
    out = np.empty((s.size, 2, 2), dtype=complex)
    for j, sj in enumerate(s):
        out[j] = line.Cp @ np.linalg.solve(sj * eye - line.Ap, line.Bp) + line.Dp
    return out


def eq6_tf(cfg: PlantConfig, s: np.ndarray, with_correction: bool = True) -> np.ndarray:
    """The normalised partial-fraction sums of eq. (6) (docs/model.md 2.5.1), plus Dp if asked.

    Output order matches ``state_space_tf``: [[P1/P2, P1/Q1], [Q2/P2, Q2/Q1]].
    """
    s = np.atleast_1d(np.asarray(s, dtype=complex))
    sb = s / cfg.w_nu
    Dn, Z0 = cfg.Dn, cfg.Z0
    out = np.zeros((s.size, 2, 2), dtype=complex)
    for i in range(1, cfg.n_modes + 1):
        lam = (i - 0.5) * np.pi / Dn
        sg = (-1.0) ** (i + 1)
        den = sb ** 2 + 8.0 * sb + lam ** 2
        out[:, 0, 0] += sg * (2.0 / Dn) * lam / den
        out[:, 0, 1] += (2.0 * Z0 / Dn) * (sb + 8.0) / den
        out[:, 1, 0] += -(2.0 / (Z0 * Dn)) * sb / den
        out[:, 1, 1] += sg * (2.0 / Dn) * lam / den
    if with_correction:
        out[:, 0, 0] += cfg.d_ff
        out[:, 0, 1] += cfg.Rc
        out[:, 1, 1] += cfg.d_ff
    return out


def exact_two_port(cfg: PlantConfig, s: np.ndarray) -> np.ndarray:
    """Exact linear-friction sech/tanh two-port (docs/model.md 2.5.1), same layout."""
    s = np.atleast_1d(np.asarray(s, dtype=complex))
    sb = s / cfg.w_nu
    gam = cfg.Dn * np.sqrt(sb ** 2 + 8.0 * sb)
    zc = cfg.Z0 * np.sqrt(1.0 + 8.0 / sb)
    out = np.empty((s.size, 2, 2), dtype=complex)
    out[:, 0, 0] = 1.0 / np.cosh(gam)
    out[:, 0, 1] = zc * np.tanh(gam)
    out[:, 1, 0] = -np.tanh(gam) / zc
    out[:, 1, 1] = 1.0 / np.cosh(gam)
    return out


def first_resonance(cfg: PlantConfig, n_grid: int = 4001) -> float:
    """Frequency [rad/s] of the first peak of |P1/Q1| with p2 held (P2 = 0)."""
    line = modal_line(cfg)
    w = np.linspace(0.5 * cfg.w1, 1.5 * cfg.w1, n_grid)
    mag = np.abs(state_space_tf(line, 1j * w)[:, 0, 1])
    j = int(np.argmax(mag))
    shift = 0.0
    if 0 < j < n_grid - 1:  # parabolic refinement of the grid peak
        y0, y1, y2 = np.log(mag[j - 1:j + 2])
        shift = 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2) * (w[1] - w[0])
    return float(w[j] + shift)
