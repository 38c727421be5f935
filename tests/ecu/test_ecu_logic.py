"""The soft ECU's state machine and safe reaction (bus-agnostic part of the ECU node)."""

import numpy as np
import pytest

from soft_ecu.design_model import DesignModel
from soft_ecu.ecu_logic import ClutchEcu, EcuState, FaultCode, ShiftCommand

DESIGN = DesignModel()
REST = dict(x_m=0.0, p2_m=0.406e6, ps_m=5e6)


def _run(ecu, t0, t1, Ts=1e-3, **sensors):
    s = {**REST, **sensors}
    k = 0
    while t0 + k * Ts <= t1 + 1e-12:
        ecu.sample(t0 + k * Ts, **s)
        k += 1


def test_open_then_close_walks_the_states():
    ecu = ClutchEcu(DESIGN, 1e-3)
    _run(ecu, 0, 0.01)
    assert ecu.state == EcuState.ENGAGED
    ecu.request(ShiftCommand.OPEN, 0.5, 7)
    _run(ecu, 0.011, 0.1)
    assert ecu.state == EcuState.OPENING and ecu.request_id == 7
    _run(ecu, 0.101, 0.5)
    assert ecu.state == EcuState.OPEN and ecu.reference_at(0.5) == pytest.approx(8e-3)
    ecu.request(ShiftCommand.CLOSE, 0.5, 8)
    _run(ecu, 0.501, 0.6)
    assert ecu.state == EcuState.CLOSING
    _run(ecu, 0.601, 1.0)
    assert ecu.state == EcuState.ENGAGED and ecu.reference_at(1.0) == 0.0


def test_full_shift_goes_opening_closing_engaged():
    ecu = ClutchEcu(DESIGN, 1e-3)
    ecu.request(ShiftCommand.FULL_SHIFT, 0.4, 1)
    _run(ecu, 0, 0.17)
    assert ecu.state == EcuState.OPENING
    _run(ecu, 0.181, 0.3)
    assert ecu.state == EcuState.CLOSING
    _run(ecu, 0.301, 0.6)
    assert ecu.state == EcuState.ENGAGED


@pytest.mark.parametrize(("command", "T"), [(ShiftCommand.CLOSE, 0.5), (ShiftCommand.OPEN, 0.01),
                                             (ShiftCommand.OPEN, 20.0), (99, 0.5)])
def test_requests_the_state_cannot_serve_are_refused_with_bad_request(command, T):
    ecu = ClutchEcu(DESIGN, 1e-3)
    _run(ecu, 0, 0.005)
    ecu.request(command, T, 3)
    _run(ecu, 0.006, 0.01)
    assert ecu.state == EcuState.ENGAGED and ecu.fault == FaultCode.BAD_REQUEST and ecu.request_id == 0
    ecu.request(ShiftCommand.OPEN, 0.5, 4)
    _run(ecu, 0.011, 0.02)
    assert ecu.fault == FaultCode.NONE and ecu.state == EcuState.OPENING


def test_sensor_fault_latches_disables_the_driver_until_cleared():
    ecu = ClutchEcu(DESIGN, 1e-3)
    ecu.request(ShiftCommand.OPEN, 0.5, 1)
    _run(ecu, 0, 0.05)
    assert ecu.sample(0.051, sensor_fault=FaultCode.SENSOR_TIMEOUT, **REST) == 0.0
    assert ecu.state == EcuState.FAULT and not ecu.driver_enable and ecu.fault == FaultCode.SENSOR_TIMEOUT
    _run(ecu, 0.052, 0.1)  # sensors back: still latched
    assert ecu.state == EcuState.FAULT and ecu.i_out == 0.0
    ecu.request(ShiftCommand.OPEN, 0.5, 2)  # refused in FAULT
    _run(ecu, 0.101, 0.11)
    assert ecu.state == EcuState.FAULT and ecu.fault == FaultCode.SENSOR_TIMEOUT
    ecu.request(ShiftCommand.CLEAR_FAULT, 0.5, 3)
    _run(ecu, 0.111, 0.12)
    assert ecu.state == EcuState.ENGAGED and ecu.driver_enable and ecu.fault == FaultCode.NONE


def test_low_supply_pressure_is_a_fault():
    ecu = ClutchEcu(DESIGN, 1e-3)
    _run(ecu, 0, 0.01)
    _run(ecu, 0.011, 0.02, ps_m=1.0e6)
    assert ecu.state == EcuState.FAULT and ecu.fault == FaultCode.SUPPLY_LOW


@pytest.mark.parametrize("controller", ["paper", "enhanced"])
def test_the_shift_time_as_decoded_from_the_wire_steps_where_the_plain_time_does(controller):
    """ShiftTime 0.7 s decodes as 0.7000000000000001 s: the same set-point steps and state switch.

    (Before the profile's boundary slack the set-point stepped one Tr later: on the bus the enhanced
    headline's max error was 1.2% off the offline loop's.) The reference generator's filter bounds still
    differ in their last bit, which moves its sliding mode by a few Tr (x* by < 2 um)."""
    d = DesignModel()
    runs = []
    for T in (0.7, 700 * 0.001):
        ecu = ClutchEcu(d, 1e-4, controller=controller)
        ecu.sample(0.0, 0.0, d.f_bar(0.0) / d.A, 5e6)
        ecu.request(ShiftCommand.FULL_SHIFT, T, 1)
        log = []
        for k in range(1, 9500):
            t = k * 1e-4
            ecu.sample(t, ecu.reference_at(t), d.f_bar(ecu.reference_at(t)) / d.A, 5e6)
            if k == 1:
                raw = ecu.shift.reference.r.copy()
            log.append((ecu.state, ecu.x_ref))
        runs.append((raw, log))
    (raw_a, log_a), (raw_b, log_b) = runs
    assert np.argmax(raw_a < 8e-3) == np.argmax(raw_b < 8e-3) == 3150  # the step at 0.45 T
    assert np.allclose(raw_a, raw_b, rtol=1e-12, atol=1e-15)
    assert [s for s, _ in log_a] == [s for s, _ in log_b] and EcuState.CLOSING in [s for s, _ in log_a]
    assert max(abs(x_a - x_b) for (_, x_a), (_, x_b) in zip(log_a, log_b)) < 2e-6


def _currents(ecu, requests, t_end, Ts=1e-3):
    """The ECU's output over [0, t_end] with the measured position following its reference (lagging
    by 0.2 mm): every request served, and the law reading its reference ahead as it moves."""
    out, x = [], 0.0
    for k in range(int(round(t_end / Ts)) + 1):
        t = k * Ts
        for t_request, command, T in requests:
            if abs(t - t_request) < Ts / 2:
                ecu.request(command, T, k)
        out.append(ecu.sample(t, x, 0.406e6 + 2e8 * x, 5e6))
        x = max(0.0, ecu.reference_at(t) - 2e-4)
    return out


@pytest.mark.parametrize("controller, params", [("paper", None), ("enhanced", None),
                                                ("enhanced", {"preview": 0.08})])  # past a chunk of rows
def test_an_ecu_serving_requests_makes_its_reference_as_it_reads_it_with_the_same_currents(
        monkeypatch, controller, params):
    from soft_ecu import ecu_logic
    from soft_ecu.reference import LAZY_CHUNK_ROWS

    requests = [(0.01, ShiftCommand.FULL_SHIFT, 1.3), (2.0, ShiftCommand.OPEN, 0.5), (2.8, ShiftCommand.CLOSE, 0.5)]
    lazy = ClutchEcu(DESIGN, 1e-3, controller=controller, controller_params=params)
    lazy.request(ShiftCommand.FULL_SHIFT, 1.3, 1)
    lazy.sample(0.0, **REST)
    made = lazy.shift.reference._filled
    assert made <= LAZY_CHUNK_ROWS + lazy._rows_ahead + 1 < lazy.shift.reference.n / 10  # not the whole shift
    eager_trajectory = ecu_logic.shift_trajectory
    expected = None
    for lazy_rows in (True, False):
        if not lazy_rows:
            monkeypatch.setattr(ecu_logic, "shift_trajectory", lambda *a, lazy=False, **k: eager_trajectory(*a, **k))
        got = _currents(ClutchEcu(DESIGN, 1e-3, controller=controller, controller_params=params), requests, 3.5)
        assert not np.isnan(got).any()
        expected = got if expected is None else expected
    assert got == expected  # the eager run's currents, bit for bit
