"""Closed loop on the reduced model of docs/model.md section 6: error dynamics of 7.6."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from soft_ecu.controller import ClutchController
from soft_ecu.design_model import DesignModel
from soft_ecu.gains import Gains, closed_loop_roots, design_gains
from soft_ecu.reduced_model import ReducedModel, closed_loop_rhs, series_orifice_flow, simulate_sampled
from soft_ecu.reference import ShiftProfile, shift_reference

X_OP = 6.5e-3  # inside the 6-7 mm segment of f_bar (slope 2.7e4 N/m)
FLAT = dict(f0_table=((0.0, 12e-3), (300.0, 300.0)), fc_table=((0.0, 12e-3), (240.0, 240.0)))


def _hold(x):
    return lambda t: (x, 0.0, 0.0, 0.0)


def test_series_orifice_flow_solves_its_equation():
    for K, R, delta in [(1e-8, 5e8, 2e6), (3e-9, 2.4e9, -1e6), (5e-8, 0.0, 4e5), (2e-8, 1e9, 1e-3)]:
        q = series_orifice_flow(K, R, delta)
        rest = delta - R * q
        assert q == pytest.approx(K * math.copysign(math.sqrt(abs(rest)), rest), rel=1e-9)
    assert series_orifice_flow(0.0, 1e9, 1e6) == 0.0 and series_orifice_flow(1e-8, 1e9, 0.0) == 0.0


def test_rest_state_is_an_equilibrium():
    d = DesignModel()
    m = ReducedModel(d)
    for x in (0.0, 3e-3, X_OP):
        np.testing.assert_allclose(m.rhs(0.0, m.rest_state(x), d.i_rest), 0.0, atol=1e-9)


@pytest.mark.parametrize("config, Ts", [("lf", 2e-4), ("lr", 2e-4), ("sr", 5e-3), ("sr", 2e-4)])
def test_initial_error_decays_with_the_dominant_root(config, Ts):
    """After an initial position error, x_tilde decays as exp(s1 t), s1 the slowest root of 7.6."""
    d = DesignModel.for_preset_numbers(config)
    g = design_gains(d, Ts)
    m = ReducedModel(d)
    c = ClutchController(d, Ts)
    x0 = X_OP + 0.3e-3
    y0 = np.array([x0, 0.0, (d.f_bar(x0) - g.kx * (x0 - X_OP)) / d.A])  # p2 at its reference: p2_tilde = 0
    roots = closed_loop_roots(d, g, x=X_OP)
    slow, fast = -roots[-1].real, -roots[0].real
    t1 = max(12.0 / fast, 2.0 / slow)
    t2 = t1 + 3.0 / slow
    sol = solve_ivp(closed_loop_rhs(m, c, _hold(X_OP)), (0.0, t2), y0, method="LSODA", rtol=1e-10,
                    atol=[1e-13, 1e-11, 1e-4], dense_output=True)
    assert sol.status == 0
    t = np.linspace(t1, t2, 60)
    x = sol.sol(t)[0]
    assert np.all(x > X_OP) and np.all(x < 7e-3)  # stays inside the linear segment, no overshoot
    rate = np.polyfit(t, np.log(x - X_OP), 1)[0]
    assert -rate == pytest.approx(slow, rel=0.01)
    assert g.w_x < -rate < 1.4 * g.w_x  # "near w_x": the rule of 7.8 is a low-frequency approximation
    exact = design_gains(d, Ts, exact_root=True)  # with the exact placement the decay rate is w_x itself
    assert -closed_loop_roots(d, exact, x=0.0, dfb=0.0)[-1].real == pytest.approx(g.w_x, rel=1e-6)


def _jacobian(f, y, steps):
    J = np.empty((3, 3))
    for k, hk in enumerate(steps):
        dy = np.zeros(3)
        dy[k] = hk
        J[:, k] = (f(0.0, y + dy) - f(0.0, y - dy)) / (2 * hk)
    return J


def _sorted(ev):
    return np.array(sorted(ev, key=lambda z: (round(z.real, 3), z.imag)))


@pytest.mark.parametrize("config, Ts", [("lf", 2e-4), ("lr", 2e-4), ("sf", 2e-4), ("sr", 2e-4), ("sr", 1e-2)])
def test_linearised_poles_match_characteristic_polynomial(config, Ts):
    d = DesignModel.for_preset_numbers(config)
    m = ReducedModel(d)
    c = ClutchController(d, Ts)
    f = closed_loop_rhs(m, c, _hold(X_OP))
    y_eq = m.rest_state(X_OP)
    np.testing.assert_allclose(f(0.0, y_eq), 0.0, atol=1e-9)
    # steps large enough that |q*| >> q_eps (the dead-zone band), small enough to stay in the segment
    J = _jacobian(f, y_eq, (1e-6, 1e-4, 2e4))
    ev = _sorted(np.linalg.eigvals(J))
    roots = _sorted(closed_loop_roots(d, c.gains, x=X_OP))
    np.testing.assert_allclose(ev, roots, rtol=1e-4)


def test_linearised_poles_reproduce_the_model_check_numbers():
    """[V] of 7.6: kp = 102.4, kx = 8.91e5, df_bar/dx = 0 -> -54.2 and -1216 +- j866 (at x = 0)."""
    d = DesignModel(**FLAT)
    m = ReducedModel(d)
    c = ClutchController(d, 2e-4, gains=Gains(kx=8.91e5, kp=102.4, w_x=51.2))
    f = closed_loop_rhs(m, c, _hold(0.0))
    ev = np.linalg.eigvals(_jacobian(f, m.rest_state(0.0), (1e-6, 1e-4, 2e4)))
    ev = ev[np.argsort(ev.imag)]
    np.testing.assert_allclose(ev, [-1216 - 866j, -54.2, -1216 + 866j], rtol=2e-3)


def test_continuous_tracking_is_exact_on_the_reduced_model():
    """With q = q* the error dynamics (15) are homogeneous: zero initial error stays zero."""
    d = DesignModel.for_preset_numbers("sr")
    m = ReducedModel(d)
    c = ClutchController(d, 2e-4)
    traj = shift_reference(ShiftProfile(0.7))
    sol = solve_ivp(closed_loop_rhs(m, c, traj.evaluate), (0.0, traj.t[-1]), m.rest_state(0.0), method="RK45",
                    max_step=1e-4, rtol=1e-9, atol=[1e-12, 1e-9, 1e-2])
    assert sol.status == 0
    x_ref = np.array([traj.evaluate(t)[0] for t in sol.t])
    assert np.abs(sol.y[0] - x_ref).max() < 1e-8
    assert sol.y[0].max() == pytest.approx(8e-3, abs=1e-8)


def test_sampled_loop_error_grows_with_sampling_time():
    d = DesignModel.for_preset_numbers("sr")
    m = ReducedModel(d)
    traj = shift_reference(ShiftProfile(0.7))
    rms = {}
    for Ts, h in ((2e-4, 2e-5), (1e-2, 5e-5)):
        c = ClutchController(d, Ts)
        t, y, i = simulate_sampled(m, c, traj.sample, m.rest_state(0.0), traj.t[-1], h=h)
        e = y[:, 0] - np.array([traj.evaluate(tt)[0] for tt in t])
        w = (t >= 0.05) & (t <= 0.75)
        rms[Ts] = float(np.sqrt(np.mean(e[w] ** 2)))
        assert np.all((i >= 0.0) & (i <= 2.0))
        assert np.ptp(i[: int(0.04 / h)]) == 0.0 and i[0] == d.i_rest  # at rest before t0
    assert rms[2e-4] < 1e-6
    assert rms[2e-4] < rms[1e-2] < 1e-4
