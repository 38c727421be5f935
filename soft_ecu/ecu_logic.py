"""The soft ECU without the bus: shift state machine, reference handling, controller, safe reaction.

It runs one of the compiled controller kernel's laws (`CONTROLLERS`): the paper's (docs/model.md 7.7,
the default) or the enhanced one (`soft_ecu.enhanced`, which also reads the shift's reference
rows ahead of the sample), always through `ClutchController.step_at`, i.e. the kernel's
``control_step``.

:meth:`ClutchEcu.sample` is the per-sample function. The CAN node (:mod:`soft_ecu.node`) calls it
every Ts with the decoded sensor frame; the offline closed loop calls it with the plant's
sensors directly. Hence offline and on-bus runs cannot disagree beyond the DBC's quantisation.

State machine (``EcuState``, ``FaultCode`` and ``ShiftCommand`` are the DBC's value tables, built in
:mod:`hil_common.enums`)::

    INIT --sensors valid--> ENGAGED --OPEN--> OPENING --x* at x_open--> OPEN --CLOSE--> CLOSING --x* at 0--> ENGAGED
                            ENGAGED --FULL_SHIFT--> OPENING --0.45 T--> CLOSING --end--> ENGAGED
    any --sensor timeout / 3 consecutive E2E errors / ps below limit / a DRIVER_OFF diagnostic--> FAULT
    FAULT --CLEAR_FAULT with the condition gone--> ENGAGED
    a CONTROLLED_CLOSE diagnostic: OPEN or OPENING --> CLOSING (CONTROLLED_CLOSE_T_S); OPEN/FULL_SHIFT refused while it lasts
    a DEGRADED diagnostic: OPEN/FULL_SHIFT refused while it lasts (soft_ecu.diagnostics)

A request that the current state cannot serve (OPEN while open or moving, CLOSE while engaged,
a shift time out of range) is refused: the state is unchanged and ECU_STATUS reports
BAD_REQUEST until the next accepted request. In FAULT the ECU disables the valve driver
(DriverEnable OFF, CurrentDemand 0): the spool returns to its dumping stop and the diaphragm
spring closes the clutch, the state an AMT expects when the ECU cannot see the clutch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hil_common.enums import EcuState, FaultCode, ShiftCommand
from hil_common.shift import KIND_OF_COMMAND, OPEN_FRACTION, SETTLE_FRACTION
from soft_ecu.control_kernel import law_names
from soft_ecu.control_layout import O_P2_REF, O_SAT
from soft_ecu.controller import ClutchController
from soft_ecu.design_model import DesignModel
from soft_ecu.diagnostics import CONTROLLED_CLOSE_CODES, CONTROLLED_CLOSE_T_S, SUPPLY_LOW_PA  # noqa: F401 (re-exported)
from soft_ecu.enhanced_law import EnhancedTuning
from soft_ecu.gains import Gains
from soft_ecu.reference import BOUNDARY_SLACK_S, ReferenceTrajectory, ShiftProfile, generate_reference


MIN_SHIFT_TIME_S = 0.05
MAX_SHIFT_TIME_S = 10.0
E2E_ERRORS_TO_FAULT = 3
SETTLE_TAIL_FRACTION = SETTLE_FRACTION
_FAULT, _INIT, _NO_FAULT = EcuState.FAULT, EcuState.INIT, FaultCode.NONE
#: the control laws a ClutchEcu can run: the paper's (docs/model.md 7.7) and the enhanced one (issue 14)
CONTROLLERS = tuple(law_names())


@dataclass
class _ActiveShift:
    command: ShiftCommand
    T: float
    t_start: float
    reference: ReferenceTrajectory

    def elapsed(self, t: float) -> float:
        return t - self.t_start


def shift_trajectory(command: int, T: float, x_start: float, x_open: float = 8.0e-3, *,
                     lazy: bool = False) -> ReferenceTrajectory:
    """The reference the ECU follows for a request served at t = 0 (also the bench's expectation);
    ``lazy``: its rows made as they are read (the ECU's, so that serving a request costs no more
    than a sample: :meth:`ReferenceTrajectory.rows_through`)."""
    # The tail lets the filter settle on the final set-point before the state machine moves on.
    profile = ShiftProfile(T=T, kind=KIND_OF_COMMAND[int(command)], t0=0.0, tail=SETTLE_TAIL_FRACTION * T,
                           x_open=x_open, x_start=x_start)
    if lazy:
        return ReferenceTrajectory.lazy(profile, x_start)
    t, r = profile.samples()
    vmax, amax, Tj = profile.bounds
    return ReferenceTrajectory(t[1] - t[0], t, r, generate_reference(r, vmax, amax, Tj, t[1] - t[0], x0=x_start))


def check_controller(name: str) -> str:
    """Return `name` if it is one of `CONTROLLERS`; ValueError naming the choices otherwise."""
    if name not in CONTROLLERS:
        raise ValueError(f"`controller` must be one of {list(CONTROLLERS)}, got {name!r}.")
    return name


class ClutchEcu:
    """The soft ECU's application: serves shift requests, runs the controller every sample.

    Args:
        design: the ECU's model of the plant.
        Ts: sampling time [s].
        gains: position/pressure gains (default: each law's own rule).
        computation_delay: output each command one sample late.
        controller: ``"paper"`` (docs/model.md 7.7, the default) or ``"enhanced"`` (`soft_ecu.enhanced`).
        tuning: `EnhancedTuning` of the enhanced law (refused with the paper's); its gains, if
            set, apply unless ``gains`` is given.
        controller_params: the law's own parameters by name (``law_params``; over ``tuning``'s).
    """

    def __init__(self, design: DesignModel, Ts: float, *, gains: Gains | None = None,
                 computation_delay: bool = False, x_open: float = 8.0e-3, controller: str = "paper",
                 tuning: EnhancedTuning | None = None, controller_params: dict | None = None):
        self.design = design
        self.controller_name = check_controller(controller)
        params = dict(controller_params or {})
        if tuning is not None:
            if controller != "enhanced" or not isinstance(tuning, EnhancedTuning):
                raise ValueError("`tuning` (an EnhancedTuning) applies to the enhanced controller only "
                                 "(controller='enhanced').")
            gains = tuning.gains if gains is None else gains
            params = {**tuning.params(), **params}
        self.controller = ClutchController(design, Ts, gains, computation_delay, law=controller, law_params=params)
        #: the reference rows the law reads past the sample's own (a preview law's look-ahead)
        self._rows_ahead = self.controller.lookahead_rows
        # the reference's compiled kernels loaded now (numba's cache: ms), not in the first request's sample
        ReferenceTrajectory.lazy(ShiftProfile(T=0.1, kind="open", t0=0.0), 0.0).rows_through(0)
        self.Ts = Ts
        self.x_open = x_open
        self.state = EcuState.INIT
        self.fault = FaultCode.NONE
        self.request_id = 0
        self.shift: _ActiveShift | None = None
        self.hold_ref = 0.0  #: x* while no shift is running
        self._hold_rows = np.zeros((1, 4))  #: the reference rows while no shift is running: (hold_ref, 0, 0, 0)
        self._pending: tuple[ShiftCommand, float, int] | None = None
        self.degraded = FaultCode.NONE  #: a non-latched diagnostic in force: new OPEN/FULL_SHIFT refused
        self.driver_enable = True
        self.i_out = self.controller.i_rest

    # -- requests --------------------------------------------------------------------
    def request(self, command: int, shift_time_s: float, request_id: int) -> None:
        """Queue a request; it takes effect at the next sample."""
        self._pending = (ShiftCommand(command) if command in ShiftCommand._value2member_map_ else None,
                         shift_time_s, request_id)

    def _degrade(self, t: float, code: FaultCode) -> None:
        """Enter or leave the degraded mode of a non-latched diagnostic (reported as the fault code)."""
        was, self.degraded = self.degraded, code
        if self.state == EcuState.FAULT:
            return
        if code == FaultCode.NONE:
            if self.fault == was:
                self.fault = FaultCode.NONE
            return
        self.fault = code
        if int(code) in CONTROLLED_CLOSE_CODES and self.state in (EcuState.OPEN, EcuState.OPENING):
            x_start = self.reference_at(t)
            close = ShiftCommand.CLOSE
            self.shift = _ActiveShift(close, CONTROLLED_CLOSE_T_S, t,
                                      shift_trajectory(close, CONTROLLED_CLOSE_T_S, x_start, self.x_open, lazy=True))
            self.state = EcuState.CLOSING

    def _serve_pending(self, t: float, fault_present: bool = False) -> None:
        command, T, request_id = self._pending
        self._pending = None
        if command == ShiftCommand.CLEAR_FAULT and fault_present:
            return  # the condition persists: the fault stays latched
        if command == ShiftCommand.CLEAR_FAULT:
            if self.state == EcuState.FAULT:
                self.state, self.fault, self.hold_ref, self.shift = EcuState.ENGAGED, FaultCode.NONE, 0.0, None
                self.request_id = request_id
                self.controller.reset()  # nothing learnt before the fault (integrators, delayed output) survives it
            return
        if command is None or command == ShiftCommand.NONE or not self._can_serve(command, T):
            if self.state != EcuState.FAULT:
                self.fault = self.degraded or FaultCode.BAD_REQUEST
            return
        self.shift = _ActiveShift(command, T, t, shift_trajectory(command, T, self.hold_ref, self.x_open, lazy=True))
        self.state = EcuState.CLOSING if command == ShiftCommand.CLOSE else EcuState.OPENING
        self.fault = self.degraded or FaultCode.NONE
        self.request_id = request_id

    def _can_serve(self, command: ShiftCommand, T: float) -> bool:
        if not MIN_SHIFT_TIME_S <= T <= MAX_SHIFT_TIME_S:
            return False
        if command in (ShiftCommand.OPEN, ShiftCommand.FULL_SHIFT):
            return self.state == EcuState.ENGAGED and not self.degraded
        return self.state == EcuState.OPEN  # CLOSE

    # -- per sample ------------------------------------------------------------------
    def sample(self, t: float, x_m: float, p2_m: float, ps_m: float, sensor_fault: FaultCode = FaultCode.NONE,
               degraded: FaultCode = FaultCode.NONE) -> float:
        """One control sample at time ``t`` [s]; returns the current demand to send [A].

        Args:
            sensor_fault: a DRIVER_OFF diagnostic that holds now (soft_ecu.diagnostics): FAULT.
            degraded: a CONTROLLED_CLOSE or DEGRADED diagnostic that holds now: new OPEN and
                FULL_SHIFT requests are refused (and the clutch closed, for CONTROLLED_CLOSE).
        """
        # the enum members as module constants (_INIT, _FAULT, _NO_FAULT): an enum's attribute costs a lookup
        state = self.state
        supply_low = state != _INIT and state != _FAULT and ps_m < SUPPLY_LOW_PA
        if sensor_fault != _NO_FAULT or supply_low:
            self._enter_fault(sensor_fault if sensor_fault != _NO_FAULT else FaultCode.SUPPLY_LOW)
        if self.state == _INIT:
            self.state = EcuState.ENGAGED
        if degraded != self.degraded:
            self._degrade(t, degraded)
        if self._pending is not None:
            self._serve_pending(t, sensor_fault != _NO_FAULT or ps_m < SUPPLY_LOW_PA)
        if self.state == _FAULT:
            self.driver_enable, self.i_out = False, 0.0
            return self.i_out
        rows, k = self._reference(t)
        self.driver_enable = True
        self.i_out = self.controller.step_at(rows, k, x_m, p2_m, ps_m)
        return self.i_out

    def _reference(self, t: float) -> tuple[np.ndarray, int]:
        """The reference rows the law reads now and the row of this sample."""
        shift = self.shift
        if shift is None:
            self._hold_rows[0, 0] = self.hold_ref
            return self._hold_rows, 0
        elapsed = shift.elapsed(t)
        k = shift.reference.index(elapsed)
        # the boundaries with the profile's slack: a shift time decoded as 0.7000000000000001 s
        # switches at the same sample as 0.7 s
        if (shift.command == ShiftCommand.FULL_SHIFT and self.state == EcuState.OPENING
                and elapsed >= OPEN_FRACTION * shift.T - BOUNDARY_SLACK_S):
            self.state = EcuState.CLOSING
        if elapsed >= shift.reference.t_last:
            self._finish(shift)
        return shift.reference.rows_through(k + self._rows_ahead), k

    def _finish(self, shift: _ActiveShift) -> None:
        self.shift = None
        self.hold_ref = float(shift.reference.r[-1])
        self.state = EcuState.OPEN if shift.command == ShiftCommand.OPEN else EcuState.ENGAGED

    def _enter_fault(self, code: FaultCode) -> None:
        if self.state != EcuState.FAULT:
            self.state, self.fault, self.shift, self._pending = EcuState.FAULT, code, None, None

    # -- reporting -------------------------------------------------------------------
    def reference_at(self, t: float) -> float:
        """x* of the reference generator at ``t`` (it runs at Tr, independently of Ts); pure."""
        shift = self.shift
        if self.state == EcuState.FAULT:
            return 0.0
        if shift is None:
            return self.hold_ref
        reference = shift.reference
        k = reference.index(shift.elapsed(t))
        return float(reference.rows_through(k)[k, 0])  # reference.sample(...)[0]

    @property
    def x_ref(self) -> float:
        """x* used at the last control sample."""
        return self.controller.signals.x_ref if self.state != EcuState.FAULT else 0.0

    @property
    def p2_ref(self) -> float:
        # the controller's signals, read from its output array (controller.signals.p2_ref, without the layers)
        return float(self.controller._out[O_P2_REF]) if self.state != _FAULT else 0.0

    @property
    def saturated(self) -> bool:
        return bool(self.controller._out[O_SAT]) and self.state != _FAULT
