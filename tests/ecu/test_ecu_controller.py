"""Per-sample control law (docs/model.md 7.7), delay option and sampling checks."""

import math

import numpy as np
import pytest

from soft_ecu.controller import SIGNAL_NAMES, ClutchController, ControllerSample, check_sampling_time
from soft_ecu.design_model import DesignModel
from soft_ecu.gains import Gains, design_gains
from soft_ecu.valve_inversion import ValveInverter


def _inputs(n, seed=1):
    rng = np.random.default_rng(seed)
    return [(rng.uniform(0, 10e-3), rng.uniform(0.2e6, 3e6), rng.uniform(4.5e6, 5.5e6),
             rng.uniform(0, 10e-3), rng.uniform(-0.05, 0.05), rng.uniform(-5, 5), rng.uniform(-500, 500))
            for _ in range(n)]


def test_rest_outputs_dead_zone_centre():
    d = DesignModel()
    c = ClutchController(d, 2e-4)
    assert c.i_rest == d.i_rest and c.i_out == d.i_rest
    i = c.step(0.0, d.f_bar(0.0) / d.A, 5e6, 0.0, 0.0, 0.0, 0.0)
    assert i == d.i_rest and c.signals.q_ref == 0.0 and not c.signals.saturated


def test_signals_follow_the_algorithm_of_7_7():
    d = DesignModel.for_preset_numbers("lr")
    g = design_gains(d, 2e-3)
    c = ClutchController(d, 2e-3)
    assert c.gains == g
    x, p2, ps, xr, vr, ar, jr = 5.3e-3, 2.1e6, 4.9e6, 5.0e-3, 0.02, 1.5, 80.0
    i = c.step(x, p2, ps, xr, vr, ar, jr)
    xt = x - xr
    p2r = (d.f_bar(x) + d.b * vr + d.m * ar - g.kx * xt) / d.A
    vc = d.V0 + d.A * x
    xi = (d.df_bar(x) * vr + d.b * ar + d.m * jr) / d.A
    q = d.A * vr - g.kp * vc / d.beta * (p2 - p2r) + vc / d.beta * xi
    p1 = p2 + d.Rl * q
    i_exp, sat = ValveInverter(d).invert(q, p1, ps)
    snap = c.signals.snapshot()
    assert isinstance(snap, ControllerSample) and snap._fields == SIGNAL_NAMES
    expected = dict(x_ref=xr, v_ref=vr, a_ref=ar, j_ref=jr, x_tilde=xt, p2_ref=p2r, p2_tilde=p2 - p2r, xi=xi,
                    q_ref=q, p1_est=p1, i_ref=i_exp, i_out=i_exp, saturated=sat)
    for name, val in expected.items():
        assert getattr(snap, name) == pytest.approx(val, rel=1e-12, abs=1e-300), name
    assert i == i_exp
    # the snapshot is a copy; the live holder changes at the next step
    c.step(0.0, 1e6, 5e6, 0.0)
    assert snap.x_tilde == pytest.approx(xt) and c.signals.x_tilde == 0.0


def test_position_error_drives_the_current_the_right_way():
    d = DesignModel()
    c = ClutchController(d, 2e-4)
    p2 = d.f_bar(4e-3) / d.A
    assert c.step(4e-3, p2, 5e6, 5e-3) > d.i_f  # behind the reference: fill
    assert c.step(4e-3, p2, 5e6, 3e-3) < d.i_d  # ahead of it: dump


def test_computation_delay_shifts_output_by_one_sample():
    d = DesignModel.for_preset_numbers("sf")
    plain = ClutchController(d, 5e-3)
    delayed = ClutchController(d, 5e-3, computation_delay=True)
    seq = _inputs(50)
    out_plain = [plain.step(*u) for u in seq]
    out_delayed = []
    for u in seq:
        out_delayed.append(delayed.step(*u))
        assert delayed.signals.i_ref == plain.step(*u)  # same computation, only the output differs
        assert delayed.signals.i_out == out_delayed[-1]
    assert out_delayed[0] == d.i_rest
    assert out_delayed[1:] == out_plain[:-1]
    assert len(set(out_plain)) > 10  # the sequence is not trivial
    delayed.reset()
    assert delayed.step(*seq[5]) == d.i_rest


def test_custom_gains_are_used():
    d = DesignModel()
    g = Gains(kx=1e6, kp=50.0, w_x=40.0)
    c = ClutchController(d, 1e-3, gains=g)
    c.step(3e-3, 1e6, 5e6, 2e-3)
    assert c.signals.p2_ref == pytest.approx((d.f_bar(3e-3) - 1e6 * 1e-3) / d.A)
    with pytest.raises(ValueError, match="`gains`"):
        ClutchController(d, 1e-3, gains=(1e6, 50.0))


@pytest.mark.parametrize("bad", [0.0, -1e-3, math.nan, math.inf])
def test_controller_rejects_bad_sampling_time(bad):
    with pytest.raises(ValueError, match="`Ts`"):
        ClutchController(DesignModel(), bad)


@pytest.mark.parametrize("Ts, h, n", [(2e-4, 1e-5, 20), (2e-3, 1e-5, 200), (5e-3, 1e-5, 500), (1e-2, 1e-5, 1000),
                                       (3 * 0.1e-3, 1e-4, 3), (1e-5, 1e-5, 1), (0.0002, 0.00001, 20)])
def test_check_sampling_time_accepts_multiples(Ts, h, n):
    assert check_sampling_time(Ts, h) == n


@pytest.mark.parametrize("Ts, h", [(1.5e-5, 1e-5), (2e-4 * (1 + 1e-7), 1e-5), (5e-6, 1e-5), (2.5e-4, 1e-4)])
def test_check_sampling_time_rejects_non_multiples(Ts, h):
    with pytest.raises(ValueError, match="`Ts`"):
        check_sampling_time(Ts, h)


def test_check_sampling_time_validates_both_arguments():
    with pytest.raises(ValueError, match="`Ts`"):
        check_sampling_time(math.nan, 1e-5)
    with pytest.raises(ValueError, match="`h`"):
        check_sampling_time(2e-4, 0.0)
