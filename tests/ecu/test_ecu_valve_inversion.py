"""Valve inversion (docs/model.md 7.4) against the forward reduced flow law (10)."""

import math

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from soft_ecu.design_model import DesignModel
from soft_ecu.reduced_model import ReducedModel
from soft_ecu.valve_inversion import DELTA_MIN, Q_EPS, ValveInverter

DESIGNS = {name: DesignModel.for_preset_numbers(name) for name in ("sr", "lf")}


@settings(max_examples=200, deadline=None)
@given(q=st.floats(2e-9, 1.2e-4), p2=st.floats(0.0, 3.5e6), ps=st.floats(4.0e6, 6.0e6), name=st.sampled_from(["sr", "lf"]))
def test_filling_round_trip(q, p2, ps, name):
    d = DESIGNS[name]
    inv = ValveInverter(d)
    p1 = p2 + d.Rl * q
    assume(ps - p1 > DELTA_MIN)
    i, sat = inv.invert(q, p1, ps)
    assume(not sat)
    assert d.i_f < i <= d.current_for_spool(d.xv_max) + 1e-12
    assert inv.flow(i, p1, ps) == pytest.approx(q, rel=1e-9)
    # with the steady-state line of the reduced model the requested flow is delivered exactly
    assert ReducedModel(d, ps).flow(i, p2)[0] == pytest.approx(q, rel=1e-9)


@settings(max_examples=200, deadline=None)
@given(q=st.floats(-1.2e-4, -2e-9), p2=st.floats(1e5, 3.5e6), name=st.sampled_from(["sr", "lf"]))
def test_dumping_round_trip(q, p2, name):
    d = DESIGNS[name]
    inv = ValveInverter(d)
    p1 = p2 + d.Rl * q
    assume(p1 > DELTA_MIN)
    i, sat = inv.invert(q, p1, 5e6)
    assume(not sat)
    assert d.current_for_spool(0.0) - 1e-12 <= i < d.i_d
    assert inv.flow(i, p1, 5e6) == pytest.approx(q, rel=1e-9)
    assert ReducedModel(d, 5e6).flow(i, p2)[0] == pytest.approx(q, rel=1e-9)


@pytest.mark.parametrize("q", [0.0, Q_EPS, -Q_EPS, 0.5 * Q_EPS, -0.3 * Q_EPS])
def test_dead_zone_centre_for_small_flows(q):
    d = DESIGNS["sr"]
    i, sat = ValveInverter(d).invert(q, 1e6, 5e6)
    assert i == d.i_rest and not sat
    assert i == pytest.approx(0.998, abs=1e-3)


def test_tiny_flows_jump_to_the_dead_zone_edges():
    d = DESIGNS["sr"]
    inv = ValveInverter(d)
    i, sat = inv.invert(2 * Q_EPS, 1e6, 5e6)
    assert not sat and i == pytest.approx(d.i_f, abs=1e-4) and i > d.i_f
    i, sat = inv.invert(-2 * Q_EPS, 1e6, 5e6)
    assert not sat and i == pytest.approx(d.i_d, abs=1e-4) and i < d.i_d


def test_saturation_flags():
    d = DESIGNS["sr"]
    inv = ValveInverter(d)
    assert inv.invert(1e-3, 2e6, 5e6) == (2.0, True)
    assert inv.invert(-1e-3, 2e6, 5e6) == (0.0, True)
    # exactly at the maximum area: saturated
    q_max = d.Kq * d.Af_table[1][-1] * math.sqrt(3e6)
    assert inv.invert(q_max, 2e6, 5e6) == (2.0, True)
    i, sat = inv.invert(0.999 * q_max, 2e6, 5e6)
    assert not sat and i < d.current_for_spool(d.xv_max) + 1e-12
    # a clamp at a lower i_max also counts as saturation
    low = ValveInverter(d.with_(i_max=1.5))
    i, sat = low.invert(0.9 * q_max, 2e6, 5e6)
    assert (i, sat) == (1.5, True)


def test_minimum_pressure_drop_is_used():
    d = DESIGNS["sr"]
    inv = ValveInverter(d)
    q = 1e-6
    expected = inv.invert(q, 5e6 - DELTA_MIN, 5e6)
    assert inv.invert(q, 5e6, 5e6) == expected  # Delta = 0 -> Delta_min
    assert inv.invert(q, 6e6, 5e6) == expected  # negative Delta -> Delta_min
    assert inv.invert(-q, -1e5, 5e6) == inv.invert(-q, DELTA_MIN, 5e6)


def test_inverter_validation():
    with pytest.raises(ValueError, match="`delta_min`"):
        ValveInverter(DESIGNS["sr"], delta_min=0.0)
    with pytest.raises(ValueError, match="`q_eps`"):
        ValveInverter(DESIGNS["sr"], q_eps=math.nan)
