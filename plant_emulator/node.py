"""The plant emulator as the PLANT node, on any ECU catalogue.

Every step the plant advances to the node's time on its own grid (holding the last valid
valve command, ZOH), then the periodic frames that are due are sent: the messages that carry the
mapped sensor quantities (one or several, each at its own period, E2E as the mapping says, CAN FD
where the catalogue says), the messages of the plant's truth (the bench's PLANT_TRUTH_1/2 unless
the ECU's mapping places it), and the bench's own PLANT_STATUS every 10 ms. On the project's
catalogue these are SENSOR_FRAME and PLANT_TRUTH_1/2. The very same :meth:`Plant.advance` is what
offline runs call, so the two cannot disagree.

When the command messages time out (or driver_enable is OFF) the valve driver is treated as off
(zero drive voltage; the coil current decays), as real hardware would behave, and the
event is reported in PLANT_STATUS and the log.

Robustness: a received frame is checked whole before any of it is applied (``_check``): a
PLANT_CONFIG the plant cannot follow (unknown pipeline, a supply pressure its sensor cannot
measure, periods off its grid) is refused, logged once and answered in PLANT_STATUS
(PlantConfigState REFUSED), and nothing of it is applied. What the physics produces beyond a
signal's range (a 6 A command drives the coil current past the Hall sensor's range) is clipped,
counted (PlantValuesClipped) and logged once per second; frames refused for any reason are
counted in PlantFramesRejected.
"""

from __future__ import annotations

import logging
import math

import can

from hil_common.binding import UNMAPPED
from hil_common.codec import Codec
from hil_common.contract import PLANT
from hil_common.e2e_profiles import E2ECheckStatus
from hil_common.enums import ConfigState, DriverEnable, DriverState, HysteresisMode, Pipeline, PlantFault, preset_name
from hil_common.errors import must_be
from hil_common.mapping import Mapping
from hil_common.node import ArrayQuantities, NodeABC, Phase
from hil_common.quantities import COMMANDS, SENSORS, TRUTH
from plant_emulator.config import PlantConfig
from plant_emulator.fault_frames import (CHANNEL_QUANTITY, FaultRequest, fault_request, fault_type_of,
                                         invalid_raw_writer)
from plant_emulator.faults import FaultKind, FaultSpec
from plant_emulator.plant import READING_INDEX, TRUTH_INDEX, Mode, Plant, PlantSample
from plant_emulator.sensors import SensorConfig

log = logging.getLogger(__name__)

PIPELINE_BY_CHOICE = {int(p): preset_name(p) for p in Pipeline}
DRIVER_OFF_BY_COMMAND, DRIVER_ON, DRIVER_OFF_TIMEOUT = (DriverState.OFF_BY_COMMAND, DriverState.ON,
                                                        DriverState.OFF_TIMEOUT)
FAULT_TYPES = tuple(PlantFault)
#: the faults the per-cycle path tests for, as module constants (an enum's attribute costs a lookup)
_FREEZE, _CRC_CORRUPT = PlantFault.SENSOR_COUNTER_FREEZE, PlantFault.SENSOR_CRC_CORRUPT
CONFIG_NONE, CONFIG_APPLIED, CONFIG_REFUSED = ConfigState.NONE, ConfigState.APPLIED, ConfigState.REFUSED
DEFAULT_COMMAND_TIMEOUT_FACTOR = 10.0
#: PLANT_STATUS's signals in the order _status_values gives them (the DBC's)
_STATUS_SIGNALS = ("DriverState", "HysteresisMode", "ActiveFault", "CommandTimeouts", "CommandE2EErrors",
                   "PlantFramesRejected", "PlantValuesClipped", "PlantConfigState", "PlantTime")
#: the piston's mode as Plant's values carry it (plant.Mode's value, a float) -> PLANT_STATUS.HysteresisMode
_HYSTERESIS_CODE = {float(mode.value): float(HysteresisMode[mode.name]) for mode in Mode}
#: where each sensor and truth quantity sits in Plant.values (what quantities() gives by name)
PLANT_VALUE_INDEX = {"clutch_position": READING_INDEX["x"], "chamber_pressure": READING_INDEX["p2"],
                     "supply_pressure": READING_INDEX["ps"], "valve_current": READING_INDEX["i"],
                     "true_position": TRUTH_INDEX["x"], "true_velocity": TRUTH_INDEX["v"],
                     "line_pressure": TRUTH_INDEX["p1"], "true_chamber_pressure": TRUTH_INDEX["p2"],
                     "spool_position": TRUTH_INDEX["xv"], "valve_flow": TRUTH_INDEX["q1"],
                     "actuator_flow": TRUTH_INDEX["q2"], "true_coil_current": TRUTH_INDEX["i"]}


class PlantNode(NodeABC):
    """PLANT: consumes the command messages, PLANT_CONFIG, PLANT_FAULT; sends sensors, truth, status.

    Args:
        bus: the node's bus handle.
        config: plant parameters.
        mapping: the ECU's catalogue through its mapping (default: the project's).
        sensor_period_s: period of every sensor message (default: each one's catalogue period).
        truth_period_s: period of every truth message (default: each one's catalogue period).
        command_period_s: expected period of the command messages (the ECU's Ts) for their timeout.
        grid_s: the plant's advance grid; every node time is floored to it (default: the
            greatest common divisor of the periods of the messages it sends).
        sensors: sensor models (noise, lag, quantisation).
    """

    NAME = PLANT
    PHASE = Phase.SENSE

    def __init__(
        self,
        bus: can.BusABC,
        config: PlantConfig,
        *,
        mapping: Mapping | None = None,
        sensor_period_s: float | None = None,
        truth_period_s: float | None = None,
        command_period_s: float | None = None,
        grid_s: float | None = None,
        sensors: SensorConfig | None = None,
        command_timeout_factor: float = DEFAULT_COMMAND_TIMEOUT_FACTOR,
        codec: Codec | None = None,
    ):
        super().__init__(bus, mapping=mapping, codec=codec, timeout_factor=command_timeout_factor)
        self.sensor_messages = [s.name for s in self.specs_of(SENSORS)]
        self.truth_messages = [s.name for s in self.specs_of(TRUTH)]
        self.command_messages = [s.name for s in self.specs_of(COMMANDS, self.rx)]
        self._set_periods(sensor_period_s, truth_period_s, "sensor_period_s", "truth_period_s")
        for name in self.command_messages:
            if command_period_s is not None:
                self.monitors[name].period_ns = round(command_period_s * 1e9)
        self.grid_ns = _grid_ns(grid_s, [e.period_ns * 1e-9 for e in self.tx.values()
                                         if e.mapped and e.period_ns is not None])
        self.sensor_config = sensors
        self._configure(config)
        self.demand = self.plant.i_rest  # held until the first command: the rest equilibrium
        self.driver_state = DRIVER_ON
        self.fault, self.fault_value = PlantFault.NONE, 0.0  #: the older node fault (FaultType 1..6) in force
        self._legacy_spec: FaultSpec | None = None  #: the plant fault the older one maps onto (docs/faults.md)
        self._plant_faults: list[PlantFault] = []  #: the plant kinds commanded, in injection order
        self.command_timeouts = 0
        self.config_state = CONFIG_NONE
        self._frozen: dict[str, int] = {}  #: sensor message -> its counter frozen by SENSOR_COUNTER_FREEZE
        self._ps_sensor_max = self._carried_max("supply_pressure")
        self._ps_fault_max = self.codec["PLANT_CONFIG"].message.get_signal_by_name("SupplyPressureSetting").maximum
        self._values: dict[str, float] | None = None  #: the quantities of the current sample (built once per tick)
        #: sensor message -> (quantity, writer of its invalid raw) for each sensor quantity it carries
        self._invalid_writers = {name: [(q, invalid_raw_writer(self.tx[name].encoder, self.mapping.binding(q).signal))
                                        for q in CHANNEL_QUANTITY.values() if self.mapping.available(q)
                                        and self.mapping.binding(q).message == name]
                                 for name in self.sensor_messages}
        self._invalid_now: list = []  #: writers of the frame being sent (NaN readings)
        self._invalid_on = False  #: a SENSOR_INVALID fault is active (only then a reading can be NaN)
        self._sensor_set = frozenset(self.sensor_messages)
        #: the periodic messages packed straight from Plant.values (only real quantities; others take the dict)
        for name in self.sensor_messages + self.truth_messages:
            self.tx[name].source = self.tx[name].encoder.source_kernel(PLANT_VALUE_INDEX)
        #: PLANT_STATUS's signals filled in place and packed in one compiled call (None: the dict's path)
        status = self.tx.get("PLANT_STATUS")
        self._status_array = status.codec.array() if status is not None and status.codec.takes_arrays and \
            status.codec.signal_names == _STATUS_SIGNALS else None
        self._e2e_commands = [self.monitors[n].e2e.counters for n in self.command_messages
                              if self.monitors[n].e2e is not None]

    def _set_periods(self, sensor_s: float | None, truth_s: float | None, sensor_what: str, truth_what: str) -> None:
        """Give every sensor message ``sensor_s`` and every truth message ``truth_s`` (None: keep its own)."""
        for name in self.truth_messages:
            if name in self.sensor_messages and None not in (sensor_s, truth_s) and sensor_s != truth_s:
                raise ValueError(must_be(truth_what, f"equal to {sensor_what} = {sensor_s!r} s: message {name} "
                                         "carries sensors and truth", truth_s))
        for names, period in ((self.truth_messages, truth_s), (self.sensor_messages, sensor_s)):
            for name in names:
                if period is not None:
                    self.tx[name].period_ns = round(period * 1e9)
        periods = {name: self.tx[name].period_ns * 1e-9 for name in self.sensor_messages + self.truth_messages}
        self.sensor_period_s = min((periods[n] for n in self.sensor_messages), default=None)
        self.truth_period_s = min((periods[n] for n in self.truth_messages), default=None)

    def _carried_max(self, quantity: str) -> float:
        """The largest value of ``quantity`` its signal can carry (inf when the catalogue has no such sensor)."""
        if not self.mapping.available(quantity):
            return math.inf
        b = self.mapping.binding(quantity)
        return self.mapping.decoder(b.message).limits[quantity][1]

    # -- plant ------------------------------------------------------------------------
    def _configure(self, config: PlantConfig) -> None:
        for entry in self.tx.values():
            if entry.mapped and entry.period_ns is not None:
                config.check_frame_period(entry.period_ns * 1e-9)
        config.check_frame_period(self.grid_ns * 1e-9)
        self.config = config
        self.plant = Plant(config, self.sensor_config)
        self._array_quantities = ArrayQuantities(self.plant.values, PLANT_VALUE_INDEX)
        self.plant.advance(self.plant.i_rest, config.h)  # load the compiled kernel now, not on the first frame
        self.plant.reset()
        self._sim_ns = 0
        self._grid_s = self.grid_ns * 1e-9
        self.sample = self.plant.sample()
        self._values = None

    @property
    def driver_on(self) -> bool:
        return self.driver_state == DRIVER_ON

    def start(self, now_ns: int) -> None:
        super().start(now_ns)
        self._sim_ns = now_ns - now_ns % self.grid_ns

    def _tick(self, now_ns: int) -> None:
        grid = self.grid_ns
        target = now_ns - now_ns % grid
        if self._sim_ns >= target:
            return
        advance, demand, period, on = self.plant.advance_values, self.demand, self._grid_s, self.driver_state == DRIVER_ON
        while self._sim_ns < target:
            self._truth, self._readings = advance(demand, period, on)
            self._sim_ns += grid
        self._sample = None
        self._values = None

    @property
    def sample(self) -> PlantSample:
        """The plant's sample now (built when asked: the per-cycle path reads the plant's lists)."""
        if self._sample is None:
            self._sample = self.plant.sample_of(self._truth, self._readings)
        return self._sample

    @sample.setter
    def sample(self, sample: PlantSample) -> None:
        self._sample = sample
        truth = list(sample.truth)
        truth[9] = float(truth[9])
        self._truth, self._readings = truth, tuple(sample.sensors)
        r = READING_INDEX["x"]
        self.plant.values[r:r + 4] = self._readings  # what the source kernels read until the next advance

    # -- transmission -----------------------------------------------------------------
    def quantities(self) -> dict[str, float]:
        """The sensor and truth quantities of the current sample (SI), sensor faults applied."""
        if self._values is None:
            s, o = self._readings, self._truth  # (x, p2, ps, i) and Truth's order
            self._values = {"clutch_position": s[0], "chamber_pressure": s[1], "supply_pressure": s[2],
                            "valve_current": s[3], "true_position": o[0], "true_velocity": o[1],
                            "line_pressure": o[2], "true_chamber_pressure": o[3], "spool_position": o[4],
                            "valve_flow": o[6], "actuator_flow": o[7], "true_coil_current": o[8]}
        return self._values

    def _compose(self, name: str, now_ns: int) -> dict[str, float] | None:
        if name == "PLANT_STATUS":
            return self._status_values()
        if name in self._sensor_set:
            missing = self.plant.frames_missing
            if missing and any(self.mapping.binding(CHANNEL_QUANTITY[c]).message == name for c in missing
                               if self.mapping.available(CHANNEL_QUANTITY[c])):
                return None
            if self.fault == _FREEZE:
                self._freeze_counter(name)
            if self._invalid_on:
                values = self._values if self._values is not None else self.quantities()
                invalid = [(q, w) for q, w in self._invalid_writers[name] if math.isnan(values[q])]
                if invalid:  # a NaN reading goes out as its signal's invalid raw (written in _mangle)
                    self._invalid_now = [w for _, w in invalid]
                    return {**values, **{q: sum(self.mapping.decoder(name).limits[q]) / 2 for q, _ in invalid}}
        if self.tx[name].source is not None:
            return self._array_quantities  # Plant.values by name (packed by the source kernel)
        return self._values if self._values is not None else self.quantities()

    def _freeze_e2e(self, frozen: bool) -> None:
        """SENSOR_COUNTER_FREEZE through the E2E senders' own freeze: their counter repeats, the CRC stays valid."""
        for name in self.sensor_messages:
            e2e = self.tx[name].e2e
            if e2e is not None:
                e2e.freeze() if frozen else e2e.release()

    def _freeze_counter(self, name: str) -> None:
        """The next frame of ``name`` repeats the alive counter it had when the fault began (a message
        without E2E; an E2E counter is frozen by its sender, :meth:`_freeze_e2e`)."""
        encoder = self.tx[name].encoder
        if encoder.e2e is None and encoder.spec.alive_counter is not None:
            frozen = self._frozen.setdefault(name, encoder.alive)
            encoder.alive = (frozen - 1) % encoder.spec.alive_counter[1]

    def _status(self) -> dict[str, float]:
        """PLANT_STATUS's signals now, by name."""
        values = self._status_values()
        return dict(zip(_STATUS_SIGNALS, values.tolist())) if type(values) is not dict else values

    def _status_values(self):
        """PLANT_STATUS's signals now: its array filled in place (a status frame every 10 ms is the
        plant cycle's most expensive one: a dict of enumerations and a Python pack cost 15-25 us more
        than the other cycles, the plant's p99), or a dict where the codec has no compiled path."""
        errors = 0
        for counters in self._e2e_commands:
            errors += counters.errors
        values = (self.driver_state, _HYSTERESIS_CODE[self._truth[9]], self._active_fault(),
                  min(self.command_timeouts, 255), min(errors, 255), min(self.frames_rejected, 63),
                  min(self.values_clipped, 63), self.config_state, round(self._sim_ns * 1e-9, 3) % 16777.0)
        array = self._status_array
        if array is None:
            return dict(zip(_STATUS_SIGNALS, values))
        array[:] = values
        return array

    def _mangle(self, name: str, data):
        if self._invalid_now and name in self._sensor_set:
            data = bytearray(data)
            for write in self._invalid_now:
                write(data)
            self._invalid_now = []
            e2e = self.tx[name].e2e
            if e2e is not None:
                e2e.protect(data, e2e.counter)  # the same counter, the CRC over the invalid raw
        if self.fault == _CRC_CORRUPT and name in self._sensor_set:
            e2e = self.tx[name].e2e
            if e2e is not None:
                data = bytearray(data)
                data[e2e.settings.crc_byte] ^= 0x01
        return data

    # -- reception --------------------------------------------------------------------
    def _check(self, name: str, values: dict[str, float]) -> str | None:
        if name == "PLANT_CONFIG":
            result = self._config_from(values)
            return result if isinstance(result, str) else None
        if name == "PLANT_FAULT":
            return self._fault_problem(values)
        if name in self.command_messages and values.get("driver_enable") == UNMAPPED:
            binding = self.mapping.binding("driver_enable")
            return f"{name}.{binding.signal}: a value the mapping gives no bench name (OFF or ON)"
        return None

    def _on_rejected(self, name: str, kind: str, detail: str, now_ns: int) -> None:
        if name == "PLANT_CONFIG":
            self.config_state = CONFIG_REFUSED  # the answer, in the next PLANT_STATUS

    def _on_message(self, name: str, values: dict[str, float], now_ns: int) -> None:
        if name in self.command_messages:
            self._on_command(values, now_ns)
        elif name == "PLANT_CONFIG":
            self._on_config(values)
        elif name == "PLANT_FAULT":
            self._on_fault(values)

    def _on_command(self, values: dict[str, float], now_ns: int) -> None:
        if self.fault == PlantFault.COMMAND_IGNORED:
            return
        if self.driver_state == DRIVER_OFF_TIMEOUT:
            log.warning("PLANT: valve command back at t=%.6f s, driver on again", now_ns * 1e-9)
        if "current_demand" in values:
            self.demand = values["current_demand"]
        if "driver_enable" in values:
            self.driver_state = DRIVER_ON if values["driver_enable"] == DriverEnable.ON else DRIVER_OFF_BY_COMMAND
        elif self.driver_state == DRIVER_OFF_TIMEOUT:
            self.driver_state = DRIVER_ON  # the catalogue has no driver enable: a command drives the valve

    def _on_timeout(self, name: str, now_ns: int) -> None:
        if name not in self.command_messages:
            return
        self.command_timeouts += 1
        self.driver_state = DRIVER_OFF_TIMEOUT
        self.rate_limited.warning("command timeout", now_ns, "PLANT: %s timed out at t=%.6f s: valve driver off "
                                  "(zero current)", name, now_ns * 1e-9)

    def _on_e2e_error(self, name: str, status: E2ECheckStatus, now_ns: int) -> None:
        self.rate_limited.warning(f"{name} e2e", now_ns, "PLANT: %s rejected (%s) at t=%.6f s; last valid command "
                                  "held", name, status.value, now_ns * 1e-9)

    def _config_from(self, signals: dict[str, float]):
        """The (preset, PlantConfig, sensor period, truth period) a PLANT_CONFIG asks for, or why not."""
        preset = PIPELINE_BY_CHOICE.get(int(signals["Pipeline"]))
        if preset is None:
            return must_be("PLANT_CONFIG.Pipeline", f"one of {sorted(PIPELINE_BY_CHOICE)}", int(signals["Pipeline"]))
        ps = signals["SupplyPressureSetting"]
        if not self.config.p0 < ps <= self._ps_sensor_max:
            return must_be("PLANT_CONFIG.SupplyPressureSetting",
                           f"above p0 = {self.config.p0:g} Pa and within the supply pressure sensor's range "
                           f"(<= {self._ps_sensor_max:g} Pa)", ps)
        grid_s = self.grid_ns * 1e-9
        for key in ("SensorPeriod", "TruthPeriod"):
            period_ns = round(signals[key] * 1e9)
            if period_ns % self.grid_ns:
                return must_be(f"PLANT_CONFIG.{key}", f"a multiple of the plant's grid {grid_s:g} s", signals[key])
        shared = [n for n in self.truth_messages if n in self.sensor_messages]
        if shared and round(signals["SensorPeriod"] * 1e9) != round(signals["TruthPeriod"] * 1e9):
            return must_be("PLANT_CONFIG.TruthPeriod", f"equal to SensorPeriod: {shared[0]} carries sensors and "
                           "truth", signals["TruthPeriod"])
        try:
            config = PlantConfig.from_preset(preset, **_overrides(self.config, ps=ps))
        except ValueError as exc:
            return f"PLANT_CONFIG: {exc}"
        if not signals["ResetToRest"] and (config.l, config.beta_e, config.ps) != (self.config.l, self.config.beta_e,
                                                                                    self.config.ps):
            return must_be("PLANT_CONFIG.ResetToRest", "YES to change the pipeline or the supply pressure", "NO",
                           literal=True)
        return preset, config, signals["SensorPeriod"], signals["TruthPeriod"]

    def _on_config(self, signals: dict[str, float]) -> None:
        preset, config, sensor_period_s, truth_period_s = self._config_from(signals)  # checked by _check
        self._set_periods(sensor_period_s, truth_period_s, "PLANT_CONFIG.SensorPeriod", "PLANT_CONFIG.TruthPeriod")
        self.config_state = CONFIG_APPLIED
        if not signals["ResetToRest"]:
            log.info("PLANT: periods changed to %g s (sensor) and %g s (truth)", sensor_period_s, truth_period_s)
            return
        sim_ns = self._sim_ns
        self._configure(config)
        self._sim_ns = sim_ns  # the node's time goes on; the plant restarts at rest
        self.demand = self.plant.i_rest
        log.info("PLANT: reconfigured to %s, ps=%.0f Pa, reset to rest", preset, config.ps)

    def _fault_problem(self, values: dict[str, float]) -> str | None:
        request = fault_request(values)
        if isinstance(request, str):
            return request
        spec = request.spec
        if spec is not None and spec.kind is FaultKind.SUPPLY_STEP and not spec.magnitude <= self._ps_fault_max:
            return must_be(f"PLANT_FAULT.FaultValue", f"a supply pressure above p0 = {self.config.p0:g} Pa and at "
                           f"most {self._ps_fault_max:g} Pa", spec.magnitude)
        if spec is not None:
            try:
                self.plant.check(spec)
            except ValueError as exc:
                return f"PLANT_FAULT ({request.fault.name}): {exc}"
        return None

    def _on_fault(self, signals: dict[str, float]) -> None:
        request: FaultRequest = fault_request(signals)  # checked by _check
        if request.fault == PlantFault.NONE:
            self._set_legacy(PlantFault.NONE, 0.0, None)
            self.plant.clear()
            self._plant_faults.clear()
        elif request.kind is None:
            if not request.clear:
                self._set_legacy(request.fault, request.value, request.spec)
            elif request.fault == self.fault:
                self._set_legacy(PlantFault.NONE, 0.0, None)
        elif request.clear:
            self.plant.clear(request.kind, request.channel)
            self._plant_faults = [f for f in self._plant_faults if f != request.fault or not self._active(f)]
        else:
            self.plant.inject(request.spec)
            self._plant_faults = [f for f in self._plant_faults if f != request.fault] + [request.fault]
        self._values = None
        self._invalid_on = any(f.spec.kind is FaultKind.SENSOR_INVALID for f in self.plant.active_faults)
        what = "cleared" if request.clear else "injected"
        log.warning("PLANT: fault %s %s (%s)", request.fault.name, what, request.spec or f"value {request.value:g}")

    def _set_legacy(self, fault: PlantFault, value: float, spec: FaultSpec | None) -> None:
        """Put the older node fault ``fault`` in force (it replaces the previous one, as it always did)."""
        old = self._legacy_spec
        if old is not None:
            self.plant.clear(old.kind, old.channel)
        if spec is not None:
            self.plant.inject(spec)
        self.fault, self.fault_value, self._legacy_spec = fault, value, spec
        self._frozen.clear()
        self._freeze_e2e(fault == PlantFault.SENSOR_COUNTER_FREEZE)

    def _active(self, fault: PlantFault) -> bool:
        return any(fault_type_of(f.spec.kind) == fault for f in self.plant.active_faults)

    def _active_fault(self) -> PlantFault:
        """PLANT_STATUS.ActiveFault: the older fault in force, else the last plant fault still active."""
        if self.fault != PlantFault.NONE:
            return self.fault
        for fault in reversed(self._plant_faults):
            if self._active(fault):
                return fault
        return PlantFault.NONE


def _overrides(config: PlantConfig, **changes) -> dict:
    """The configuration's non-pipeline values, to carry over a pipeline change."""
    keep = {f: getattr(config, f) for f in config.__dataclass_fields__ if f not in ("l", "beta_e")}
    return {**keep, **changes}


def _grid_ns(grid_s: float | None, periods: list[float]) -> int:
    if grid_s is not None:
        if isinstance(grid_s, bool) or not isinstance(grid_s, (int, float)) or not 0 < grid_s < math.inf:
            raise ValueError(must_be("grid_s", "a period > 0 s", grid_s))
        return int(round(grid_s * 1e9))
    ns = [int(round(p * 1e9)) for p in periods]
    return math.gcd(*ns)
