"""What the ECU must do for each case: the code, the detection deadline, the reaction.

For the soft ECU the code is the case's (``FaultCase.expect``) and the deadline follows from the
soft ECU's detection rules and the case scenario's periods (:func:`deadline_s`):

* SENSOR_TIMEOUT: a sensor message times out after ``DEFAULT_SENSOR_TIMEOUT_FACTOR`` of its
  periods without a good frame; the ECU sees it at its next sample (Ts) and reports it in its
  next status frame (the status period).
* SENSOR_E2E: ``E2E_ERRORS_TO_FAULT`` consecutive rejected frames, then the same sample and status.
* SUPPLY_LOW: the supply reading below ``SUPPLY_LOW_PA`` (a step: at the next sensor frame; a ramp:
  when it crosses the limit, (ps - limit) / rate after the start), then the same sample and status.

A code whose rule this module does not know has no deadline: the case then fails with "no
detection deadline stated", never passes on an invented one.

With ``--real-ecu`` the expected code is the ECU's own value from its mapping's ``[fault_codes]``
table (case name, or the fault's type for a plant fault, to the ECU's value of its fault code
signal); a case the table does not list is not observable for that ECU.
"""

from __future__ import annotations

from bench.faults.cases import FaultCase
from bench.faults.judge import Expectation


def deadline_s(code: str, scenario) -> float | None:
    """The longest time from injection to the code in ECU_STATUS the soft ECU's rules allow [s]."""
    from soft_ecu.ecu_logic import E2E_ERRORS_TO_FAULT, SUPPLY_LOW_PA
    from soft_ecu.node import DEFAULT_SENSOR_TIMEOUT_FACTOR

    mapping = scenario.mapping
    sensor = max(scenario.periods[m.name] for m in mapping.messages_of("sensors"))
    status = max(scenario.periods[m.name] for m in mapping.messages_of("status"))
    report = scenario.Ts + status
    if code == "SENSOR_TIMEOUT":
        return DEFAULT_SENSOR_TIMEOUT_FACTOR * sensor + sensor + report
    if code == "SENSOR_E2E":
        return E2E_ERRORS_TO_FAULT * sensor + report
    if code == "SUPPLY_LOW":
        crossing = 0.0
        for f in scenario.faults:
            if f.type == "SUPPLY_RAMP":
                crossing = max(crossing, (scenario.plant_config().ps - SUPPLY_LOW_PA) / f.rate)
        return crossing + sensor + report
    return None


def soft_ecu(case: FaultCase, scenario) -> Expectation:
    """The soft ECU's expectation for ``case``."""
    if not case.injected:
        return Expectation(None, None, None, source="no fault: no code may appear")
    if case.expect is None:
        return Expectation(None, None, None, source=f"not observable: {case.unobservable}")
    deadline = deadline_s(case.expect, scenario)
    source = "soft ECU's detection rules (bench.faults.expect)"
    if deadline is not None and case.status_starved:
        deadline += case.duration
        source += "; the status is starved with the bus, so the deadline runs from the fault's end"
    return Expectation(case.expect, deadline, "close", source=source)


def real_ecu(case: FaultCase, scenario, fault_codes: dict[str, int]) -> Expectation:
    """A production ECU's expectation: its code from the mapping's ``[fault_codes]`` table."""
    if not case.injected:
        return Expectation(None, None, None, source="no fault: no code may appear")
    keys = [case.name] + ([case.fault["type"]] if case.fault else [])
    for key in keys:
        if key in fault_codes:
            code = case.expect or key
            return Expectation(code, deadline_s(case.expect, scenario) if case.expect else None, "close",
                               code_value=int(fault_codes[key]), source=f"mapping [fault_codes] {key}")
    return Expectation(None, None, None, source="not in the mapping's [fault_codes]: not observable for this ECU")
