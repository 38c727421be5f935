"""CURRENT_MISMATCH around the driver's re-enable (a demand sent with the driver off carried no current)
and with readings older than the demand in force (soft_ecu.diagnostics_kernel.DEMANDS_KEPT)."""

import math

from soft_ecu.design_model import DesignModel
from soft_ecu.diagnostics import Diagnostics
from soft_ecu.ecu_logic import FaultCode

X, P2, PS = 0.0, 4e5, 5e6  # a clutch engaged and at rest: no other diagnostic holds


def _sample(diag, i, i_demand, controlling):
    return diag.sample(X, P2, PS, i, i_demand, P2, controlling)


def test_a_reading_taken_while_the_driver_was_off_does_not_trip_after_the_re_enable():
    # Ts = 20 ms: CURRENT_MISMATCH needs one sample; the first reading after a re-enable (CLEAR_FAULT,
    # the ECU's start) may still be the driver-off one, when the plant's frame left before the command came
    diag = Diagnostics(DesignModel(), 0.02)
    assert _sample(diag, 0.0, 1.0, controlling=False) == FaultCode.NONE  # FAULT: the driver disabled
    assert _sample(diag, 0.0, 1.0, controlling=True) == FaultCode.NONE
    assert _sample(diag, 1.0, 1.0, controlling=True) == FaultCode.NONE


def test_readings_up_to_three_samples_older_than_the_re_enable_do_not_trip():
    # a starved plant or bus (the vcan tier's VM): the reading still the driver-off one for three samples
    diag = Diagnostics(DesignModel(), 0.02)
    assert _sample(diag, 0.0, 1.0, controlling=False) == FaultCode.NONE
    assert [_sample(diag, 0.0, 1.0, controlling=True) for _ in range(3)] == [FaultCode.NONE] * 3
    assert _sample(diag, 1.0, 1.0, controlling=True) == FaultCode.NONE


def test_a_coil_that_stays_without_current_once_driven_still_trips():
    diag = Diagnostics(DesignModel(), 0.02)
    _sample(diag, 0.0, 1.0, controlling=False)
    assert [_sample(diag, 0.0, 1.0, controlling=True) for _ in range(3)] == [FaultCode.NONE] * 3
    assert _sample(diag, 0.0, 1.0, controlling=True) == FaultCode.CURRENT_MISMATCH


def test_a_coil_that_fails_while_driven_trips_at_its_first_reading():
    diag = Diagnostics(DesignModel(), 0.02)
    assert [_sample(diag, 1.0, 1.0, controlling=True) for _ in range(10)] == [FaultCode.NONE] * 10
    assert _sample(diag, 0.0, 1.0, controlling=True) == FaultCode.CURRENT_MISMATCH


def test_a_reading_near_any_of_the_kept_demands_passes_and_one_near_none_trips():
    demands = [1.0, 1.5, 2.0, 2.0]  # a fast rise: the reading may lag by three samples
    diag = Diagnostics(DesignModel(), 0.02)
    for demand in demands:
        assert _sample(diag, 1.0, demand, controlling=True) == FaultCode.NONE  # the first demand's current
    diag = Diagnostics(DesignModel(), 0.02)
    for demand in demands:
        _sample(diag, demand, demand, controlling=True)
    assert _sample(diag, 1.0, 2.0, controlling=True) == FaultCode.CURRENT_MISMATCH  # 1.0 A is four samples old


def test_at_one_millisecond_the_re_enable_transient_is_far_from_the_threshold():
    diag = Diagnostics(DesignModel(), 0.001)
    _sample(diag, 0.0, 1.0, controlling=False)
    codes = [_sample(diag, 0.0 if k < 2 else 1.0, 1.0, controlling=True) for k in range(30)]
    assert all(c == FaultCode.NONE for c in codes)
    assert math.isclose(diag.current_error, 0.0, abs_tol=0.05)
