"""Modal pipeline (docs/model.md 2.5, self-tests 8.4.1-8.4.2)."""

import numpy as np
import pytest

from plant_emulator.config import PlantConfig
from plant_emulator.pipeline import (discretise, eq6_tf, exact_two_port, first_resonance, modal_line,
                                     state_space_tf, zoh, zoh_2x2)

PRESETS = ("sr", "lr", "sf", "lf")


@pytest.mark.parametrize("name", PRESETS)
def test_line_dc_gains_exact(name):
    cfg = PlantConfig.from_preset(name)
    line = modal_line(cfg)
    P, Q = 2.0e6, 5e-5
    u = np.array([P, Q])
    z = -np.linalg.solve(line.Ap, line.Bp @ u)
    p1, q2 = line.Cp @ z + line.Dp @ u
    assert p1 == pytest.approx(P + cfg.Rl * Q, rel=1e-12)
    assert q2 == pytest.approx(Q, rel=1e-12)


@pytest.mark.parametrize("name", PRESETS)
def test_line_dc_reached_by_discrete_stepping(name):
    cfg = PlantConfig.from_preset(name)
    line = modal_line(cfg)
    dl = discretise(cfg)
    P, Q = 1.0e6, -3e-5
    u = np.array([P, Q])
    z = np.zeros(2 * cfg.n_modes)
    for _ in range(200_000):  # 2 s >> 1/35.6 s time constant
        z = dl.Phi @ z + dl.Gamma @ u
    p1, q2 = line.Cp @ z + line.Dp @ u
    assert p1 == pytest.approx(P + cfg.Rl * Q, rel=1e-9)
    assert q2 == pytest.approx(Q, rel=1e-9)


@pytest.mark.parametrize("name", PRESETS)
def test_line_poles(name):
    cfg = PlantConfig.from_preset(name)
    eig = np.linalg.eigvals(modal_line(cfg).Ap)
    np.testing.assert_allclose(eig.real, -4 * cfg.w_nu, rtol=1e-9)
    assert -4 * cfg.w_nu == pytest.approx(-35.6, abs=0.05)
    wd = np.sort(np.abs(eig.imag))[::2]
    np.testing.assert_allclose(wd, np.sqrt(cfg.w_modes ** 2 - (4 * cfg.w_nu) ** 2), rtol=1e-9)
    np.testing.assert_allclose(wd, cfg.w_modes, rtol=1e-2)  # "about w_i": zeta_1 <= 0.1


@pytest.mark.parametrize("name", PRESETS)
def test_state_space_equals_eq6_plus_dp(name):
    cfg = PlantConfig.from_preset(name)
    w = np.geomspace(1.0, 20 * cfg.w1, 400)
    G = state_space_tf(modal_line(cfg), 1j * w)
    E = eq6_tf(cfg, 1j * w)
    for a in range(2):
        for b in range(2):
            scale = np.abs(E[:, a, b]) + 1e-300
            if a == 1 and b == 0:  # P2 -> Q2 vanishes at DC: compare on its own scale
                scale = np.maximum(scale, np.abs(E[:, a, b]).max() * 1e-6)
            assert np.max(np.abs(G[:, a, b] - E[:, a, b]) / scale) < 1e-8


@pytest.mark.parametrize("name", PRESETS)
def test_against_exact_two_port_below_w1(name):
    cfg = PlantConfig.from_preset(name)
    line = modal_line(cfg)
    w = np.linspace(0.02, 1.0, 50) * cfg.w1
    G = state_space_tf(line, 1j * w)
    X = exact_two_port(cfg, 1j * w)
    # |sech| within 0.1% up to w1 (docs/model.md 2.5.2 [V]) -- below the resonance peak
    sel = w <= 0.9 * cfg.w1
    rel = np.abs(np.abs(G[sel, 0, 0]) - np.abs(X[sel, 0, 0])) / np.abs(X[sel, 0, 0])
    assert rel.max() < 1e-3
    # |Zc tanh| 1-5 % low between 0.3 w1 and 0.9 w1
    band = (w >= 0.3 * cfg.w1) & (w <= 0.9 * cfg.w1)
    ratio = np.abs(G[band, 0, 1]) / np.abs(X[band, 0, 1])
    assert ratio.max() < 1.0 and ratio.min() > 0.94
    # near DC the corrected model is exact (2.5.3)
    Gdc = state_space_tf(line, np.array([1e-6j]))[0]
    Xdc = exact_two_port(cfg, np.array([1e-6j]))[0]
    assert abs(Gdc[0, 0] - 1) < 1e-6 and abs(abs(Gdc[0, 1]) / abs(Xdc[0, 1]) - 1) < 1e-6


@pytest.mark.parametrize("name", PRESETS)
def test_first_resonance_is_quarter_wave(name):
    cfg = PlantConfig.from_preset(name)
    w_peak = first_resonance(cfg)
    assert w_peak == pytest.approx(np.pi * cfg.c0 / (2 * cfg.l), rel=0.02)


@pytest.mark.parametrize("damping", ("under", "critical", "over"))
def test_the_closed_form_2x2_zoh_is_the_van_loan_exponential(damping):
    rng = np.random.default_rng(["under", "critical", "over"].index(damping))
    for _ in range(200):
        w = 10.0 ** rng.uniform(0, 4)  # rad/s
        zeta = {"under": rng.uniform(0.0, 0.99), "critical": 1.0, "over": rng.uniform(1.01, 20.0)}[damping]
        balanced = np.array([[0.0, -w], [w, -2.0 * zeta * w]])
        d = np.diag([1.0, 10.0 ** rng.uniform(-3, 3)])  # the units' scale, as a mode's pressure and flow
        A = d @ balanced @ np.linalg.inv(d)
        B = d @ rng.normal(size=(2, 2))
        h = 10.0 ** rng.uniform(-6, -2)
        Phi, Gamma = zoh_2x2(A, B, h)
        Phi_ref, Gamma_ref = zoh(A, B, h)
        # compared in the balanced scaling, on the state's own scale (Phi's is the identity's):
        # expm is exact to round-off there
        back = np.linalg.inv(d)
        np.testing.assert_allclose(back @ Phi @ d, back @ Phi_ref @ d, rtol=1e-11, atol=1e-13)
        scale = np.abs(back @ Gamma_ref).max()
        np.testing.assert_allclose(back @ Gamma, back @ Gamma_ref, rtol=1e-10, atol=1e-12 * scale)


@pytest.mark.parametrize("name", PRESETS)
def test_blockwise_zoh_equals_full_van_loan(name):
    cfg = PlantConfig.from_preset(name)
    line = modal_line(cfg)
    dl = discretise(cfg)
    Phi, Gam = zoh(line.Ap, line.Bp, cfg.h)
    # compare in a balanced scaling: pressures in MPa, flows in 1e-5 m^3/s
    n = cfg.n_modes
    s = np.concatenate([np.full(n, 1e6), np.full(n, 1e-5)])
    np.testing.assert_allclose((dl.Phi * s) / s[:, None], (Phi * s) / s[:, None], atol=1e-10)
    su = np.array([1e6, 1e-5])
    np.testing.assert_allclose(dl.Gamma * su / s[:, None], Gam * su / s[:, None], atol=1e-10)
    assert dl.R_eff > cfg.Rc
