"""Dissipative modal pipeline model (docs/model.md 2.5) and its exact ZOH discretisation.

State z = [pi_1..pi_n, eta_1..eta_n], input u = [p2, q1], output [p1, q2].
The steady-state correction is the residual-mode feed-through of 2.5.3,
generalised to n modes: d = 1 - S_n, Rc = Rl*(1 - T_n).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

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
    from scipy.linalg import expm  # 0.13-0.2 s to import: only the tests' full-model reference needs it

    nz, nu = Bp.shape
    aug = np.zeros((nz + nu, nz + nu))
    aug[:nz, :nz] = Ap * h
    aug[:nz, nz:] = Bp * h
    e = expm(aug)
    return e[:nz, :nz].copy(), e[:nz, nz:].copy()


def zoh_2x2(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation of a 2-state system, in closed form.

    With mu = tr(A)/2 and q = det(A) - mu^2, A's eigenvalues are mu +- sqrt(-q) and
    expm(A h) = c I + s (A - mu I): c = e^(mu h) cos(w h), s = e^(mu h) sin(w h)/w with w = sqrt(q)
    for a complex pair; the cosh and sinh of sqrt(-q) h (as half sums and differences of the two
    exponentials) for a real pair; c = e^(mu h), s = h e^(mu h) for a double one. Gamma is
    A^-1 (Phi - I) B, with Phi - I formed from expm1 (and cos - 1 = -2 sin^2), not by subtracting
    I. A must be invertible: a pipeline mode's block is (its determinant is 4 kappa^2 / (Cl Il) > 0).

    Accuracy: round-off, relative to each matrix's largest entry, for the pipeline's modes and far
    beyond (tests/plant/test_pipeline.py). Entry by entry, Gamma's small second-order terms lose
    digits through A^-1 at very short steps (about 1e-12 relative at w h = 1e-6) and in strongly
    over-damped blocks (about 1e-10 at a damping ratio of 1000); a mode's damping ratio is 0.1
    or less in the presets, and w h is above 1e-3.
    """
    mu = 0.5 * (A[0, 0] + A[1, 1])
    q = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0] - mu * mu
    if q > 0.0:
        w = math.sqrt(q)
        grow, cos = math.exp(mu * h), math.cos(w * h)
        c, s = grow * cos, grow * math.sin(w * h) / w
        c_minus_1 = math.expm1(mu * h) * cos - 2.0 * math.sin(0.5 * w * h) ** 2
    elif q < 0.0:
        w = math.sqrt(-q)
        fast, slow = (mu - w) * h, (mu + w) * h
        c, c_minus_1 = 0.5 * (math.exp(fast) + math.exp(slow)), 0.5 * (math.expm1(fast) + math.expm1(slow))
        # the sinh form where the exponentials' difference would cancel, the difference where sinh overflows
        s = math.exp(mu * h) * math.sinh(w * h) / w if w * h < 1.0 else 0.5 * (math.exp(slow) - math.exp(fast)) / w
    else:
        c, c_minus_1, s = math.exp(mu * h), math.expm1(mu * h), h * math.exp(mu * h)
    shifted = A - mu * np.eye(2)
    Phi = c * np.eye(2) + s * shifted
    return Phi, np.linalg.solve(A, (c_minus_1 * np.eye(2) + s * shifted) @ B)


def discretise(cfg: PlantConfig, h: float | None = None) -> DiscreteLine:
    """Precompute the one-step line quantities for step h (default cfg.h).

    Ap couples pi_i only with eta_i, so Phi and Gamma are block diagonal. Each mode's 2x2 block
    is discretised on its own, in closed form (``zoh_2x2``): this keeps the structural zeros exact
    and agrees with the Van Loan exponential of the full model (``zoh``, docs/model.md 5.2) to
    round-off. It also keeps scipy.linalg out of a run's start-up.
    """
    h = cfg.h if h is None else h
    line = modal_line(cfg)
    n = cfg.n_modes
    Phi = np.zeros_like(line.Ap)
    Gamma = np.zeros_like(line.Bp)
    for i in range(n):
        idx = np.array([i, n + i])
        Phi_i, Gamma_i = zoh_2x2(line.Ap[np.ix_(idx, idx)], line.Bp[idx], h)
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
