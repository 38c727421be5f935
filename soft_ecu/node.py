"""The soft ECU as the ECU node, on any ECU catalogue.

Every Ts it runs :meth:`ClutchEcu.sample` on the last valid sensor values and sends the command
messages (E2E as the mapping says); the status messages go out every status period, their
multiplexed pages in turn. Requests from the bench are served by the state machine of
:mod:`soft_ecu.ecu_logic`. On the project's catalogue the messages are SENSOR_FRAME,
VALVE_COMMAND, ECU_STATUS and SHIFT_REQUEST; on a supplier's, whatever its mapping binds the
quantities to (several sensor messages, each with its own period, are merged).

Safe reaction: a timeout of any sensor message, E2E_ERRORS_TO_FAULT consecutive rejected frames
of one (CRC error, repeated counter, wrong sequence), or INVALID_FRAMES_TO_FAULT consecutive frames
carrying a signal's invalid raw latch FAULT (code SENSOR_TIMEOUT, SENSOR_E2E or SENSOR_INVALID) and
the valve driver is disabled; a CLEAR_FAULT request with valid sensors returns to ENGAGED. Every
sample the readings also go through :class:`soft_ecu.diagnostics.Diagnostics` (ranges, rates, the
spring's force balance, pressure tracking, current against demand), whose verdict the state
machine acts on (the table and the reactions: :data:`soft_ecu.diagnostics.DIAGNOSTICS`). A sample
without a fresh frame of a protected sensor message counts AUTOSAR's NONEWDATA.

Robustness: a frame is checked whole before it is used (a request the state machine cannot
serve is answered with BAD_REQUEST); references and commands the control law computes beyond
their signals' ranges are clipped, counted and reported in the status (EcuValuesClipped on the
project's catalogue), as are rejected frames (EcuFramesRejected). Every compiled path is run once
at construction, so the first sample after READY does not wait for a compiler.
"""

from __future__ import annotations

import logging
import math

import can

from hil_common.binding import UNMAPPED
from hil_common.codec import Codec
from hil_common.contract import ECU
from hil_common.e2e_profiles import E2ECheckStatus
from hil_common.enums import DriverEnable, FaultCode, NoYes, ShiftCommand
from hil_common.errors import ConfigError, must_be
from hil_common.mapping import Mapping
from hil_common.node import NodeABC, Phase
from hil_common.quantities import COMMANDS, REQUEST, SENSORS, STATUS
from soft_ecu.design_model import DesignModel
from soft_ecu.diagnostics import INVALID_FRAMES_TO_FAULT, Diagnostics
from soft_ecu.ecu_logic import CONTROLLERS, E2E_ERRORS_TO_FAULT, ClutchEcu, EcuState, shift_trajectory
from soft_ecu.gains import Gains

log = logging.getLogger(__name__)

DEFAULT_SENSOR_TIMEOUT_FACTOR = 10.0
#: the sensor quantities the control law reads (docs/model.md 7: x, p2, ps)
NEEDED_SENSORS = ("clutch_position", "chamber_pressure", "supply_pressure")
#: the bench's own counts the project's ECU_STATUS carries (not quantities: the soft ECU fills them itself)
_OWN_COUNTS = {"EcuFramesRejected": 15, "EcuValuesClipped": 7}
_MAX_REJECTED, _MAX_CLIPPED = _OWN_COUNTS["EcuFramesRejected"], _OWN_COUNTS["EcuValuesClipped"]
#: the codes the per-sample path uses, as module constants (an enum's attribute costs a lookup)
_NO_FAULT, _ON, _OFF, _YES, _NO = FaultCode.NONE, DriverEnable.ON, DriverEnable.OFF, NoYes.YES, NoYes.NO
_FAULT_STATE, _INIT_STATE = EcuState.FAULT, EcuState.INIT


class EcuNode(NodeABC):
    """ECU: consumes the sensor and request messages; sends the command and status messages.

    Args:
        bus: the node's bus handle.
        design: the ECU's model of the plant.
        Ts: sampling time [s]; the command messages go out every Ts.
        mapping: the ECU's catalogue through its mapping (default: the project's).
        sensor_period_s: expected period of every sensor message, for its timeout (default: the
            catalogue's).
        status_period_s: period of the status messages (default: the catalogue's).
        controller: the control law, ``"paper"`` or ``"enhanced"`` (`soft_ecu.ecu_logic.CONTROLLERS`).
    """

    NAME = ECU
    PHASE = Phase.ACT

    def __init__(
        self,
        bus: can.BusABC,
        design: DesignModel,
        Ts: float,
        *,
        mapping: Mapping | None = None,
        gains: Gains | None = None,
        computation_delay: bool = False,
        controller: str = "paper",
        sensor_period_s: float | None = None,
        status_period_s: float | None = None,
        sensor_timeout_factor: float = DEFAULT_SENSOR_TIMEOUT_FACTOR,
        codec: Codec | None = None,
    ):
        if isinstance(Ts, bool) or not isinstance(Ts, (int, float)) or not math.isfinite(Ts) or Ts <= 0:
            raise ValueError(must_be("Ts", "positive and finite", Ts))  # as ClutchController says it
        super().__init__(bus, mapping=mapping, codec=codec, timeout_factor=sensor_timeout_factor)
        if controller not in CONTROLLERS:
            raise ConfigError(must_be("ecu.controller", f"one of {list(CONTROLLERS)}", controller))
        missing = [q for q in NEEDED_SENSORS if not self.mapping.available(q)]
        if missing:
            raise ConfigError(f"{self.mapping.path}: the soft ECU's control law needs {list(NEEDED_SENSORS)}, "
                              f"and the mapping declares {missing} absent")
        self.sensor_messages = [s.name for s in self.specs_of(SENSORS, self.rx)]
        self.request_messages = [s.name for s in self.specs_of(REQUEST, self.rx)]
        self.command_messages = [s.name for s in self.specs_of(COMMANDS)]
        self.status_messages = [s.name for s in self.specs_of(STATUS)]
        self.watch_after_first_frame |= set(self.sensor_messages)  # INIT waits for the first sensor frames
        Ts_ns = int(round(Ts * 1e9))
        for name in self.command_messages:
            self.tx[name].period_ns = Ts_ns
        for name in self.status_messages:
            if status_period_s is not None:
                self.tx[name].period_ns = round(status_period_s * 1e9)
        for name in self.sensor_messages:
            if sensor_period_s is not None:
                self.monitors[name].period_ns = round(sensor_period_s * 1e9)
        self.app = ClutchEcu(design, Ts, gains=gains, computation_delay=computation_delay, controller=controller)
        _warm_up(design, Ts, gains, computation_delay, controller)
        self.Ts_ns = Ts_ns
        periods = [self.Ts_ns] + [e.period_ns for e in self.tx.values() if e.period_ns]
        self.grid_ns = math.gcd(*periods)
        self.sensors: dict[str, float] = {}  #: the last valid value of every sensor quantity
        self.sensor_fault = FaultCode.NONE
        self._bad_frames_in_a_row = {name: 0 for name in self.sensor_messages}
        self._invalid_in_a_row = {name: 0 for name in self.sensor_messages}
        self.diag = Diagnostics(design, Ts)  #: the per-sample checks (soft_ecu.diagnostics)
        self._fault_out = _fault_codes_carried(self.mapping)
        self._next_sample_ns = 0
        #: status messages with the project's own count signals (ECU_STATUS): the node fills them
        self._counted = [name for name in self.status_messages if set(_OWN_COUNTS) <= set(self.tx[name].encoder.spec.constants)]
        self._counted_set = frozenset(self._counted)
        for name in self._counted:  # their encoders with the counts, built now rather than in the first sample
            self.tx[name].encoder.prepare(tuple(_OWN_COUNTS))
        self._command_set, self._status_set = frozenset(self.command_messages), frozenset(self.status_messages)
        self._sensor_set = frozenset(self.sensor_messages)
        self._fresh_entries = [self.rx[name] for name in self.sensor_messages]
        #: the sensors dict once it held every sensor the law needs (values are only ever added to it)
        self._measured_in: dict | None = None

    def start(self, now_ns: int) -> None:
        super().start(now_ns)
        self._next_sample_ns = now_ns

    def _tick(self, now_ns: int) -> None:
        if now_ns < self._next_sample_ns:
            return
        while self._next_sample_ns <= now_ns:
            self._next_sample_ns += self.Ts_ns
        for entry in self._fresh_entries:  # NodeABC.take_fresh, inline: counts NONEWDATA for a protected
            if entry.fresh:               # message without a fresh frame
                entry.fresh = False
            elif entry.decoder is not None:
                entry.decoder.no_new_data()
        s = self.sensors
        if self._measured_in is not s:
            if all(q in s for q in NEEDED_SENSORS):
                self._measured_in = s
            elif self.sensor_fault == _NO_FAULT:
                return  # nothing measured yet: keep the rest current
        app = self.app
        x, p2, ps = s.get("clutch_position", 0.0), s.get("chamber_pressure", 0.0), s.get("supply_pressure", 0.0)
        was_fault = app.state == _FAULT_STATE
        code = self.diag.sample(x, p2, ps, s.get("valve_current", math.nan), app.i_out, app.p2_ref,
                                not was_fault and app.state != _INIT_STATE)
        app.sample(now_ns * 1e-9, x, p2, ps, self.sensor_fault or code, self.diag.degraded)
        if was_fault and app.state != _FAULT_STATE:
            self.diag.reset()  # CLEAR_FAULT: nothing from before the fault carries over

    def _compose(self, name: str, now_ns: int) -> dict[str, float] | None:
        app = self.app
        if name in self._command_set:
            return {"current_demand": app.i_out, "driver_enable": _ON if app.driver_enable else _OFF}
        if name in self._status_set:
            return {"ecu_state": app.state, "fault_code": self._fault_out[app.fault], "status_request_id": app.request_id,
                    "position_ref": app.reference_at(now_ns * 1e-9), "pressure_ref": app.p2_ref,
                    "valve_saturated": _YES if app.saturated else _NO}
        return None

    def _own_signals(self, name: str) -> dict[str, float] | None:
        if name not in self._counted_set:
            return None
        rejected, clipped = self.rx_stats.rejected, self.tx_stats.values_clipped
        return {"EcuFramesRejected": rejected if rejected < _MAX_REJECTED else _MAX_REJECTED,
                "EcuValuesClipped": clipped if clipped < _MAX_CLIPPED else _MAX_CLIPPED}

    def _check(self, name: str, values: dict[str, float]) -> str | None:
        if name in self.request_messages and values.get("shift_command") == UNMAPPED:
            return f"{name}: a shift command the mapping gives no bench name"
        return None

    def _on_message(self, name: str, values: dict[str, float], now_ns: int) -> None:
        if name in self._sensor_set:
            self.sensors.update(values)
            self._bad_frames_in_a_row[name] = self._invalid_in_a_row[name] = 0
            self.sensor_fault = _NO_FAULT  # the app's FAULT state stays latched until CLEAR_FAULT
        elif name in self.request_messages:
            command = values.get("shift_command", ShiftCommand.NONE)
            self.app.request(int(command), values.get("shift_time", 0.0), int(values.get("request_id", 0)))

    def _on_rejected(self, name: str, kind: str, detail: str, now_ns: int) -> None:
        if name in self.sensor_messages and kind == "out of range":  # only the invalid raw lies beyond the range
            self._invalid_in_a_row[name] += 1
            if self._invalid_in_a_row[name] >= INVALID_FRAMES_TO_FAULT:
                self.sensor_fault = FaultCode.SENSOR_INVALID

    def _on_timeout(self, name: str, now_ns: int) -> None:
        if name in self.sensor_messages:
            self.sensor_fault = FaultCode.SENSOR_TIMEOUT
            self.rate_limited.warning("sensor timeout", now_ns, "ECU: %s timed out at t=%.6f s: FAULT, valve driver "
                                      "disabled", name, now_ns * 1e-9)

    def _on_e2e_error(self, name: str, status: E2ECheckStatus, now_ns: int) -> None:
        if name not in self.sensor_messages:
            return
        self._bad_frames_in_a_row[name] += 1
        if self._bad_frames_in_a_row[name] >= E2E_ERRORS_TO_FAULT:
            self.sensor_fault = FaultCode.SENSOR_E2E
        self.rate_limited.warning("sensor e2e", now_ns, "ECU: %s rejected (%s) at t=%.6f s", name, status.value,
                                  now_ns * 1e-9)

    @property
    def state(self) -> EcuState:
        return self.app.state


def _fault_codes_carried(mapping: Mapping) -> dict[int, int]:
    """The code ECU_STATUS sends for each FaultCode: itself where the catalogue carries it; else the
    catalogue's OTHER value (UNMAPPED) if its mapping names one, else NONE (the state still says FAULT)."""
    if not mapping.available("fault_code"):
        return {int(c): int(c) for c in FaultCode}
    carried = mapping.binding("fault_code").to_ecu
    fallback = UNMAPPED if UNMAPPED in carried else FaultCode.NONE
    missing = [c.name for c in FaultCode if c not in carried]
    if missing:
        log.info("ECU: the catalogue's %s carries no %s; they are sent as %s", mapping.binding("fault_code").signal,
                 missing, "its OTHER value" if fallback == UNMAPPED else "NONE")
    return {int(c): int(c) if c in carried else fallback for c in FaultCode}


def _warm_up(design: DesignModel, Ts: float, gains: Gains | None, computation_delay: bool,
             controller: str = "paper") -> None:
    """Run every path of a scratch ECU once, so that whatever it compiles is compiled now.

    A node process prints READY after its node is built; the first lockstep tick must not then
    wait for a compiler (numba), which on a slow machine takes longer than any sensible timeout.
    """
    app = ClutchEcu(design, Ts, gains=gains, computation_delay=computation_delay, controller=controller)
    rest = (0.0, 4.0e5, 5.0e6)  # engaged clutch, about the rest chamber pressure, nominal supply
    app.sample(0.0, *rest)
    for k, command in enumerate((ShiftCommand.FULL_SHIFT, ShiftCommand.OPEN, ShiftCommand.CLOSE)):
        app.request(int(command), 0.25, k + 1)
        for j in range(3):
            app.sample((3 * k + j + 1) * Ts, *rest)
        app.reference_at((3 * k + 3) * Ts)
    app.sample(10 * Ts, *rest, FaultCode.SENSOR_TIMEOUT)
    for kind in (ShiftCommand.FULL_SHIFT, ShiftCommand.OPEN, ShiftCommand.CLOSE):
        shift_trajectory(kind, 0.5, 0.0)
