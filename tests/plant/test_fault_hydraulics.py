"""Hydraulic faults (docs/faults.md 2): supply step and ramp, air in the line, chamber leak, blocked line."""

import numpy as np
import pytest

from plant_emulator import kernel as K
from plant_emulator.config import PlantConfig
from plant_emulator.faults import FaultKind, FaultSpec
from plant_emulator.pipeline import stored_volume
from plant_emulator.plant import Plant

H = 10e-6
T4 = 0.949598  # the four-mode line stores Cl*T4*p at steady pressure (docs/departures.md D11)


def _orifice(cfg: PlantConfig, area: float, drop: float) -> float:
    """Eq. (3): Cd*A*sqrt(2/rho)*sgn(drop)*sqrt(|drop|)."""
    return cfg.Cd * area * np.sqrt(2.0 / cfg.rho0) * np.sign(drop) * np.sqrt(abs(drop))


# ----------------------------------------------------------------------------------- supply
def test_supply_step_is_the_old_set_supply_pressure():
    cfg = PlantConfig()
    a, b = Plant(cfg), Plant(cfg)
    a.set_supply_pressure(3.0e6)
    b.inject(FaultSpec(FaultKind.SUPPLY_STEP, magnitude=3.0e6))
    for _ in range(30):
        sa, sb = a.advance(1.5, 1e-3), b.advance(1.5, 1e-3)
    assert sa == sb and sb.sensors.ps == 3.0e6
    assert [f.spec.kind for f in a.active_faults] == [FaultKind.SUPPLY_STEP]
    a.set_supply_pressure(cfg.ps)  # the nominal value clears the fault
    assert a.active_faults == () and a.supply_pressure == cfg.ps


def test_supply_ramp_falls_at_its_rate_and_reaches_its_floor_at_the_stated_time():
    cfg = PlantConfig()
    plant = Plant(cfg)
    plant.advance(cfg.i_rest, 0.1)
    floor, rate = 3.2e6, 12e6  # 1.8 MPa at 12 MPa/s: the floor at t0 + 0.15 s
    plant.inject(FaultSpec(FaultKind.SUPPLY_RAMP, magnitude=floor, rate=rate))
    t0, t_floor = plant.t, plant.t + (cfg.ps - floor) / rate
    reached = None
    while plant.t < t_floor + 0.05:  # frames of 1 ms, and of one step h around t_floor
        s = plant.advance(cfg.i_rest, H if abs(plant.t - t_floor) < 2e-3 else 1e-3)
        expected = max(cfg.ps - rate * (s.t - t0), floor)
        assert s.sensors.ps == pytest.approx(expected, abs=1e-3)
        if reached is None and s.sensors.ps == floor:
            reached = s.t
    assert t_floor <= reached <= t_floor + H + 1e-12
    assert plant.supply_pressure == floor
    plant.clear(FaultKind.SUPPLY_RAMP)  # cleared: the supply is back (a step)
    assert plant.supply_pressure == cfg.ps and plant.advance(cfg.i_rest, 1e-3).sensors.ps == cfg.ps


def test_supply_ramp_feeds_the_orifice_law():
    """With the spool jammed open, q1 follows Cd*Af*sqrt(2*(ps(t) - p1)/rho) as ps falls."""
    cfg = PlantConfig(V0=10.0)  # a huge chamber: the valve keeps filling
    plant = Plant(cfg)
    xv = 1.3e-3
    plant.inject(FaultSpec(FaultKind.SPOOL_STUCK, magnitude=xv))
    plant.inject(FaultSpec(FaultKind.SUPPLY_RAMP, magnitude=1.0e6, rate=20e6))
    area = np.interp(xv, *cfg.Af_table)
    for _ in range(200):
        s = plant.advance(cfg.i_rest, 1e-3)
        ps = plant.supply_pressure
        assert s.truth.q1 == pytest.approx(_orifice(cfg, area, ps - s.truth.p1), rel=1e-9)
    assert ps == 1.0e6


# ----------------------------------------------------------------------------------- air
def _mode_frequencies(lin: np.ndarray, h: float, w_nu: float) -> np.ndarray:
    """Undamped frequencies of the discrete line table's modes: sqrt(Im(s)^2 + (4 w_nu)^2)."""
    out = []
    for row in lin:
        lam = np.linalg.eigvals(np.array([[row[K.L_FPP], row[K.L_FPE]], [row[K.L_FEP], row[K.L_FEE]]]))
        s = np.log(lam[0]) / h
        out.append(np.hypot(s.imag, 4.0 * w_nu))
    return np.array(out)


@pytest.mark.parametrize("beta_air", (300e6, 150e6, 75e6, 20e6))
def test_air_lowers_the_line_modes_as_sqrt_beta(beta_air):
    cfg = PlantConfig.from_preset("sr")
    plant = Plant(cfg)
    nominal = _mode_frequencies(plant._lin, H, cfg.w_nu)
    np.testing.assert_allclose(nominal, cfg.w_modes, rtol=1e-9)
    plant.inject(FaultSpec(FaultKind.AIR_IN_LINE, magnitude=beta_air))
    aired = _mode_frequencies(plant._lin, H, cfg.w_nu)
    np.testing.assert_allclose(aired / nominal, np.sqrt(beta_air / cfg.beta_e), rtol=1e-9)
    assert aired[0] == pytest.approx(np.pi * np.sqrt(beta_air / cfg.rho0) / (2 * cfg.l), rel=1e-9)
    plant.clear(FaultKind.AIR_IN_LINE)
    np.testing.assert_array_equal(plant._lin, plant._packed.lin)


def _ring_frequency(cfg: PlantConfig, beta_air: float | None) -> tuple[float, float]:
    """Valve snapped shut after a short fill, piston held: the frequency of p1's ring [rad/s]."""
    plant = Plant(cfg)
    if beta_air:
        plant.inject(FaultSpec(FaultKind.AIR_IN_LINE, magnitude=beta_air))
    plant.inject(FaultSpec(FaultKind.SPOOL_STUCK, magnitude=0.92e-3))
    plant.advance(cfg.i_rest, 1e-3)
    plant.inject(FaultSpec(FaultKind.SPOOL_STUCK, magnitude=cfg.xv_rest))  # dead zone: q1 = 0
    n = 3000
    p1, x = np.empty(n), np.empty(n)
    for k in range(n):
        s = plant.advance(cfg.i_rest, H)
        p1[k], x[k] = s.truth.p1, s.truth.x
    y = p1 - np.polyval(np.polyfit(np.arange(n), p1, 1), np.arange(n))
    spectrum = np.abs(np.fft.rfft(y * np.hanning(n), 1 << 20))
    w = 2 * np.pi * np.fft.rfftfreq(1 << 20, H)
    return float(w[np.argmax(spectrum[1:]) + 1]), float(x.max())


def test_air_moves_the_line_chamber_resonance_to_the_flexible_figure():
    """docs/model.md 4.1: 4498 rad/s for the short rigid line, 1807 rad/s for the short flexible one."""
    cfg = PlantConfig.from_preset("sr")
    w_rigid, x_rigid = _ring_frequency(cfg, None)
    w_air, x_air = _ring_frequency(cfg, 75e6)
    assert x_rigid == 0.0 and x_air == 0.0  # the piston stays blocked on its stop
    assert w_rigid == pytest.approx(4498.0, rel=0.01)
    assert w_air == pytest.approx(1807.0, rel=0.01)


def test_air_keeps_the_pressures_and_the_oil_balance_of_the_new_line():
    cfg = PlantConfig.from_preset("sr")
    plant = Plant(cfg)
    for _ in range(60):
        plant.advance(1.5, 1e-3)
    before, truth = plant.state.copy(), plant.truth()
    plant.inject(FaultSpec(FaultKind.AIR_IN_LINE, magnitude=75e6))
    np.testing.assert_array_equal(plant.state, before)  # modal pressures and flows carried over
    assert plant.truth() == truth
    q1_0, q2_0, _ = plant.volume_integrals
    aired = cfg.with_(beta_e=75e6)
    throughput = 0.0
    for _ in range(1000):
        s = plant.advance(0.6 if plant.t < 0.1 else 1.5, 1e-4)
        throughput += abs(s.truth.q2) * 1e-4
    q1_1, q2_1, _ = plant.volume_integrals
    # from the switch on, the line's oil balance holds with the new compliance (the tolerance of
    # test_plant.test_oil_volume_conservation)
    stored = stored_volume(aired, plant.state[K.S_Z:]) - stored_volume(aired, before[K.S_Z:])
    assert abs(stored) > 5e-4 * throughput
    assert abs((q1_1 - q1_0) - (q2_1 - q2_0) - stored) < 1e-4 * throughput


# ----------------------------------------------------------------------------------- leak
@pytest.mark.parametrize("name,area,tol", (("sr", 0.05e-6, 2e-4), ("lf", 0.12e-6, 2e-2)))
def test_leak_empties_a_held_chamber_by_the_orifice_law(name, area, tol):
    """Piston on its stop, valve closed: (V0/beta + Cl*T4) dp2/dt = -Cd*A*sqrt(2 p2/rho).

    So sqrt(p2) falls linearly: sqrt(p2(t)) = sqrt(p2(0)) - K t / (2 C). The line rings around
    that (its first mode is excited by the leak's onset): 0.02% for the short rigid line; the long
    flexible one (transit time 4.4 ms, docs/model.md 4.1) lets the chamber fall faster for the first
    milliseconds, 1.5% of p2 at most.
    """
    cfg = PlantConfig.from_preset(name)
    plant = Plant(cfg)
    plant.inject(FaultSpec(FaultKind.CHAMBER_LEAK, magnitude=area))
    k_leak = cfg.Cd * area * np.sqrt(2.0 / cfg.rho0)
    c = cfg.V0 / cfg.beta + cfg.Cl * T4
    p_start = plant.truth().p2
    t, p2, x = [], [], []
    for _ in range(100):
        s = plant.advance(cfg.i_rest, 1e-3)
        t.append(s.t), p2.append(s.truth.p2), x.append(s.truth.x)
    t, p2 = np.array(t), np.array(p2)
    expected = (np.sqrt(p_start) - k_leak * t / (2 * c)) ** 2
    assert p2[-1] < 0.5 * p_start   # it really empties
    assert max(x) == 0.0            # held on the stop
    np.testing.assert_allclose(p2, expected, rtol=0, atol=tol * p_start)
    # the oil lost through the leak is the oil the chamber and line no longer store
    assert plant.leak_volume == pytest.approx(c * (p_start - p2[-1]), rel=tol)


def test_leak_flow_is_the_orifice_law_at_the_chamber_pressure_of_each_step():
    """Backward Euler: the step's leak flow is Cd*A*sqrt(2*(p2 - p0)/rho) at the step's new p2."""
    cfg = PlantConfig.from_preset("sr")
    plant = Plant(cfg)
    area = 0.02e-6
    plant.inject(FaultSpec(FaultKind.CHAMBER_LEAK, magnitude=area))
    for _ in range(300):
        before = plant.leak_volume
        p2 = plant.advance(1.3 if plant.t < 1e-3 else cfg.i_rest, H).truth.p2
        assert (plant.leak_volume - before) / H == pytest.approx(_orifice(cfg, area, p2 - cfg.p0), rel=1e-9)


def test_leak_drains_to_tank_pressure():
    cfg = PlantConfig.from_preset("sr")
    plant = Plant(cfg)
    plant.inject(FaultSpec(FaultKind.CHAMBER_LEAK, magnitude=2e-6))  # a big hole
    r = plant.simulate(lambda t: cfg.i_rest, 0.5, 1e-3)
    p2 = r.col("p2")
    # the line's ringing undershoots the tank by a few hundred Pa (no cavitation in the model)
    assert p2.min() > cfg.p0 - 1e3 and abs(p2[-1] - cfg.p0) < 1.0


# ----------------------------------------------------------------------------------- blocked line
def test_blocked_line_isolates_the_chamber_while_p1_follows_the_valve():
    cfg = PlantConfig.from_preset("sr")
    plant = Plant(cfg)
    for _ in range(80):
        plant.advance(1.4, 1e-3)
    for _ in range(100):
        plant.advance(cfg.i_rest, 1e-3)  # the piston sticks mid-stroke
    held = plant.truth()
    assert held.x > 2e-3 and held.v == 0.0
    plant.inject(FaultSpec(FaultKind.LINE_BLOCKED, magnitude=1e-6))
    assert plant.blocked_line_pressure == held.p2
    for demand, target in ((1.6, cfg.ps), (0.3, cfg.p0), (1.5, cfg.ps)):
        for _ in range(150):
            s = plant.advance(demand, 1e-3)
            assert s.truth.q2 == 0.0 and s.truth.p2 == held.p2 and s.truth.x == held.x
        assert s.truth.p1 == pytest.approx(target, abs=0.002 * cfg.ps)
        assert plant.blocked_line_pressure == pytest.approx(target, abs=0.002 * cfg.ps)


def test_blocked_line_oil_fills_only_the_line_and_the_trapped_volume():
    cfg = PlantConfig.from_preset("lf")
    plant = Plant(cfg)
    vb = 2e-6
    plant.inject(FaultSpec(FaultKind.LINE_BLOCKED, magnitude=vb))
    z0, pl0 = plant.state[K.S_Z:].copy(), plant.blocked_line_pressure
    q2_0 = plant.volume_integrals[1]
    for _ in range(200):
        plant.advance(1.5 if plant.t < 0.1 else 0.5, 1e-3)
    q1, q2, _ = plant.volume_integrals
    assert q2 == q2_0  # nothing reached the chamber
    line = stored_volume(cfg, plant.state[K.S_Z:]) - stored_volume(cfg, z0)
    trapped = vb / cfg.beta * (plant.blocked_line_pressure - pl0)
    assert abs(line) > 1e-10
    assert q1 == pytest.approx(line + trapped, rel=1e-4)


def test_clearing_a_blockage_merges_the_trapped_oil_into_the_chamber():
    cfg = PlantConfig.from_preset("sr")
    plant = Plant(cfg)
    vb = 1e-6
    plant.inject(FaultSpec(FaultKind.LINE_BLOCKED, magnitude=vb))
    for _ in range(50):
        plant.advance(1.6, 1e-3)
    p_l, p2 = plant.blocked_line_pressure, plant.truth().p2
    assert p_l > 4e6
    plant.clear(FaultKind.LINE_BLOCKED)
    v_ch = cfg.V0 + cfg.A * plant.truth().x
    assert plant.truth().p2 == pytest.approx((vb * p_l + v_ch * p2) / (vb + v_ch), rel=1e-12)
    assert plant.blocked_line_pressure is None
    r = plant.simulate(lambda t: 1.6, plant.t + 0.1, 1e-3)
    assert r.col("x")[-1] > 1e-3  # the line is open again: the clutch opens
