"""What the ECU must do for each case: the code, the detection deadline, the reaction.

For the soft ECU everything comes from its diagnostics table (:data:`soft_ecu.diagnostics.DIAGNOSTICS`):
the case's code names a row, whose deadline and reaction the case is judged against. The deadline
counts from the instant the fault's condition is on the wire (the table's rule): the injection, or
``FaultCase.condition_s`` later (a drift), or for a supply ramp when the supply crosses
SUPPLY_LOW_PA, or for a latent fault (``soft_ecu.diagnostics.LATENT``) the next shift's request plus
LATENT_FRACTION of its shift time; a case whose fault also starves the ECU's status off the bus (a babbler) can only
be read once the fault ends, so its deadline runs from the fault's end.

With ``--real-ecu`` the expected code is the ECU's own value from its mapping's ``[fault_codes]``
table (case name, or the fault's PLANT_FAULT type, to the value of the ECU's fault code signal);
deadlines and reactions are the soft ECU's (what the bench's diagnostics table states), and a case
the table does not list is not observable for that ECU.
"""

from __future__ import annotations

from bench.faults.cases import FaultCase
from bench.faults.judge import Expectation


def condition_delay_s(case: FaultCase, scenario) -> float:
    """From the injection until the fault's condition is on the wire [s]."""
    from soft_ecu.diagnostics import LATENT_FRACTION, SUPPLY_LOW_PA

    delay = case.condition_s
    if case.latent:  # from the next shift's request plus the reference's first movement
        shift = next((s for s in scenario.shifts if s.t_request >= case.at - 1e-9), None)
        if shift is not None:
            delay = max(delay, shift.t_request - case.at + LATENT_FRACTION * shift.T)
    if case.status_starved:
        delay = max(delay, case.duration)
    for f in scenario.faults:
        if f.type == "SUPPLY_RAMP" and f.rate > 0:
            delay = max(delay, (scenario.plant_config().ps - SUPPLY_LOW_PA) / f.rate)
    return delay


def soft_ecu(case: FaultCase, scenario) -> Expectation:
    """The soft ECU's expectation for ``case`` (its diagnostics table's row for the case's code)."""
    from soft_ecu.diagnostics import DIAGNOSTICS

    if not case.injected:
        return Expectation(None, None, None, source="no fault: no code may appear")
    if case.expect is None:
        return Expectation(None, None, None, source=f"not observable: {case.unobservable}")
    row = DIAGNOSTICS.get(case.expect)
    if row is None:
        return Expectation(case.expect, None, None, source="no row of soft_ecu.diagnostics.DIAGNOSTICS for the code")
    delay = condition_delay_s(case, scenario)
    source = f"soft_ecu.diagnostics {row.code}: {row.detects}"
    if delay:
        source += f"; the condition is on the wire {delay * 1e3:.0f} ms after the injection"
    return Expectation(case.expect, row.deadline_s + delay, row.reaction.value, source=source)


def real_ecu(case: FaultCase, scenario, fault_codes: dict[str, int]) -> Expectation:
    """A production ECU's expectation: its code from the mapping's ``[fault_codes]`` table."""
    if not case.injected:
        return Expectation(None, None, None, source="no fault: no code may appear")
    keys = [case.name] + ([case.fault["type"]] if case.fault else [])
    for key in keys:
        if key in fault_codes:
            soft = soft_ecu(case, scenario)
            return Expectation(soft.code or key, soft.deadline_s, soft.reaction, code_value=int(fault_codes[key]),
                               source=f"mapping [fault_codes] {key}; deadline and reaction: {soft.source}")
    return Expectation(None, None, None, source="not in the mapping's [fault_codes]: not observable for this ECU")
