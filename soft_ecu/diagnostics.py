"""The soft ECU's diagnostics: what it checks every sample, how fast, and what it does then.

:data:`DIAGNOSTICS` is the machine-readable table (code, what it detects, detection deadline,
reaction, latched, recovery, the faults expected to trip it) that the README's table repeats and
the fault matrix (``clutch-bench faults``) judges against; :data:`UNOBSERVABLE` names the faults
the soft ECU cannot see by design and why. :class:`Diagnostics` runs the per-sample checks; the
node (:mod:`soft_ecu.node`) calls :meth:`Diagnostics.sample` once per control sample with the
decoded readings and feeds its verdict to :meth:`soft_ecu.ecu_logic.ClutchEcu.sample`. The
transport checks (timeout, E2E, the invalid raw) are the node's, from its receive monitors.

Reactions (``Reaction``):

- ``DRIVER_OFF``: state FAULT, valve driver disabled, CurrentDemand 0. The spool returns to its
  dumping stop and the diaphragm spring closes the clutch (docs/model.md 2.3, 2.7): the fail-safe of
  an AMT clutch. Latched: only a CLEAR_FAULT request leaves FAULT, and only while the condition
  is gone (a CLEAR_FAULT while it persists is ignored).
- ``CONTROLLED_CLOSE``: the ECU keeps control, closes the clutch along its CLOSE reference
  (a shift of ``CONTROLLED_CLOSE_T_S``) if it is open or opening, and refuses new OPEN and
  FULL_SHIFT requests while the condition lasts; not latched.
- ``DEGRADED``: the ECU keeps control and refuses new OPEN and FULL_SHIFT requests while the
  condition lasts; not latched.

The deadlines hold for the default timing (sensor frames every 1 ms, Ts <= 2 ms, the sensor
timeout factor 10) and count from the instant the fault's condition is on the wire (a step
fault: its injection; a ramp or drift: when the reading crosses the threshold).

Thresholds come from the physics of docs/model.md (the spring table 3.4, the supply 3.5, the travel
2.7, the current saturation 3.2) with margins measured on the fault-free runs
(``benchmarks/bench_diagnostics.py`` prints the margins left on every built-in scenario).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from hil_common.enums import FaultCode
from soft_ecu import diagnostics_kernel as K
from soft_ecu.design_model import DesignModel


class Reaction(str, enum.Enum):
    """What the ECU does when a diagnostic trips (see the module docstring)."""

    DRIVER_OFF = "DRIVER_OFF"
    CONTROLLED_CLOSE = "CONTROLLED_CLOSE"
    DEGRADED = "DEGRADED"


@dataclass(frozen=True)
class Diagnostic:
    """One row of the diagnostics table.

    Attributes:
        code: the ECU_STATUS.FaultCode name it reports.
        detects: what it checks.
        deadline_s: detection deadline [s] from the condition being on the wire.
        reaction: the safe reaction (``Reaction``).
        latched: True when only CLEAR_FAULT (with the condition gone) ends it.
        recovery: how the ECU returns to normal.
        faults: the injected faults expected to trip it (PLANT_FAULT type[:channel]).
    """

    code: str
    detects: str
    deadline_s: float
    reaction: Reaction
    latched: bool
    recovery: str
    faults: tuple[str, ...]


# -- thresholds (docs/model.md figures and measured fault-free margins) -----------------------------------
POSITION_MIN_M, POSITION_MAX_M = -0.5e-3, 12.5e-3  #: travel 0..x_max = 12 mm (2.7) plus the LVDT's margin
P2_MIN_PA = -0.4e6  #: the chamber rings a few hundred Pa below tank at most (docs/faults.md 2.4)
P2_ABOVE_PS_PA = 1.0e6  #: p2 cannot exceed ps by more than the line's water hammer
SUPPLY_LOW_PA = 2.5e6  #: below this the valve cannot deliver the flow the stroke needs (docs/model.md 3.5)
SUPPLY_HIGH_PA = 7.5e6  #: 1.5 x the nominal 5 MPa (3.5): beyond the valve inversion's design
CURRENT_MIN_A, CURRENT_MAX_A = -0.3, 2.5  #: the demand saturates at i_max = 2 A (3.2)
POSITION_RATE_MAX_M_S = 0.6  #: the valve's full flow moves the piston at 0.126 m/s (3.5); a jump is a sensor
POSITION_RATE_SLACK_M = 0.2e-3  #: per sample, the LVDT's noise and quantisation
SPRING_MARGIN_N = 250.0  #: force band around the spring's hysteresis (A p2 vs f(x) + b v)
STOP_ZONE_M = 0.3e-3  #: near an end stop the stop reaction takes any force pushing into it
VELOCITY_TAU_S = 4e-3  #: low-pass of the position difference (velocity estimate)
PLAUSIBILITY_S = 0.02  #: the spring residual out of band this long trips
TRACKING_PA = 1.5e6  #: |p2 - p2*| beyond this ...
TRACKING_S = 0.1  #: ... this long trips PRESSURE_TRACKING (fault-free runs hold 1.07 MPa for 80 ms at most)
TRACKING_BUILD_UP_S = 0.03  #: a spool jammed open takes up to this long to drive p2 beyond TRACKING_PA
CURRENT_ERROR_A = 0.3  #: |i - i*| (both low-passed) beyond this ...
CURRENT_S = 0.02  #: ... this long trips CURRENT_MISMATCH
CURRENT_TAU_S = 3e-3  #: low-pass of the current error (the driver's loop settles in about 1.5 ms, 4.3)
RANGE_SAMPLES = 3  #: range checks: consecutive samples out of range
CONTROLLED_CLOSE_T_S = 0.5  #: shift time of a controlled closing
E2E_DEADLINE_S = 0.006  #: 3 consecutive rejected frames at 1 ms, plus a 2 ms sample, plus one frame
INVALID_FRAMES_TO_FAULT = 3  #: consecutive sensor frames with an invalid raw

_DRIVER_OFF_RECOVERY = "CLEAR_FAULT once the condition is gone: ENGAGED, controller reset"
_AUTO_RECOVERY = "automatic: normal service as soon as the condition is gone"
_S = ("POSITION", "CHAMBER_PRESSURE", "SUPPLY_PRESSURE", "VALVE_CURRENT")

#: the diagnostics table, by code (README "The soft ECU's diagnostics" repeats it)
DIAGNOSTICS: dict[str, Diagnostic] = {d.code: d for d in (
    Diagnostic("SENSOR_TIMEOUT", "a sensor message missing for sensor_timeout_factor (10) periods", 0.015,
               Reaction.DRIVER_OFF, True, _DRIVER_OFF_RECOVERY,
               ("SENSOR_SILENCE",) + tuple(f"SENSOR_FRAME_MISSING:{c}" for c in _S)),
    Diagnostic("SENSOR_E2E", "3 consecutive sensor frames rejected by E2E (CRC, repeated or skipped counter)",
               E2E_DEADLINE_S, Reaction.DRIVER_OFF, True, _DRIVER_OFF_RECOVERY,
               ("SENSOR_CRC_CORRUPT", "SENSOR_COUNTER_FREEZE")),
    Diagnostic("SENSOR_INVALID", "3 consecutive sensor frames carrying a signal's invalid (all-ones) raw", 0.006,
               Reaction.DRIVER_OFF, True, _DRIVER_OFF_RECOVERY, tuple(f"SENSOR_INVALID:{c}" for c in _S)),
    Diagnostic("SUPPLY_LOW", f"supply pressure below {SUPPLY_LOW_PA:g} Pa (the stroke's flow, docs/model.md 3.5)", 0.004,
               Reaction.DRIVER_OFF, True, _DRIVER_OFF_RECOVERY,
               ("SUPPLY_STEP", "SUPPLY_RAMP", "SUPPLY_PRESSURE", "SENSOR_STUCK:SUPPLY_PRESSURE")),
    Diagnostic("SUPPLY_HIGH", f"supply pressure above {SUPPLY_HIGH_PA:g} Pa for {RANGE_SAMPLES} samples", 0.008,
               Reaction.CONTROLLED_CLOSE, False, _AUTO_RECOVERY,
               ("SENSOR_OFFSET:SUPPLY_PRESSURE", "SENSOR_GAIN:SUPPLY_PRESSURE")),
    Diagnostic("POSITION_RANGE", f"position outside [{POSITION_MIN_M:g}, {POSITION_MAX_M:g}] m for {RANGE_SAMPLES} "
               "samples (travel 0..12 mm, docs/model.md 2.7)", 0.008, Reaction.DRIVER_OFF, True, _DRIVER_OFF_RECOVERY,
               ("SENSOR_STUCK:POSITION",)),
    Diagnostic("CHAMBER_PRESSURE_RANGE", f"chamber pressure below {P2_MIN_PA:g} Pa or above ps + "
               f"{P2_ABOVE_PS_PA:g} Pa for {RANGE_SAMPLES} samples", 0.008, Reaction.DRIVER_OFF, True,
               _DRIVER_OFF_RECOVERY, ("SENSOR_STUCK:CHAMBER_PRESSURE",)),
    Diagnostic("CURRENT_RANGE", f"valve current reading outside [{CURRENT_MIN_A:g}, {CURRENT_MAX_A:g}] A for "
               f"{RANGE_SAMPLES} samples (the demand saturates at 2 A)", 0.008, Reaction.DEGRADED, False,
               _AUTO_RECOVERY, ("SENSOR_STUCK:VALVE_CURRENT",)),
    Diagnostic("POSITION_RATE", f"the position reading jumping faster than {POSITION_RATE_MAX_M_S:g} m/s (the "
               "valve's full flow moves the piston at 0.13 m/s)", 0.004, Reaction.DRIVER_OFF, True,
               _DRIVER_OFF_RECOVERY, ("SENSOR_OFFSET:POSITION", "POSITION_OFFSET")),
    Diagnostic("POSITION_PRESSURE_IMPLAUSIBLE", "A p2 outside the spring's band [fc(x), f0(x)] + b v "
               f"(+- {SPRING_MARGIN_N:g} N) for {PLAUSIBILITY_S:g} s (docs/model.md 2.7, 3.4)",
               PLAUSIBILITY_S + 0.015, Reaction.DRIVER_OFF, True, _DRIVER_OFF_RECOVERY,
               ("SENSOR_OFFSET:CHAMBER_PRESSURE", "SENSOR_GAIN:CHAMBER_PRESSURE", "SENSOR_DRIFT:CHAMBER_PRESSURE",
                "SENSOR_DRIFT:POSITION", "SENSOR_STUCK_LAST:POSITION", "SENSOR_STUCK_LAST:CHAMBER_PRESSURE")),
    Diagnostic("PRESSURE_TRACKING", f"abs(p2 - p2*) above {TRACKING_PA:g} Pa for {TRACKING_S:g} s (the chamber "
               "does not follow the command)", TRACKING_BUILD_UP_S + TRACKING_S + 0.01, Reaction.DRIVER_OFF,
               True, _DRIVER_OFF_RECOVERY, ("SPOOL_STUCK", "LINE_BLOCKED", "SPOOL_STUCK_HERE", "COIL_TURN_SHORT")),
    Diagnostic("CURRENT_MISMATCH", f"abs(i - i*) above {CURRENT_ERROR_A:g} A for {CURRENT_S:g} s with the driver "
               "enabled (the coil does not carry the demand)", CURRENT_S + 0.01, Reaction.DRIVER_OFF, True,
               _DRIVER_OFF_RECOVERY, ("COIL_OPEN", "COIL_SHORT", "SENSOR_OFFSET:VALVE_CURRENT", "COMMAND_IGNORED",
                                      "SENSOR_STUCK_LAST:VALVE_CURRENT")),
    Diagnostic("BAD_REQUEST", "a shift request the state cannot serve (not a fault of the plant)", 0.004,
               Reaction.DEGRADED, False, "the next accepted request", ()),
)}

#: faults that stay latent while the clutch holds and show when a shift moves it: fault -> the code.
#: Their deadline counts from the next shift request plus LATENT_FRACTION of its shift time T
#: (the reference's first movement, docs/model.md 8.1).
LATENT: dict[str, str] = {
    "SENSOR_STUCK_LAST:POSITION": "POSITION_PRESSURE_IMPLAUSIBLE",
    "SENSOR_STUCK_LAST:CHAMBER_PRESSURE": "POSITION_PRESSURE_IMPLAUSIBLE",
    "SENSOR_STUCK_LAST:VALVE_CURRENT": "CURRENT_MISMATCH",
    "COMMAND_IGNORED": "CURRENT_MISMATCH",
    "LINE_BLOCKED": "PRESSURE_TRACKING",
    "SPOOL_STUCK_HERE": "PRESSURE_TRACKING",
    "COIL_TURN_SHORT": "PRESSURE_TRACKING",
}
LATENT_FRACTION = 0.4
#: faults that grow (a ramp, a drift): their deadline counts from the reading crossing the threshold
GRADUAL = ("SUPPLY_RAMP", "SENSOR_DRIFT")

#: faults the soft ECU cannot observe by design, and why (the matrix shows them undetected)
UNOBSERVABLE: dict[str, str] = {
    "AIR_IN_LINE": "a softer line slows the pressure's response; the closed loop compensates it within "
                   "the tracking band",
    "CHAMBER_LEAK": "a leak is a flow the pressure loop makes up; position, pressure and current stay "
                    "consistent (a leak beyond the valve's flow would show as PRESSURE_TRACKING)",
    "SENSOR_NOISE": "noise within the plausibility bands is indistinguishable from sensor noise",
    "SENSOR_STUCK_LAST:SUPPLY_PRESSURE": "the supply is constant in normal service: a frozen reading looks "
                                         "like a healthy one",
}


def _code(name: str) -> FaultCode:
    return FaultCode[name]


class Diagnostics:
    """The per-sample plausibility, range and rate checks (one per soft ECU; compiled step).

    Args:
        design: the ECU's model of the plant (piston area, friction, spring table).
        Ts: control sampling time [s].

    After :meth:`sample`, ``fault`` is the code of a DRIVER_OFF diagnostic that holds now (or
    NONE) and ``degraded`` that of a CONTROLLED_CLOSE or DEGRADED one (or NONE).
    """

    def __init__(self, design: DesignModel, Ts: float):
        (xs, f0), (xc, fc) = design.f0_table, design.fc_table
        if tuple(xc) != tuple(xs):
            raise ValueError("Diagnostics: the spring's branches must share their breakpoints (docs/model.md 3.4)")
        self.Ts = Ts
        self._tab = np.array([xs, f0, fc], dtype=float)
        self._xs, self._f0, self._fc = self._tab
        given = {**_THRESHOLDS, **{c.name: float(c) for c in FaultCode}}
        prm = np.array([given.get(name, 0.0) for name in K.PARAMS])
        prm[K.P_TS], prm[K.P_A], prm[K.P_B] = Ts, design.A, design.b
        prm[K.P_AV], prm[K.P_AI] = Ts / (VELOCITY_TAU_S + Ts), Ts / (CURRENT_TAU_S + Ts)
        prm[K.P_N_PLAUS] = self._n_plaus = max(1, round(PLAUSIBILITY_S / Ts))
        prm[K.P_N_TRACK] = self._n_track = max(1, round(TRACKING_S / Ts))
        prm[K.P_N_CURRENT] = self._n_current = max(1, round(CURRENT_S / Ts))
        prm[K.P_JUMP] = self._jump = POSITION_RATE_MAX_M_S * Ts + POSITION_RATE_SLACK_M
        prm[K.P_X_TOP] = xs[-1]
        self._prm = prm
        self._st = K.new_state()
        self.sample(0.0, 4e5, 5e6, 1.0, 1.0, 4e5, True)  # compiled (or loaded from numba's cache) now
        self.reset()

    def reset(self) -> None:
        """Forget every filter and counter (at CLEAR_FAULT: nothing from before the fault carries over)."""
        self.fault = self.degraded = FaultCode.NONE
        self._st[:] = K.new_state()

    def sample(self, x: float, p2: float, ps: float, i: float, i_demand: float, p2_ref: float,
               controlling: bool) -> FaultCode:
        """Check one sample's readings; returns ``self.fault`` (FaultCode.NONE when none holds).

        Args:
            x, p2, ps: position [m], chamber and supply pressure [Pa] as read.
            i: valve current reading [A] (NaN when the catalogue has no current sensor).
            i_demand: the current demand sent at the previous sample [A].
            p2_ref: the pressure reference of the previous sample [Pa].
            controlling: the ECU drove the valve at the previous sample (not INIT, not FAULT).
        """
        r = _step(self._st, self._prm, self._tab, x, p2, ps, i, i_demand, p2_ref, controlling)
        if r:
            self.fault, self.degraded = _BY_VALUE[r & 255], _BY_VALUE[r >> 8]
            return self.fault
        self.fault = self.degraded = _NONE
        return _NONE

    @property
    def x_prev(self) -> float:
        """The position read at the last sample (NaN before the first) [m]."""
        return float(self._st[K.S_X_PREV])

    @property
    def current_error(self) -> float:
        """The low-passed i - i* [A]."""
        return float(self._st[K.S_DI])

    def residual(self, x: float, p2: float) -> float:
        """How far A p2 - b v lies outside the spring's band at ``x`` [N] (<= 0 inside; for tuning)."""
        f0, fc = float(np.interp(x, self._xs, self._f0)), float(np.interp(x, self._xs, self._fc))
        net = self._prm[K.P_A] * p2 - self._prm[K.P_B] * self._st[K.S_V]
        over = net - f0 if x < self._prm[K.P_X_TOP] - STOP_ZONE_M else -math.inf
        under = fc - net if x > STOP_ZONE_M else -math.inf
        return float(max(over, under))


_POSITION_RANGE, _P2_RANGE, _POSITION_RATE = _code("POSITION_RANGE"), _code("CHAMBER_PRESSURE_RANGE"), _code("POSITION_RATE")
_SPRING, _TRACKING, _CURRENT = _code("POSITION_PRESSURE_IMPLAUSIBLE"), _code("PRESSURE_TRACKING"), _code("CURRENT_MISMATCH")
_SUPPLY_HIGH, _CURRENT_RANGE, _NONE = _code("SUPPLY_HIGH"), _code("CURRENT_RANGE"), FaultCode.NONE
#: the codes whose reaction is DRIVER_OFF / CONTROLLED_CLOSE / DEGRADED
DRIVER_OFF_CODES = frozenset(int(_code(d.code)) for d in DIAGNOSTICS.values() if d.reaction is Reaction.DRIVER_OFF)
CONTROLLED_CLOSE_CODES = frozenset(int(_code(d.code)) for d in DIAGNOSTICS.values()
                                   if d.reaction is Reaction.CONTROLLED_CLOSE)
_BY_VALUE = {int(c): c for c in FaultCode}
_step = K.step
_THRESHOLDS = {k: float(v) for k, v in globals().items() if k in K.PARAMS and isinstance(v, (int, float))}


def table_rows() -> list[dict]:
    """The table as plain rows (code, detects, deadline_s, reaction, latched, recovery, faults): CSV/JSON-ready."""
    return [{"code": d.code, "detects": d.detects, "deadline_s": d.deadline_s, "reaction": d.reaction.value,
             "latched": d.latched, "recovery": d.recovery, "faults": list(d.faults)} for d in DIAGNOSTICS.values()]
