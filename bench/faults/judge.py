"""The verdicts of one fault case, from the frames its run recorded (what a bench on a real ECU sees).

Per case (:func:`judge`):

* **detection**: the first fault code other than NONE in the ECU's status at or after the
  injection; a code before it is a false detection. Time to detection against the deadline.
* **code**: the reported code against the expected one (the bench's name; with ``--real-ecu`` the
  ECU's own value from the mapping's ``[fault_codes]``).
* **reaction** (:data:`REACTIONS`, the diagnostics table's): from detection plus :data:`REACTION_S`
  on, DRIVER_OFF: the valve driver commanded off (VALVE_COMMAND.DriverEnable; PLANT_STATUS.DriverState
  for a catalogue without it); CONTROLLED_CLOSE and
  DEGRADED: the driver kept on (the ECU keeps control). DRIVER_OFF and CONTROLLED_CLOSE: the clutch
  does not open further (x at most :data:`OPENING_TOLERANCE_M` above its value at detection) and
  is closed (x <= :data:`CLOSED_M`) by the end of the run.
* **limits**: the plant's truth inside its physical limits (:func:`limits`): travel within
  0..x_max, line and chamber pressure between a vacuum (:data:`VACUUM_PA`, gauge) and
  :data:`PRESSURE_FACTOR` x ps.
* **nodes**: the run completed (no node crashed, died or fell silent for the bench).
* **degradation**: the rms and largest distance of the clutch's true position from the healthy
  run's while the fault was active (a figure, not a verdict).

A fault the ECU cannot observe (``expect`` None) is *not observable* when no code appears and the
plant stays within its limits; a code appearing anyway fails (the design table is then wrong).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from bench.faults.cases import FaultCase
from bench.metrics import decode_frames

REACTIONS = ("DRIVER_OFF", "CONTROLLED_CLOSE", "DEGRADED")  #: soft_ecu.diagnostics.Reaction
REACTION_S = 0.05  #: s after detection by which the reaction must be in place
OPENING_TOLERANCE_M = 0.2e-3  #: how much the clutch may still open after the reaction is due [m]
CLOSED_M = 0.5e-3  #: the clutch is closed below this [m]
PRESSURE_FACTOR = 1.2  #: line and chamber pressure may exceed the supply this much (wave reflections)
VACUUM_PA = -101325.0  #: a gauge pressure cannot fall below minus one atmosphere (absolute zero)
TRAVEL_TOLERANCE_M = 0.1e-3
PASS, FAIL, NOT_OBSERVABLE, ERROR = "pass", "fail", "not observable", "error"


@dataclass
class Expectation:
    """What the ECU must do for one case."""

    code: str | None  #: the bench's FaultCode name; None: not observable
    deadline_s: float | None  #: time to detection allowed [s]
    reaction: str | None = "DRIVER_OFF"  #: one of REACTIONS, or None (not judged)
    code_value: int | None = None  #: --real-ecu: the ECU's own value of the code (mapping [fault_codes])
    source: str = ""  #: where the code and deadline come from


@dataclass
class Trace:
    """The plant's truth of a run at the truth instants (for the degradation against the healthy run)."""

    t: np.ndarray
    x: np.ndarray


@dataclass
class CaseResult:
    """One row of the matrix."""

    case: FaultCase
    verdict: str
    expected: str | None
    detected: str | None
    t_detect_s: float | None
    deadline_s: float | None
    reaction: str
    limits: str
    degradation_rms_mm: float | None
    degradation_max_mm: float | None
    status: str  #: the run's: completed, failed, error
    run_dir: str
    reasons: list[str] = field(default_factory=list)
    source: str = ""

    def row(self) -> dict:
        c = self.case
        return {"fault": c.name, "group": c.group, "description": c.description, "at_s": c.at,
                "duration_s": c.duration, "expected": self.expected or "", "detected": self.detected or "",
                "t_detect_ms": _ms(self.t_detect_s), "deadline_ms": _ms(self.deadline_s), "reaction": self.reaction,
                "limits": self.limits, "degradation_rms_mm": _fmt(self.degradation_rms_mm),
                "degradation_max_mm": _fmt(self.degradation_max_mm), "run_status": self.status,
                "verdict": self.verdict, "reasons": "; ".join(self.reasons), "expectation_source": self.source,
                "run_dir": self.run_dir}


def _ms(seconds: float | None) -> str:
    return "" if seconds is None else f"{seconds * 1e3:.1f}"


def _fmt(value: float | None) -> str:
    return "" if value is None or not math.isfinite(value) else f"{value:.3f}"


def judge(case: FaultCase, expect: Expectation, frames, scenario, status: str, error: str | None, run_dir: str,
          baseline: Trace | None, raw_codes: bool = False) -> CaseResult:
    """The verdicts of ``case`` (see the module docstring)."""
    decoded = decode_frames(frames, mapping=scenario.mapping)
    reasons: list[str] = []
    codes = fault_codes(decoded, frames, scenario.mapping, raw_codes)
    before, detected, t_detect = _detection(codes, case.at if case.injected else -math.inf, case.injected)
    if before:
        reasons.append(f"a fault code before the injection: {before}")
    truth = trace(decoded)
    limit_text, limit_ok = limits(decoded, scenario)
    if not limit_ok:
        reasons.append(f"plant outside its limits: {limit_text}")
    if status != "completed":
        reasons.append(f"the run ended {status}: {error}")
    reaction_text, reaction_ok = "-", True
    expected_label = expect.code if expect.code_value is None else f"{expect.code} ({expect.code_value})"
    detected_label = detected
    if expect.code is not None:
        if detected is None:
            reasons.append("not detected")
        else:
            want = expect.code_value if raw_codes else expect.code
            if str(detected) != str(want):
                reasons.append(f"code {detected}, expected {want}")
            if expect.deadline_s is None:
                reasons.append("no detection deadline stated for the expected code")
            elif t_detect > expect.deadline_s + 1e-9:
                reasons.append(f"detected after {t_detect * 1e3:.1f} ms, deadline {expect.deadline_s * 1e3:.1f} ms")
            if expect.reaction is not None:
                reaction_text, reaction_ok = reaction(decoded, truth, case.at + t_detect, expect.reaction,
                                                      defeated=REACTION_DEFEATED.get((case.fault or {}).get("type")))
                if not reaction_ok:
                    reasons.append(f"reaction: {reaction_text}")
    elif detected is not None:
        reasons.append(f"code {detected} although the case is declared not observable by the ECU")
    rms, worst = degradation(truth, baseline, case)
    if status == "error":
        verdict = ERROR
    elif reasons:
        verdict = FAIL
    elif expect.code is None and case.injected:
        verdict = NOT_OBSERVABLE
    else:
        verdict = PASS
    return CaseResult(case, verdict, expected_label if case.injected else "NONE", detected_label, t_detect,
                      expect.deadline_s, reaction_text, limit_text, rms, worst, status, run_dir, reasons, expect.source)


def fault_codes(decoded, frames, mapping, raw: bool) -> tuple[np.ndarray, list]:
    """(t, code) of every status frame: the bench's names, or the ECU's raw values (``raw``)."""
    if not mapping.available("fault_code"):
        return np.zeros(0), []
    if not raw:
        from hil_common.enums import FaultCode, names

        got = decoded.quantity("fault_code")
        if got is None:
            return np.zeros(0), []
        table = names(FaultCode)
        return got[0], [table.get(int(v), str(int(v))) for v in got[1]]
    binding = mapping.binding("fault_code")
    message = mapping.catalogue.message(binding.message)
    key = (message.frame_id, bool(message.is_extended_frame))
    t, values = [], []
    for f in frames:
        if (f.arbitration_id, bool(getattr(f, "is_extended", False))) != key or len(f.data) != message.length:
            continue
        try:
            decoded_raw = message.decode(f.data, decode_choices=False)
        except Exception:  # a page without the signal, a malformed frame: not a reading of the code
            continue
        if binding.signal in decoded_raw:
            t.append(f.t)
            values.append(int(decoded_raw[binding.signal]))
    from hil_common.enums import FaultCode

    none = (binding.to_ecu or {}).get(int(FaultCode.NONE), 0)  # the ECU's own "no fault" value
    return np.asarray(t), ["NONE" if v == none else v for v in values]


def _detection(codes, at: float, injected: bool) -> tuple[str | None, str | int | None, float | None]:
    """(a code seen before ``at``, the first code at or after it, its delay from ``at``)."""
    t, values = codes
    none = {"NONE", 0, "0"}
    before = None
    for tk, v in zip(t, values):
        if v in none:
            continue
        if tk < at - 1e-9:
            before = before or f"{v} at {tk:.3f} s"
            continue
        if injected:
            return before, v, float(tk - at)
        return before, None, None
    return before, None, None


def trace(decoded) -> Trace:
    got = decoded.quantity("true_position")
    if got is None:
        return Trace(np.zeros(0), np.zeros(0))
    return Trace(got[0], got[1])


def limits(decoded, scenario) -> tuple[str, bool]:
    """The plant's extreme travel and pressures, and whether they are within its physical limits."""
    config = scenario.plant_config()
    ps_max = config.ps
    for f in scenario.faults:  # a supply step may raise the supply
        if f.type in ("SUPPLY_STEP", "SUPPLY_PRESSURE"):
            ps_max = max(ps_max, f.value)
    parts, ok = [], True
    x = decoded.quantity("true_position")
    if x is not None:
        lo, hi = float(np.min(x[1])), float(np.max(x[1]))
        inside = -TRAVEL_TOLERANCE_M <= lo and hi <= config.x_max + TRAVEL_TOLERANCE_M
        ok &= inside
        parts.append(f"x {lo * 1e3:.2f}..{hi * 1e3:.2f} mm")
    for quantity, label in (("line_pressure", "p1"), ("true_chamber_pressure", "p2")):
        p = decoded.quantity(quantity)
        if p is None:
            continue
        lo, hi = float(np.min(p[1])), float(np.max(p[1]))
        inside = lo >= VACUUM_PA and hi <= PRESSURE_FACTOR * ps_max
        ok &= inside
        parts.append(f"{label} {lo / 1e6:.2f}..{hi / 1e6:.2f} MPa")
    if not parts:
        return "no truth recorded", False
    return ", ".join(parts), ok


#: plant faults that defeat the actuator itself: the ECU's reaction (its driver state) is judged,
#: the clutch's motion after it is reported but cannot be the ECU's to stop
REACTION_DEFEATED = {"SPOOL_STUCK": "the spool is jammed open: with the driver off the valve still feeds the "
                                    "chamber through its orifice (docs/model.md 2.4), so no reaction of the ECU can stop the motion"}


def reaction(decoded, truth: Trace, t_detect: float, kind: str, defeated: str | None = None) -> tuple[str, bool]:
    """The reaction after detection at ``t_detect`` (absolute time), and whether it is the one expected.

    ``defeated``: why the fault itself keeps the clutch moving (:data:`REACTION_DEFEATED`); then
    only the driver state is judged and the motion is reported.

    DRIVER_OFF: the driver off from REACTION_S after detection, the clutch not opening further and
    closed by the end. CONTROLLED_CLOSE: the driver kept on, the clutch not opening further and closed
    by the end. DEGRADED: the driver kept on (the ECU keeps control; the shift under way goes on).
    """
    if kind not in REACTIONS:
        return f"unknown reaction {kind!r}", False
    if truth.t.size == 0:
        return "no truth recorded", False
    due = t_detect + REACTION_S
    problems = []
    on, total = _driver_on(decoded, due)
    driver = "driver ?" if total is None else ("driver off" if not on else
                                                "driver on" if on == total else f"driver on in {on} of {total}")
    if total is None or total == 0:
        problems.append("no driver state (VALVE_COMMAND or PLANT_STATUS) after the reaction was due")
    elif kind == "DRIVER_OFF" and on:
        problems.append(f"{driver} (expected off)")
    elif kind != "DRIVER_OFF" and on < total:
        problems.append(f"{driver} (expected the ECU to keep control)")
    x_at = float(np.interp(t_detect, truth.t, truth.x))
    later = truth.x[truth.t >= due]
    x_end = float(truth.x[-1])
    text = f"{kind}: {driver}, x {x_at * 1e3:.2f} -> {x_end * 1e3:.2f} mm"
    if kind != "DEGRADED":
        rise = float(np.max(later) - x_at) if later.size else 0.0
        moved = []
        if rise > OPENING_TOLERANCE_M:
            moved.append(f"the clutch opened {rise * 1e3:.2f} mm more after the reaction was due")
        if x_end > CLOSED_M:
            moved.append(f"not closed at the end (x = {x_end * 1e3:.2f} mm)")
        if defeated and moved:
            text += f" ({'; '.join(moved)}: not judged, {defeated})"
        else:
            problems += moved
    return ("; ".join([text] + problems) if problems else text), not problems


def _driver_on(decoded, due: float) -> tuple[int, int | None]:
    """Frames from ``due`` on with the valve driver enabled, and how many there are (None: nothing to read).

    The ECU's own command (VALVE_COMMAND's driver enable) when its catalogue carries it: the reaction
    is what the ECU commands (a plant that ignores commands ignores the driver-off one too); else the
    plant's PLANT_STATUS.DriverState.
    """
    from hil_common.enums import DriverEnable, DriverState

    commanded = decoded.quantity("driver_enable")
    if commanded is not None:
        after = commanded[1][commanded[0] >= due]
        return int(np.sum(after == DriverEnable.ON)), int(after.size)
    status = decoded.get("PLANT_STATUS")
    if status is None or "DriverState" not in status.values:
        return 0, None
    after = status.values["DriverState"][status.t >= due]
    return int(np.sum(after == DriverState.ON)), int(after.size)


def degradation(truth: Trace, baseline: Trace | None, case: FaultCase) -> tuple[float | None, float | None]:
    """rms and largest |x - x_healthy| [mm] while the fault was active."""
    if baseline is None or not case.injected or truth.t.size == 0 or baseline.t.size == 0:
        return None, None
    window = (truth.t >= case.at) & (truth.t <= case.at + case.duration)
    if not window.any():
        return None, None
    diff = truth.x[window] - np.interp(truth.t[window], baseline.t, baseline.x)
    return float(np.sqrt(np.mean(diff ** 2)) * 1e3), float(np.max(np.abs(diff)) * 1e3)
