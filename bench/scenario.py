"""Scenarios: what a run does, read from TOML.

A scenario file has these tables (every key optional except ``[[shift]]``; a user's file
overrides the built-in defaults below it, and ``base = "<built-in name>"`` starts from a
built-in scenario instead)::

    name = "demo"
    clock = "lockstep"                 # or "realtime"
    lead_in = 0.05                     # s before the first request
    [catalogue]                        # the ECU's communication matrix; default: the project's own
    dbc = "supplier_ecu.dbc"           # DBC, ARXML or KCD (relative to this file)
    mapping = "supplier_ecu.toml"      # which of its signals carries each quantity (dbc/mappings/)
    [plant]
    pipeline = "short-rigid"           # short-rigid, long-rigid, short-flexible, long-flexible
    ps = 5.0e6                         # any PlantConfig field of docs/model.md section 3, SI units
    l = 0.8                            # (l and beta_e override the preset's line)
    sensor_period = 0.001              # s, every sensor message (default: each one's catalogue period)
    truth_period = 0.001               # s, every truth message (default: the catalogue's, 1 ms)
    [ecu]
    Ts = 0.002                         # s, sampling time; the command messages go out every Ts
    computation_delay = false
    controller = "paper"               # or "enhanced" (soft_ecu.enhanced)
    status_period = 0.001              # s, every status message (default: the catalogue's)
    [thresholds]                       # pass/fail; a [[shift]] may carry its own table
    rms_error = 1.0e-3                 # m
    max_error = 2.0e-3                 # m
    opening_time = 0.5                 # s
    closing_time = 0.6                 # s
    traction_interruption = 0.8        # s
    timeouts = 0                       # message timeouts allowed
    e2e_errors = 0                     # E2E errors allowed
    overruns = 0                       # realtime: deadlines each node may skip (no default: not judged)
    lateness_p99 = 0.0005              # realtime: s, each node's 99th percentile lateness (no default)
    [[shift]]
    command = "full"                   # full, open, close
    T = 0.25                           # s, shift time
    dwell = 0.3                        # s after the shift before the next request
    [[fault]]                          # optional fault injection in the plant (docs/faults.md)
    at = 1.0                           # s
    type = "SENSOR_STUCK"              # a PLANT_FAULT.FaultType name (a plant fault kind or an older fault)
    channel = "POSITION"               # the sensor of a SENSOR_* kind (POSITION, CHAMBER_PRESSURE, ...)
    value = 0.004                      # the magnitude in the kind's unit (default 0)
    rate = 0.0                         # SENSOR_DRIFT's rate [unit/s], SUPPLY_RAMP's fall [Pa/s]
    seed = 0                           # SENSOR_NOISE's seed
    duration = 0.1                     # s; then the fault is cleared (default: active to the end)
    expect_fault = "POSITION_RATE"     # optional: the ECU fault code the run must show
    [[bus_fault]]                      # optional fault of the transport (hil_common.bus_faults)
    at = 1.0                           # s
    kind = "drop"                      # drop, drop_burst, delay, bad_crc, counter_freeze, counter_jump,
                                       # wrong_length, reorder, silent, babble
    message = "SENSOR_FRAME"           # a message of the ECU's catalogue (silent: node = "PLANT" or "ECU")
    magnitude = 0.5                    # per kind: probability, frames, s, bytes, counts, share of the wire
    duration = 0.1                     # s; absent: to the end of the run
    seed = 1                           # drop, bad_crc: the generator's seed
    expect_fault = "SENSOR_TIMEOUT"    # optional, as for [[fault]]

Validation is complete before a run opens or writes anything: every value's type (a boolean is
never a number), range and unit; every table; the catalogue and its mapping (every problem one
line naming the file, the message and the signal: :func:`hil_common.mapping.load_mapping`); and
every combination the run depends on: each period a whole number of microseconds and a multiple of
the plant step ``h``, the lockstep tick (the greatest common divisor of the periods) and the
realtime plant grid multiples of ``h``, a supply pressure the sensor can measure. A bad value
raises :class:`ConfigError` naming its key. Paths in ``[catalogue]`` are resolved when the
scenario is read (relative to its file) and kept absolute, so the ``scenario.json`` a run hands to
its node processes and to ``report`` names the same files.
"""

from __future__ import annotations

import copy
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from hil_common.bus_faults import BusFaultSpec, parse_bus_faults
from hil_common.contract import cycle_time_s, load_database
from hil_common.enums import FaultCode, PlantFault
from hil_common.errors import ConfigError, must_be
from hil_common.mapping import Mapping, load_mapping, project_mapping
from hil_common.quantities import COMMANDS as COMMAND_GROUP
from hil_common.quantities import SENSORS, STATUS, TRUTH
from hil_common.shift import DURATION_FRACTION, SETTLE_FRACTION, SHIFT_KINDS
from hil_common.textfile import read_text
from plant_emulator.config import PIPELINE_PRESETS, PlantConfig
from plant_emulator.fault_frames import fault_request, fault_signals, kind_of
from plant_emulator.faults import Channel, check_against

BUILTIN_PACKAGE = "bench.scenarios"
COMMANDS = SHIFT_KINDS
#: a [[fault]]'s types: PLANT_FAULT.FaultType's names (the fault code is the table's value)
FAULT_TYPES = tuple(f.name for f in PlantFault if f != PlantFault.NONE)
#: what an expect_fault may name: ECU_STATUS.FaultCode's names
ECU_FAULT_CODES = tuple(f.name for f in FaultCode if f != FaultCode.NONE)
CONTROLLER_PATTERN = re.compile(r"[a-z][a-z0-9_]{0,31}")  #: a control law's name (the soft ECU checks it is one)
PERIOD_US_RANGE = (10, 65535)  #: periods travel in PLANT_CONFIG / LOCKSTEP_SYNC as 16-bit microseconds
MAX_TIME_S = 86400.0  #: lead-in, dwell, fault times and durations
MAX_SHIFTS = 255  #: request ids 1..255 stay unique
MAX_MODES = 32
MAX_TABLE_POINTS = 1000
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")  #: a scenario name is part of a folder name

DEFAULTS: dict[str, Any] = {
    "name": "unnamed",
    "description": "",
    "clock": "lockstep",
    "lead_in": 0.05,
    "plant": {"pipeline": "short-rigid"},
    "ecu": {"Ts": 0.002, "computation_delay": False, "controller": "paper"},
    "thresholds": {"rms_error": 1.0e-3, "max_error": 2.0e-3, "opening_time": 0.5, "closing_time": 0.6,
                   "traction_interruption": 0.8, "timeouts": 0, "e2e_errors": 0},
}
#: realtime budgets without a default (bench.runtime_report): overruns per node, each node's p99 lateness [s]
_RUNTIME_THRESHOLDS = ("overruns", "lateness_p99")
_THRESHOLD_KEYS = tuple(DEFAULTS["thresholds"]) + _RUNTIME_THRESHOLDS
_COUNT_THRESHOLDS = ("timeouts", "e2e_errors", "overruns")
_PLANT_FIELDS = set(PlantConfig.__dataclass_fields__)  # l and beta_e override the preset's
_PERIODS = (("plant", "sensor_period"), ("plant", "truth_period"), ("ecu", "Ts"), ("ecu", "status_period"))
_CATALOGUE_KEYS = ("dbc", "mapping")


@dataclass(frozen=True)
class ShiftStep:
    command: str
    T: float
    dwell: float
    thresholds: dict[str, float]
    t_request: float  #: when the bench sends the request (s from the start)

    @property
    def t_done(self) -> float:
        """When the ECU's reference has settled after the movement."""
        return self.t_request + (DURATION_FRACTION[self.command] + SETTLE_FRACTION) * self.T


@dataclass(frozen=True)
class FaultStep:
    """One [[fault]]: the PLANT_FAULT ``type`` injected at ``at`` and cleared ``duration`` later.

    ``channel`` is the sensor of a SENSOR_* kind (a ``Channel`` name, else None), ``value`` the
    magnitude, ``rate`` the drift or ramp rate, ``seed`` the noise seed (docs/faults.md);
    :meth:`signals` are the PLANT_FAULT signals that command it.
    """

    at: float
    type: str
    value: float
    duration: float | None
    expect_fault: str | None
    channel: str | None = None
    rate: float = 0.0
    seed: int = 0

    def signals(self, clear: bool = False) -> dict[str, float]:
        """The PLANT_FAULT signals injecting this fault, or clearing it (``clear``)."""
        if clear:
            return fault_signals(self.type, channel=self.channel or 0, clear=True)
        return fault_signals(self.type, channel=self.channel or 0, value=self.value, rate=self.rate, seed=self.seed)


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    clock: str
    lead_in: float
    plant: dict[str, Any]
    ecu: dict[str, Any]
    thresholds: dict[str, float]
    shifts: tuple[ShiftStep, ...]
    faults: tuple[FaultStep, ...] = field(default=())
    source: str = "<built-in>"
    raw: dict[str, Any] = field(default_factory=dict, compare=False)
    #: the ECU's catalogue through its mapping (the [catalogue] table; the project's own by default)
    mapping: Mapping = field(default_factory=project_mapping, compare=False, repr=False)
    #: faults of the transport ([[bus_fault]], hil_common.bus_faults)
    bus_faults: tuple[BusFaultSpec, ...] = field(default=())

    @property
    def duration(self) -> float:
        """Total run time: the last shift settled plus its dwell (and any fault's end)."""
        end = max((s.t_done + s.dwell for s in self.shifts), default=self.lead_in)
        for f in (*self.faults, *self.bus_faults):
            end = max(end, f.at + (f.duration or 0.0) + 0.1)
        return end

    def plant_config(self) -> PlantConfig:
        overrides = {k: v for k, v in self.plant.items() if k in _PLANT_FIELDS}
        try:
            return PlantConfig.from_preset(self.plant["pipeline"], **overrides)
        except ValueError as exc:
            raise ConfigError(f"scenario {self.name!r} [plant]: {exc}") from exc

    @property
    def Ts(self) -> float:
        return float(self.ecu["Ts"])

    @property
    def periods(self) -> dict[str, float]:
        """The period [s] of every periodic message of the run, by name: the catalogue's, with the
        scenario's sensor, truth and status periods over it, and the command messages at Ts."""
        return run_periods(self.mapping, self.plant, self.ecu)

    @property
    def sensor_period_s(self) -> float | None:
        """The scenario's period of the sensor messages; None: each one's catalogue period."""
        return self.plant.get("sensor_period")

    @property
    def truth_period_s(self) -> float | None:
        return self.plant.get("truth_period")

    @property
    def status_period_s(self) -> float | None:
        return self.ecu.get("status_period")

    @property
    def lockstep_tick_s(self) -> float:
        """The largest tick every period of the run is a multiple of (whole microseconds)."""
        return math.gcd(_us(self.Ts), *(_us(p) for p in self.periods.values())) / 1e6

    @property
    def realtime_grid_s(self) -> float:
        """The realtime plant grid: the gcd of the periods of the messages the plant sends and Ts."""
        return _plant_grid_us(self.mapping, self.periods, self.Ts) / 1e6


def run_periods(mapping: Mapping, plant: dict[str, Any], ecu: dict[str, Any]) -> dict[str, float]:
    """Periods of a run's periodic messages (see :attr:`Scenario.periods`)."""
    out = {m.name: cycle_time_s(m) for m in load_database().messages
           if m.cycle_time and m.name in mapping.catalogue.own and m.name not in mapping.messages}
    given = {SENSORS: plant.get("sensor_period"), TRUTH: plant.get("truth_period"), STATUS: ecu.get("status_period"),
             COMMAND_GROUP: ecu["Ts"]}
    for spec in mapping.messages.values():
        period = spec.period_s
        for group in spec.groups:  # a message with sensors and truth: equal periods (checked in _timing)
            if given.get(group) is not None:
                period = given[group]
        if period is not None:
            out[spec.name] = float(period)
    return out


def _plant_grid_us(mapping: Mapping, periods: dict[str, float], Ts: float) -> int:
    sent = [periods[s.name] for s in mapping.sent_by("PLANT") if s.name in periods]
    return math.gcd(_us(Ts), *(_us(p) for p in sent))


def plant_status_period_s() -> float:
    """PLANT_STATUS's cycle time (the DBC's): part of the lockstep tick."""
    return cycle_time_s(load_database().get_message_by_name("PLANT_STATUS"))


def _us(period_s: float) -> int:
    return int(round(period_s * 1e6))


def builtin_names() -> list[str]:
    return sorted(p.name[:-5] for p in resources.files(BUILTIN_PACKAGE).iterdir() if p.name.endswith(".toml"))


def load(name_or_path: str | None, overrides: dict[str, Any] | None = None, *,
         replace: dict[str, Any] | None = None) -> Scenario:
    """A built-in scenario by name, or a TOML file; ``None`` is the built-in demo.

    ``overrides`` are merged into the scenario's tables; ``replace`` replaces whole tables (the
    command line's ``--dbc``/``--mapping`` replace its [catalogue]). ``[catalogue]`` paths in a
    file are relative to its folder; in ``overrides`` and ``replace`` to the working directory.
    """
    if name_or_path is None:
        name_or_path = "demo"
    if not isinstance(name_or_path, str) or not name_or_path.strip():
        raise ConfigError(must_be("scenario", "a built-in scenario name or a TOML file", name_or_path))
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists() or "/" in name_or_path:
        data, source = parse_toml(read_text(path, "scenario"), str(path)), str(path)
        _resolve_catalogue_paths(data, path.parent)
    else:
        data, source = _builtin(name_or_path), f"<built-in {name_or_path}>"
    if "base" in data:
        base = data.pop("base")
        if not isinstance(base, str):
            raise ConfigError(must_be("base", f"the name of a built-in scenario ({builtin_names()})", base))
        data = _merge(_builtin(base), data)
    data = _merge(data, overrides or {})
    data.update(copy.deepcopy(replace or {}))
    return from_dict(data, source)


def load_json(path: str | Path, what: str, overrides: dict[str, Any] | None = None, *,
              replace: dict[str, Any] | None = None) -> Scenario:
    """A resolved scenario as a run folder's ``scenario.json`` holds it (``replace``: whole tables instead of its own)."""
    text = read_text(path, what)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(must_be(what, "a JSON document", f"{str(path)!r}: {exc}", literal=True)) from None
    if not isinstance(data, dict):
        raise ConfigError(must_be(what, "a JSON object (a scenario)", f"{str(path)!r} holding a "
                                  f"{type(data).__name__}", literal=True))
    data = _merge(data, overrides or {})
    data.update(copy.deepcopy(replace or {}))
    try:
        return from_dict(data, str(path))
    except ConfigError as exc:
        raise ConfigError(f"`{what}` {str(path)!r}: {exc}") from None


def _resolve_catalogue_paths(data: dict[str, Any], folder: Path) -> None:
    """Make the [catalogue] paths of ``data`` absolute, relative to ``folder`` (checked later)."""
    table = data.get("catalogue")
    if isinstance(table, dict):
        for key in _CATALOGUE_KEYS:
            if isinstance(table.get(key), str) and table[key].strip():
                table[key] = str((folder / table[key]).resolve())


def parse_toml(text: str, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(must_be("scenario", "valid TOML", f"{source!r}: {exc}", literal=True)) from None


def _builtin(name: str) -> dict[str, Any]:
    file = resources.files(BUILTIN_PACKAGE) / f"{name}.toml"
    if not NAME_PATTERN.fullmatch(name) or not file.is_file():
        raise ConfigError(must_be("scenario", f"a TOML file or one of the built-in scenarios {builtin_names()}", name))
    return tomllib.loads(file.read_text(encoding="utf-8"))


def merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``over`` merged into a copy of ``base``, table by table."""
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


_merge = merge


def from_dict(data: dict[str, Any], source: str = "<dict>") -> Scenario:
    """Validate a scenario completely; every error names the key and what was expected."""
    if not isinstance(data, dict):
        raise ConfigError(must_be("scenario", "a table", data))
    data = merge(DEFAULTS, data)
    _only(data, ("name", "description", "clock", "lead_in", "catalogue", "plant", "ecu", "thresholds", "shift",
                 "fault", "bus_fault"), "")
    name = data["name"]
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
        raise ConfigError(must_be("name", "1..64 letters, digits, '.', '_' or '-' (it names the run folder)", name))
    if not isinstance(data["description"], str):
        raise ConfigError(must_be("description", "a string", data["description"]))
    clock = _choice(data, "clock", ("lockstep", "realtime"), "")
    lead_in = _number(data, "lead_in", "", minimum=0.0, exclusive=False, maximum=MAX_TIME_S)
    mapping = _catalogue(data)
    plant = _plant(data["plant"], mapping)
    ecu = _ecu(data["ecu"])
    _timing(plant, ecu, mapping)
    thresholds = _thresholds(data["thresholds"], "thresholds.")
    shifts = _shifts(data.get("shift"), thresholds, lead_in)
    config = PlantConfig.from_preset(plant["pipeline"], **{k: v for k, v in plant.items() if k in _PLANT_FIELDS})
    faults = tuple(_fault(f, k, config) for k, f in enumerate(_list(data, "fault")))
    bus_faults = parse_bus_faults(data.get("bus_fault"), mapping, ECU_FAULT_CODES)
    return Scenario(name, data["description"], clock, lead_in, plant, ecu, thresholds, shifts, faults, source, data,
                    mapping, bus_faults)


# -- tables ------------------------------------------------------------------------------
def _catalogue(data: dict[str, Any]) -> Mapping:
    """The [catalogue] table's mapping, loaded and validated (its paths made absolute in ``data``)."""
    if "catalogue" not in data:
        return project_mapping()
    table = _table(data["catalogue"], "catalogue")
    _only(table, _CATALOGUE_KEYS, "catalogue.")
    paths = {}
    for key in _CATALOGUE_KEYS:
        value = table.get(key)
        if value is None:
            continue
        if not isinstance(value, str) or not value.strip():
            raise ConfigError(must_be(f"catalogue.{key}", "a file name", value))
        paths[key] = str(Path(value).resolve())
    if not paths:
        return project_mapping()
    table.update(paths)  # absolute from here on: scenario.json names the same files wherever it is read
    return load_mapping(paths.get("mapping"), paths.get("dbc"))


def _plant(table: Any, mapping: Mapping) -> dict[str, Any]:
    table = _table(table, "plant")
    _only(table, ("pipeline", "sensor_period", "truth_period", *sorted(_PLANT_FIELDS)), "plant.")
    _choice(table, "pipeline", tuple(PIPELINE_PRESETS), "plant.")
    out = {"pipeline": table["pipeline"]}
    for key, value in table.items():
        if key == "pipeline":
            continue
        if key.endswith("_table"):
            out[key] = _curve(value, f"plant.{key}")
        elif key == "n_modes":
            out[key] = _whole(table, key, "plant.", minimum=1, maximum=MAX_MODES)
        else:
            out[key] = _number(table, key, "plant.")
    try:
        config = PlantConfig.from_preset(out["pipeline"], **{k: v for k, v in out.items() if k in _PLANT_FIELDS})
    except ValueError as exc:
        raise ConfigError(f"[plant]: {exc}") from exc
    if mapping.available("supply_pressure"):
        b = mapping.binding("supply_pressure")
        ps_max = mapping.decoder(b.message).limits["supply_pressure"][1]
        if config.ps > ps_max:
            raise ConfigError(must_be("plant.ps", f"within the supply pressure sensor's range ({b.message}.{b.signal} "
                                      f"<= {ps_max:g} Pa)", config.ps))
    return out


def _curve(value: Any, where: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """A table ``[[x...], [y...]]`` of numbers (booleans are not numbers)."""
    if not (isinstance(value, list) and len(value) == 2 and all(isinstance(row, list) for row in value)):
        raise ConfigError(must_be(where, "[[x values...], [y values...]]", value))
    for row in value:
        if len(row) > MAX_TABLE_POINTS:
            raise ConfigError(must_be(where, f"at most {MAX_TABLE_POINTS} points", f"{len(row)}", literal=True))
        for item in row:
            if isinstance(item, bool) or not isinstance(item, (int, float)) or not math.isfinite(item):
                raise ConfigError(must_be(where, "a table of finite numbers", item))
    return tuple(float(v) for v in value[0]), tuple(float(v) for v in value[1])


def _ecu(table: Any) -> dict[str, Any]:
    table = _table(table, "ecu")
    _only(table, ("Ts", "computation_delay", "status_period", "controller"), "ecu.")
    out = {key: _number(table, key, "ecu.") for key in ("Ts", "status_period") if key in table}
    value = table.get("computation_delay", False)
    if not isinstance(value, bool):
        raise ConfigError(must_be("ecu.computation_delay", "true or false", value))
    out["computation_delay"] = value
    controller = table.get("controller")
    if not isinstance(controller, str) or not CONTROLLER_PATTERN.fullmatch(controller):
        raise ConfigError(must_be("ecu.controller", "the name of a control law (paper, enhanced)", controller))
    out["controller"] = controller  # the soft ECU checks it is one of its laws (before anything starts)
    return out


def _timing(plant: dict[str, Any], ecu: dict[str, Any], mapping: Mapping) -> None:
    """Every period, and what the run computes from them, fits the plant step and the frames."""
    h = plant.get("h", PlantConfig.__dataclass_fields__["h"].default)
    tables = {"plant": plant, "ecu": ecu}
    lo, hi = PERIOD_US_RANGE
    for table, key in _PERIODS:
        if key not in tables[table]:
            continue
        period = tables[table][key]
        us = period * 1e6
        if not lo <= round(us) <= hi or abs(us - round(us)) > 1e-6:
            raise ConfigError(must_be(f"{table}.{key}", f"a whole number of microseconds in {lo}..{hi} us", period))
        if not _multiple(period, h):
            raise ConfigError(must_be(f"{table}.{key}", f"a multiple of the plant step plant.h = {h!r} s", period))
    shared = [s.name for s in mapping.messages_of(SENSORS) if TRUTH in s.groups]
    if shared and None not in (plant.get("sensor_period"), plant.get("truth_period")) and \
            plant["sensor_period"] != plant["truth_period"]:
        raise ConfigError(must_be("plant.truth_period", f"equal to plant.sensor_period = {plant['sensor_period']!r} s "
                                  f"(message {shared[0]} of {mapping.catalogue.ecu.path.name} carries sensors and "
                                  "truth)", plant["truth_period"]))
    periods = run_periods(mapping, plant, ecu)
    for name, period in periods.items():
        if not _multiple(period, h):
            raise ConfigError(must_be(f"the period of message {name}", f"a multiple of the plant step plant.h = {h!r} s",
                                      period))
    tick = math.gcd(_us(ecu["Ts"]), *(_us(p) for p in periods.values())) * 1e-6
    if not _multiple(tick, h):
        raise ConfigError(must_be("the periods' lockstep tick", f"a multiple of the plant step plant.h = {h!r} s "
                                  "(make every period a multiple of it)", tick))
    grid = _plant_grid_us(mapping, periods, ecu["Ts"]) * 1e-6
    if not _multiple(grid, h):
        raise ConfigError(must_be("the realtime plant grid (gcd of Ts, sensor_period, truth_period)",
                                  f"a multiple of the plant step plant.h = {h!r} s", grid))


def _multiple(period: float, step: float) -> bool:
    ratio = period / step
    return round(ratio) >= 1 and abs(ratio - round(ratio)) <= 1e-9 * ratio


def _thresholds(table: Any, where: str) -> dict[str, float]:
    table = _table(table, where.rstrip("."))
    _only(table, _THRESHOLD_KEYS, where)
    out = {}
    for key in table:
        if key in _COUNT_THRESHOLDS:
            out[key] = float(_whole(table, key, where, minimum=0))
        else:
            out[key] = _number(table, key, where, minimum=0.0, exclusive=False)
    return out


def _shifts(items: Any, thresholds: dict[str, float], lead_in: float) -> tuple[ShiftStep, ...]:
    if not isinstance(items, list) or not items:
        raise ConfigError(must_be("shift", "at least one [[shift]] table", items))
    if len(items) > MAX_SHIFTS:
        raise ConfigError(must_be("shift", f"at most {MAX_SHIFTS} [[shift]] tables", len(items)))
    t, steps = lead_in, []
    for k, item in enumerate(items):
        where = f"shift[{k}]."
        item = _table(item, where.rstrip("."))
        _only(item, ("command", "T", "dwell", "thresholds"), where)
        command = _choice(item, "command", COMMANDS, where)
        T = _number(item, "T", where, minimum=0.05, exclusive=False, maximum=10.0)
        dwell = _number({"dwell": item.get("dwell", 0.2)}, "dwell", where, minimum=0.0, exclusive=False,
                        maximum=MAX_TIME_S)
        own = {**thresholds, **_thresholds(item.get("thresholds", {}), where + "thresholds.")}
        step = ShiftStep(command, T, dwell, own, round(t, 9))
        steps.append(step)
        t = step.t_done + dwell
    return tuple(steps)


def _fault(item: Any, k: int, config: PlantConfig) -> FaultStep:
    where = f"fault[{k}]."
    item = _table(item, where.rstrip("."))
    _only(item, ("at", "type", "channel", "value", "rate", "seed", "duration", "expect_fault"), where)
    at = _number(item, "at", where, minimum=0.0, exclusive=False, maximum=MAX_TIME_S)
    kind_name = _choice(item, "type", FAULT_TYPES, where)
    kind = kind_of(PlantFault[kind_name])
    channel = None
    if kind is not None and kind.is_sensor:
        channel = _choice(item, "channel", tuple(c.name for c in Channel), where)
    elif "channel" in item:
        raise ConfigError(must_be(f"{where}channel", f"absent ({kind_name} is not a sensor fault)", item["channel"]))
    value = _number(item, "value", where) if "value" in item else 0.0
    if abs(value) > 1e30:
        raise ConfigError(must_be(f"{where}value", "within +-1e30 (PLANT_FAULT.FaultValue)", value))
    rate = _number(item, "rate", where) if "rate" in item else 0.0
    seed = _whole(item, "seed", where, minimum=0, maximum=127) if "seed" in item else 0
    step = FaultStep(at, kind_name, value, None, None, channel, rate, seed)
    _check_fault(step, where, config)
    duration = _number(item, "duration", where, minimum=0.0, maximum=MAX_TIME_S) if "duration" in item else None
    expect = _choice(item, "expect_fault", ECU_FAULT_CODES, where) if "expect_fault" in item else None
    return FaultStep(at, kind_name, value, duration, expect, channel, rate, seed)


def _check_fault(step: FaultStep, where: str, config: PlantConfig) -> None:
    """What the plant node would refuse of ``step``, refused now (the plant's own words, the step's keys)."""
    signal = load_database().get_message_by_name("PLANT_FAULT").get_signal_by_name("FaultRampRate")
    if step.type == "SUPPLY_RAMP" and not (0 < step.rate <= signal.maximum and step.rate % signal.scale == 0):
        raise ConfigError(must_be(f"{where}rate", f"a fall rate in Pa/s, a multiple of {signal.scale:g} up to "
                                  f"{signal.maximum:g} (PLANT_FAULT.FaultRampRate)", step.rate))
    if step.type not in ("SENSOR_DRIFT", "SUPPLY_RAMP") and step.rate != 0.0:
        raise ConfigError(must_be(f"{where}rate", f"absent ({step.type} has no rate)", step.rate))
    if step.type in ("SUPPLY_PRESSURE", "SUPPLY_STEP"):
        ps_max = load_database().get_message_by_name("PLANT_CONFIG").get_signal_by_name("SupplyPressureSetting").maximum
        if not config.p0 < step.value <= ps_max:
            raise ConfigError(must_be(f"{where}value", f"a supply pressure above p0 = {config.p0:g} Pa and at most "
                                      f"{ps_max:g} Pa", step.value))
    request = fault_request(step.signals())
    if isinstance(request, str):
        raise ConfigError(f"{where.rstrip('.')}: {request}")
    if request.spec is not None:
        try:
            check_against(request.spec, config, ps_now=config.ps, min_trapped_volume=0.0)
        except ValueError as exc:
            raise ConfigError(f"{where.rstrip('.')}: {exc}") from None


# -- small validators ----------------------------------------------------------------
def _table(value: Any, where: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ConfigError(must_be(where, "a table", value))
    return value


def _list(data: dict[str, Any], key: str) -> list:
    value = data.get(key, [])
    if not isinstance(value, list):
        raise ConfigError(must_be(key, f"an array of tables ([[{key}]])", value))
    return value


def _only(table: dict[str, Any], allowed: tuple[str, ...], where: str) -> None:
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise ConfigError(must_be(f"{where}{unknown[0]}", f"a known key (one of {sorted(allowed)})", "an unknown key",
                                  literal=True))


def _choice(table: dict[str, Any], key: str, choices: tuple[str, ...], where: str) -> str:
    value = table.get(key)
    if not isinstance(value, str) or value not in choices:
        raise ConfigError(must_be(f"{where}{key}", f"one of {list(choices)}", value))
    return value


def _number(table: dict[str, Any], key: str, where: str, *, minimum: float | None = None,
            exclusive: bool = True, maximum: float | None = None) -> float:
    """A finite number (never a boolean) within the bounds; ``minimum`` exclusive unless told."""
    if key not in table:
        raise ConfigError(must_be(f"{where}{key}", "a number", "nothing", literal=True))
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(must_be(f"{where}{key}", "a finite number", value))
    if minimum is not None and (value <= minimum if exclusive else value < minimum):
        raise ConfigError(must_be(f"{where}{key}", f"a value {'>' if exclusive else '>='} {minimum:g}", value))
    if maximum is not None and value > maximum:
        raise ConfigError(must_be(f"{where}{key}", f"a value <= {maximum:g}", value))
    return float(value)


def _whole(table: dict[str, Any], key: str, where: str, *, minimum: int, maximum: int | None = None) -> int:
    """A whole number (an integer, or a float with no fraction; never a boolean)."""
    value = _number(table, key, where)
    if value != int(value) or value < minimum or (maximum is not None and value > maximum):
        bounds = f"{minimum}..{maximum}" if maximum is not None else f">= {minimum}"
        raise ConfigError(must_be(f"{where}{key}", f"a whole number {bounds}", table[key]))
    return int(value)
