"""Fixed-step plant: rest equilibrium, spool statics, oil volume conservation, stability, API."""

import numpy as np
import pytest
from scipy.optimize import brentq

from plant_emulator import kernel as K
from plant_emulator.config import PlantConfig
from plant_emulator.pipeline import stored_volume
from plant_emulator.plant import Mode, Plant

PRESETS = ("sr", "lr", "sf", "lf")


@pytest.mark.parametrize("name", ("sr", "lf"))
def test_rest_equilibrium_is_stationary_for_1s(name):
    cfg = PlantConfig.from_preset(name)
    plant = Plant(cfg)
    s0 = plant.state.copy()
    assert s0[K.S_P2] == pytest.approx(0.406e6, rel=1e-3)
    assert plant.truth().p1 == pytest.approx(s0[K.S_P2], rel=1e-12)
    for _ in range(100):
        s = plant.advance(cfg.i_rest, 10e-3)
    assert s.t == pytest.approx(1.0)
    st = plant.state
    assert st[K.S_X] == 0.0 and st[K.S_V] == 0.0 and s.truth.mode is Mode.STICK
    assert abs(st[K.S_P2] - s0[K.S_P2]) < 1e-3          # Pa
    assert abs(st[K.S_XV] - s0[K.S_XV]) < 1e-15         # m
    assert abs(st[K.S_I] - s0[K.S_I]) < 1e-12           # A
    assert abs(s.truth.q1) == 0.0 and abs(s.truth.q2) < 1e-15
    np.testing.assert_allclose(st[K.S_Z:], s0[K.S_Z:], rtol=0, atol=1e-3)


def test_spool_statics_without_bernoulli():
    cfg = PlantConfig(theta_deg=90.0)  # radial jet: KB = 0 to machine precision
    plant = Plant(cfg)
    # 0.3 s: after the voltage saturation the PI's cancelled coil pole (L/r = 15.6 ms) decays
    plant.advance(1.5, 0.3)
    assert plant.truth().i == pytest.approx(1.5, rel=1e-7)
    assert plant.truth().xv == pytest.approx(1.298e-3, abs=1e-6)
    assert plant.truth().xv == pytest.approx((cfg.Kf * 1.5 - cfg.F0) / cfg.k, rel=1e-6)


def test_spool_statics_with_bernoulli_while_filling_at_2mpa():
    # A huge chamber keeps p2 (and so p1) almost constant while the valve fills; ps is set
    # so that the drop across the filling orifice is about 2 MPa.
    base = PlantConfig(V0=10.0)
    cfg = base.with_(ps=base.p2_rest + 2.0e6)
    plant = Plant(cfg)
    plant.advance(1.5, 0.1)
    tr = plant.truth()
    dp = cfg.ps - tr.p1
    assert dp == pytest.approx(2.0e6, rel=0.03)
    xv0 = (cfg.Kf * 1.5 - cfg.F0) / cfg.k
    af = lambda xv: np.interp(xv, *cfg.Af_table)
    shift = tr.xv - xv0
    # static balance k*(xv - xv0) = -KB*Af(xv)*dp, i.e. the shift -KB*Af*dp/k; 1e-3 allows for
    # the slow drift of p1 (p2 rises by ~1 kPa/s in the big chamber) seen through the spool lag
    assert shift == pytest.approx(-cfg.KB * af(tr.xv) * dp / cfg.k, rel=1e-3)
    xv_eq = brentq(lambda xv: cfg.k * (xv - xv0) + cfg.KB * af(xv) * dp, cfg.xvf, xv0)
    assert tr.xv == pytest.approx(xv_eq, rel=1e-4)
    # Af(1.298 mm) gives the first-order estimate (0.14 mm); the Bernoulli "spring" (Af grows
    # with xv, docs/model.md 4.3) makes the true shift smaller
    first_order = -cfg.KB * af(1.298e-3) * dp / cfg.k
    assert first_order == pytest.approx(-0.1415e-3, rel=0.03)
    assert first_order < shift < 0.6 * first_order


@pytest.mark.parametrize("name", ("sr", "lf"))
def test_oil_volume_conservation(name):
    cfg = PlantConfig.from_preset(name)
    plant = Plant(cfg)
    z0 = plant.state[K.S_Z:].copy()
    r = plant.simulate(lambda t: cfg.i_rest if t < 0.02 else (1.5 if t < 0.15 else 0.6), 0.3, 1e-4)
    q1_int, q2_int, _ = plant.volume_integrals
    x, p2 = r.col("x"), r.col("p2")
    assert x.max() > 4e-3  # the run really moves the piston
    throughput = np.sum(np.abs(r.col("q2"))) * 1e-4  # total oil exchanged [m^3]
    tol = 1e-4 * throughput
    # chamber: int (q2 - A v) dt == int V/beta dp2 (trapezoid on the samples, V = V0 + A x)
    V = cfg.V0 + cfg.A * x
    compressed = np.sum(0.5 * (V[1:] + V[:-1]) / cfg.beta * np.diff(p2))
    assert abs((q2_int - cfg.A * (x[-1] - x[0])) - compressed) < tol
    # line: int (q1 - q2) dt == change of the oil stored by the line compliance
    stored = stored_volume(cfg, plant.state[K.S_Z:]) - stored_volume(cfg, z0)
    assert abs((q1_int - q2_int) - stored) < tol
    assert abs(stored) > 5 * tol


@pytest.mark.parametrize("name", PRESETS)
def test_bang_bang_stays_finite_and_in_bounds(name):
    cfg = PlantConfig.from_preset(name)
    plant = Plant(cfg)
    r = plant.simulate(lambda t: 2.0 if int(t / 4e-3 + 1e-9) % 2 == 0 else 0.0, 1.0, 0.5e-3)
    assert np.all(np.isfinite(r.truth))
    x, xv = r.col("x"), r.col("xv")
    assert x.min() >= 0.0 and x.max() <= cfg.x_max
    assert xv.min() >= 0.0 and xv.max() <= cfg.xv_max
    assert xv.max() > cfg.xvf and xv.min() < cfg.xvd   # both edges of the valve really used
    assert np.abs(r.col("p1")).max() < 3 * cfg.ps and np.abs(r.col("p2")).max() < 3 * cfg.ps
    assert np.abs(r.col("i")).max() < 2.5


def test_full_stroke_hits_end_stop_and_stays_bounded():
    cfg = PlantConfig.from_preset("sr", ps=5.0e6, f0_table=((0.0, 12e-3), (300.0, 900.0)),
                                  fc_table=((0.0, 12e-3), (240.0, 720.0)))
    plant = Plant(cfg)
    for _ in range(300):
        s = plant.advance(1.8, 1e-3)
    assert s.truth.x == cfg.x_max and s.truth.v == 0.0 and s.truth.mode is Mode.STICK
    for _ in range(400):
        s = plant.advance(0.3, 1e-3)
    assert s.truth.x == 0.0 and s.truth.v == 0.0


def test_hysteresis_holds_position_between_branches():
    cfg = PlantConfig.from_preset("sr")
    plant = Plant(cfg)
    for _ in range(150):
        plant.advance(1.3, 1e-3)
    for _ in range(100):
        s = plant.advance(cfg.i_rest, 1e-3)  # valve closed: piston must stick
    x_hold = s.truth.x
    assert x_hold > 2e-3 and s.truth.mode is Mode.STICK
    fh = cfg.A * s.truth.p2
    assert np.interp(x_hold, *cfg.fc_table) <= fh <= np.interp(x_hold, *cfg.f0_table)
    for _ in range(200):
        s = plant.advance(cfg.i_rest, 1e-3)
    assert s.truth.x == x_hold


def test_driver_disabled_current_decays_with_L_over_r():
    cfg = PlantConfig()
    plant = Plant(cfg)
    i0 = plant.truth().i
    s = plant.advance(0.0, 15.6e-3, driver_on=False)
    tau = cfg.L / cfg.r_coil
    assert s.truth.i == pytest.approx(i0 * np.exp(-15.6e-3 / tau), rel=2e-3)


def test_advance_api_and_errors():
    cfg = PlantConfig()
    plant = Plant(cfg)
    s = plant.advance(cfg.i_rest, 0.2e-3)
    assert s.t == pytest.approx(0.2e-3) and plant.t == pytest.approx(0.2e-3)
    assert s.sensors.x == s.truth.x and s.sensors.p2 == s.truth.p2 and s.sensors.ps == cfg.ps
    assert s.sensors.i == s.truth.i
    with pytest.raises(ValueError, match="period_s: expected an integer multiple of h"):
        plant.advance(1.0, 15e-6)
    with pytest.raises(ValueError, match="i_demand: expected a finite current"):
        plant.advance(float("nan"), 1e-3)
    with pytest.raises(ValueError):
        plant.state[0] = 1.0  # read-only view
    plant.advance(1.5, 10e-3)
    plant.reset()
    assert plant.t == 0.0 and plant.truth().x == 0.0 and plant.truth().xv == cfg.xv_rest


def test_user_tables_of_other_lengths_run():
    cfg = PlantConfig(Af_table=((0.85e-3, 1.0e-3, 1.6e-3), (0.0, 0.4e-6, 2.5e-6)),
                      Ad_table=((0.0, 0.7e-3), (2.5e-6, 0.0)),
                      f0_table=((0.0, 4e-3, 8e-3, 12e-3, 14e-3), (250.0, 1200.0, 1500.0, 1400.0, 1400.0)),
                      fc_table=((0.0, 12e-3), (200.0, 1100.0)))
    plant = Plant(cfg)
    r = plant.simulate(lambda t: cfg.i_rest if t < 0.01 else (1.5 if t < 0.15 else 0.5), 0.35, 1e-3)
    assert np.all(np.isfinite(r.truth))
    assert r.col("x").max() > 3e-3 and r.col("x")[-1] < r.col("x").max()


def test_supply_pressure_fault_changes_flow_and_sensor():
    cfg = PlantConfig()
    nominal, low = Plant(cfg), Plant(cfg)
    low.set_supply_pressure(3.0e6)
    a = nominal.advance(1.5, 20e-3)
    b = low.advance(1.5, 20e-3)
    assert b.sensors.ps == 3.0e6 and a.sensors.ps == cfg.ps
    assert 0 < b.truth.q1 < a.truth.q1  # less drop across the filling orifice
    with pytest.raises(ValueError, match="ps: expected a finite pressure"):
        low.set_supply_pressure(-1.0)
    low.reset()
    assert low.supply_pressure == cfg.ps
