"""The enhanced law sample by sample: each lever against the physics it inverts (soft_ecu.enhanced)."""

import math

import numpy as np
import pytest

from soft_ecu import control_layout as CL
from soft_ecu import enhanced_law as L
from soft_ecu.controller import SIGNAL_NAMES
from soft_ecu.design_model import DesignModel, interp_clamped
from soft_ecu.ecu_logic import ClutchEcu, ShiftCommand, shift_trajectory
from soft_ecu.enhanced import EnhancedController, EnhancedSample, EnhancedTuning, enhanced_gains
from soft_ecu.gains import Gains

TR = 1e-4


def _rows(x, v, a=0.0, n=400):
    """Reference rows of a constant-acceleration motion through x (t = 0 at row 0)."""
    t = np.arange(n) * TR
    return np.column_stack([x + v * t + a * t * t / 2, v + a * t, np.full(n, a), np.zeros(n)])


def _f0(d, x):
    return interp_clamped(*d.f0_table, x)


def _fc(d, x):
    return interp_clamped(*d.fc_table, x)


def test_at_rest_on_the_reference_it_outputs_the_dead_zone_centre():
    d = DesignModel.for_preset_numbers("lf")
    c = EnhancedController(d, 2e-4)
    assert c.i_out == d.i_rest
    i = c.step(0.0, d.f_bar(0.0) / d.A, 5e6, 0.0)
    assert i == d.i_rest and c.signals.q_ref == 0.0 and not c.signals.saturated
    assert c.signals.branch == 0.0 and c.signals.f_spring == pytest.approx(d.f_bar(0.0))


def test_signals_carry_the_paper_names_first_then_the_extras():
    c = EnhancedController(DesignModel(), 1e-3)
    c.step(2e-3, 1.5e6, 5e6, 2.1e-3, 0.01, 0.5, 10.0)
    snap = c.signals.snapshot()
    assert isinstance(snap, EnhancedSample) and snap._fields[:len(SIGNAL_NAMES)] == SIGNAL_NAMES
    assert {"q_ff", "branch", "f_spring", "z_int", "xv_ref", "f_flow", "p2_ff"} <= set(snap._fields)
    assert snap.x_tilde == pytest.approx(2e-3 - 2.1e-3) and isinstance(snap.saturated, bool)
    c.step(0.0, 1e6, 5e6, 0.0)  # the snapshot is a copy; the live holder follows the next sample
    assert snap.x_tilde != c.signals.x_tilde


@pytest.mark.parametrize("v, branch", [(0.02, "f0"), (-0.02, "fc")])
def test_spring_force_is_taken_on_the_branch_of_the_motion(v, branch):
    d = DesignModel()
    c = EnhancedController(d, 2e-4)
    x = 5.5e-3
    c.step_at(_rows(x, v), 0, x, 2e6, 5e6)
    want = _f0(d, x) if branch == "f0" else _fc(d, x)
    assert c.signals.f_spring == pytest.approx(want, rel=1e-9)
    assert abs(c.signals.branch) == pytest.approx(1.0)
    off = EnhancedController(d, 2e-4, tuning=EnhancedTuning(hysteresis_branch=False))
    off.step_at(_rows(x, v), 0, x, 2e6, 5e6)
    assert off.signals.f_spring == pytest.approx(d.f_bar(x))


def test_feed_forward_flow_is_the_volume_the_piston_and_both_compliances_take():
    """Constant velocity on a straight segment of f0: q_ff = A v + (Vc/beta + Cl) df0/dx v / A."""
    d = DesignModel.for_preset_numbers("lf")
    x, v = 2.2e-3, 0.03  # the window (6 ms preview + Ts) stays inside the 2-3 mm segment of the tables
    c = EnhancedController(d, 2e-4)
    c.step_at(_rows(x, v), 0, x, 2e6, 5e6)
    slope = (_f0(d, 3e-3) - _f0(d, 2e-3)) / 1e-3
    x_mid = x + v * (6e-3 + 1e-4)
    expect = d.A * v + ((d.V0 + d.A * x_mid) / d.beta + d.Cl) * slope * v / d.A
    assert c.signals.q_ff == pytest.approx(expect, rel=1e-6)
    assert c.signals.xi == pytest.approx(slope * v / d.A, rel=1e-6)
    no_cl = EnhancedController(d, 2e-4, tuning=EnhancedTuning(line_compliance=False))
    no_cl.step_at(_rows(x, v), 0, x, 2e6, 5e6)
    assert c.signals.q_ff - no_cl.signals.q_ff == pytest.approx(d.Cl * slope * v / d.A, rel=1e-6)


def test_feed_forward_looks_ahead_by_the_preview():
    d = DesignModel()
    rows = np.zeros((400, 4))
    rows[100:, 1] = 0.02  # the reference starts moving at row 100 (10 ms)
    rows[100:, 0] = 0.02 * np.arange(300) * TR
    flat = rows
    c = EnhancedController(d, 1e-4, tuning=EnhancedTuning(preview=5e-3))
    c.step_at(flat, 48, 0.0, 1e6, 5e6)  # window [k*Tr + 5 ms, +Tr] = [9.8, 9.9] ms: still at rest
    assert c.signals.q_ff == 0.0
    c.step_at(flat, 51, 0.0, 1e6, 5e6)  # [10.1, 10.2] ms: moving
    assert c.signals.q_ff > 0.9 * d.A * 0.02


def test_feed_forward_is_averaged_over_the_coming_interval():
    """A velocity step inside the interval: the average, not the value at its start."""
    d = DesignModel()
    rows = np.zeros((400, 4))
    rows[150:, 1] = 0.02
    rows[150:, 0] = 0.02 * np.arange(250) * TR
    Ts = 10e-3
    tuning = EnhancedTuning(preview=0.0, hysteresis_branch=False, line_compliance=False)
    c = EnhancedController(d, Ts, tuning=tuning)
    c.step_at(rows, 100, 0.0, 1e6, 5e6)  # [10, 20] ms, moving from 15 ms
    x2 = 0.02 * 5e-3
    dP = (d.f_bar(x2) + d.b * 0.02 - d.f_bar(0.0)) / d.A  # where the window ends minus where it starts
    expect = (d.A * x2 + (d.V0 + d.A * x2 / 2) / d.beta * dP) / Ts
    assert c.signals.q_ff == pytest.approx(expect, rel=1e-9)
    point = EnhancedController(d, Ts, tuning=tuning.with_(interval_average=False))
    point.step_at(rows, 100, 0.0, 1e6, 5e6)
    assert point.signals.q_ff == 0.0


@pytest.mark.parametrize("q_sign", [1, -1])
def test_commanded_current_balances_the_spool_with_its_flow_force(q_sign):
    """docs/model.md 2.3 at rest: Kf i = F0 + k xv - FB(xv), FB = -/+ KB A(xv) dp, at the xv asked for."""
    d = DesignModel.for_preset_numbers("sr")
    c = EnhancedController(d, 2e-4)
    x, p2 = 4e-3, 2.0e6
    x_ref = x + q_sign * 0.1e-3  # behind (fill) or ahead (dump) of the reference
    c.step_at(_rows(x_ref, 0.0), 0, x, p2, 5e6)
    s = c.signals
    assert not s.saturated and s.q_ref * q_sign > 0
    dp = (5e6 - s.p1_est) if q_sign > 0 else s.p1_est
    area = interp_clamped(*(d.Af_table if q_sign > 0 else d.Ad_table), s.xv_ref)
    assert d.Kq * area * math.sqrt(dp) == pytest.approx(abs(s.q_ref), rel=1e-9)  # the orifice passes q*
    fb = -d.KB * area * dp if q_sign > 0 else d.KB * area * dp
    assert d.Kf * s.i_ref == pytest.approx(d.F0 + d.k * s.xv_ref - fb, rel=1e-12)
    assert s.f_flow == pytest.approx(-fb)
    plain = EnhancedController(d, 2e-4, tuning=EnhancedTuning(flow_force=False))
    plain.step_at(_rows(x_ref, 0.0), 0, x, p2, 5e6)
    assert d.Kf * plain.signals.i_ref == pytest.approx(d.F0 + d.k * plain.signals.xv_ref, rel=1e-12)


def test_saturated_inversion_outputs_the_current_limits():
    d = DesignModel()
    c = EnhancedController(d, 2e-4)
    assert c.step(0.0, 3e6, 3.1e6, 8e-3) == d.i_max and c.signals.saturated
    assert c.step(8e-3, 0.5e6, 5e6, 0.0) == 0.0 and c.signals.saturated


def test_integrators_learn_per_branch_only_while_the_reference_moves():
    d = DesignModel()
    c = EnhancedController(d, 1e-3)
    x = 5e-3
    p2 = _f0(d, x) / d.A
    for _ in range(20):  # moving forward, the piston 0.1 mm behind: the opening integrator grows
        c.step_at(_rows(x, 0.02), 0, x - 0.1e-4, p2, 5e6)
    z_open, z_close = c.state[L.S_INT_OPEN], c.state[L.S_INT_CLOSE]
    assert z_open > 0 and z_close == pytest.approx(0.0, abs=1e-9 * z_open)
    for _ in range(20):  # reference at rest: both frozen
        c.step(x - 0.1e-4, p2, 5e6, x)
    assert c.state[L.S_INT_OPEN] == z_open
    for _ in range(20):  # moving back, the piston behind again (above the reference): closing integrator falls
        c.step_at(_rows(x, -0.02), 0, x + 0.1e-4, p2, 5e6)
    assert c.state[L.S_INT_CLOSE] < 0 and c.state[L.S_INT_OPEN] == pytest.approx(z_open)
    c.reset()
    assert not c.state[L.S_INT_OPEN] and not c.state[L.S_INT_CLOSE]


def test_integrators_freeze_after_a_saturated_sample():
    d = DesignModel()
    c = EnhancedController(d, 1e-3)
    rows = _rows(8e-3, 0.02)
    c.step_at(rows, 0, 0.0, 3e6, 3.1e6)  # far behind, no pressure margin: saturated
    assert c.signals.saturated
    z = c.state[L.S_INT_OPEN]
    c.step_at(rows, 0, 0.0, 3e6, 3.1e6)
    assert c.state[L.S_INT_OPEN] == z


def test_computation_delay_outputs_the_previous_sample_and_looks_one_sample_further():
    d = DesignModel.for_preset_numbers("sr")
    rows = _rows(2e-3, 0.03, 1.0)
    plain, delayed = EnhancedController(d, 10e-3), EnhancedController(d, 10e-3, computation_delay=True)
    assert delayed.step_at(rows, 0, 2e-3, 1.5e6, 5e6) == d.i_rest
    first = delayed.signals.i_ref
    assert delayed.step_at(rows, 100, 2e-3, 1.5e6, 5e6) == first
    plain.step_at(rows, 100, 2e-3, 1.5e6, 5e6)
    assert delayed.signals.q_ff > plain.signals.q_ff  # accelerating: the later window needs more flow


def test_rest_dead_band_leaves_the_valve_closed_on_small_pressure_errors():
    d = DesignModel()
    c = EnhancedController(d, 2e-4)
    p_rest = d.f_bar(0.0) / d.A
    assert c.step(0.0, p_rest + 20e3, 5e6, 0.0) == d.i_rest  # inside half the band: held
    assert c.step(0.0, p_rest + 40e3, 5e6, 0.0) == d.i_rest  # held until the full band
    assert c.step(0.0, p_rest + 60e3, 5e6, 0.0) < d.i_d  # beyond it: dump
    assert c.step(0.0, p_rest + 40e3, 5e6, 0.0) < d.i_d  # and re-enter only below half of it
    off = EnhancedController(d, 2e-4, tuning=EnhancedTuning(rest_deadband=0.0))
    assert off.step(0.0, p_rest + 20e3, 5e6, 0.0) < d.i_d


def test_without_rows_the_look_ahead_extrapolates_the_sample():
    d = DesignModel()
    a, b = EnhancedController(d, 1e-3), EnhancedController(d, 1e-3)
    i = a.step(3e-3, 1.8e6, 5e6, 3.1e-3, 0.02, 0.5, 0.0)
    t = np.arange(200) * TR
    rows = np.column_stack([3.1e-3 + 0.02 * t + 0.25 * t * t, 0.02 + 0.5 * t, np.full(200, 0.5), np.zeros(200)])
    assert b.step_at(rows, 0, 3e-3, 1.8e6, 5e6) == pytest.approx(i, rel=1e-9)


def test_default_gains_follow_the_enhanced_rule():
    for name, Ts, w_x in (("lf", 2e-4, 358.4985 / 3), ("sr", 10e-3, 40.0), ("sr", 2e-4, 250.0), ("lr", 2e-3, 200.0)):
        d = DesignModel.for_preset_numbers(name)
        g = enhanced_gains(d, Ts)
        assert g.w_x == pytest.approx(w_x, rel=1e-6) and g.kp == pytest.approx(2 * w_x, rel=1e-6)
        assert g.kx == pytest.approx(g.w_x * (d.k_h0 + d.b * g.kp) / g.kp, rel=1e-12)
        p = EnhancedController(d, Ts).packed.p
        assert p[int(p[CL.P_LAW_OFF]) + L.E_KI] == pytest.approx(min(0.8 * w_x, 40.0) * g.kx)


@pytest.mark.parametrize("field, value", [("preview", -1e-3), ("v_branch", 0.0), ("w_i_ratio", math.nan),
                                          ("flow_force", 1), ("gains", (1.0, 2.0)), ("rest_deadband", -1.0)])
def test_tuning_validation_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        EnhancedTuning(**{field: value})


def test_ecu_selects_the_law_by_name():
    d = DesignModel()
    assert ClutchEcu(d, 1e-3).controller.law.name == "paper"
    ecu = ClutchEcu(d, 1e-3, controller="enhanced", gains=Gains(kx=1e6, kp=200.0, w_x=50.0))
    assert ecu.controller.law.name == "enhanced" and ecu.controller.gains.kp == 200.0
    assert ecu.controller.packed.p[CL.P_LAW] == CL.LAW_ENHANCED  # one kernel, dispatched by law id
    with pytest.raises(ValueError, match="controller"):
        ClutchEcu(d, 1e-3, controller="pid")
    with pytest.raises(ValueError, match="tuning"):
        ClutchEcu(d, 1e-3, tuning=EnhancedTuning())


def test_ecu_feeds_the_shift_rows_to_the_law():
    """Inside a shift the ECU passes the reference rows: the law sees the motion before it starts."""
    d = DesignModel()
    ecu = ClutchEcu(d, 1e-3, controller="enhanced")
    ecu.sample(0.0, 0.0, d.f_bar(0.0) / d.A, 5e6)
    ecu.request(ShiftCommand.FULL_SHIFT, 0.7, 1)
    ecu.sample(1e-3, 0.0, d.f_bar(0.0) / d.A, 5e6)
    rows = shift_trajectory(ShiftCommand.FULL_SHIFT, 0.7, 0.0).xvaj
    alone = EnhancedController(d, 1e-3)
    alone.step_at(rows, 0, 0.0, d.f_bar(0.0) / d.A, 5e6)
    assert ecu.controller.signals.q_ff == alone.signals.q_ff > 0
