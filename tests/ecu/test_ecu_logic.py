"""The soft ECU's state machine and safe reaction (bus-agnostic part of the ECU node)."""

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
