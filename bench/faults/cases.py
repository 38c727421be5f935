"""The cases of the fault matrix: what is injected, when, and what the ECU is expected to report.

Every case is one short lockstep scenario (:func:`FaultCase.scenario`): a full shift of
:data:`SHIFT_T` requested at the lead-in, the fault injected at ``at`` (during the opening) for
``duration`` seconds, as a ``[[fault]]`` step (the plant's, :mod:`plant_emulator.faults` through
PLANT_FAULT) or a ``[[bus_fault]]`` step (the transport's, :mod:`hil_common.bus_faults`).

``expect`` is the ECU_STATUS.FaultCode name the ECU must report, or None for a fault the soft ECU
cannot observe by design (``unobservable`` says why): the matrix shows those as *not observable*,
not as failures. The built-in matrix is :func:`builtin_cases`; a TOML matrix file
(:func:`load_matrix`) picks built-in cases by name or glob and adds cases of its own::

    cases = ["bus.*", "plant.supply_*"]     # built-in cases by name or glob (default: none)
    [[case]]
    name = "my.leak"
    description = "a leak to tank of 0.05 mm^2"
    fault = { type = "...", value = 5e-8 }  # a [[fault]] table without at/duration, or:
    # bus_fault = { kind = "drop", message = "SENSOR_FRAME", magnitude = 0.5, seed = 3 }
    at = 0.15                               # s (default AT)
    duration = 0.2                          # s (default DURATION)
    expect = "SENSOR_TIMEOUT"               # or "" for not observable, with unobservable = "why"
    bus_timing = false                      # the wire model (needed by babble)
"""

from __future__ import annotations

import copy
import fnmatch
import re
import tomllib
from dataclasses import dataclass
from typing import Any

from hil_common.errors import ConfigError, must_be
from hil_common.textfile import read_text

SHIFT_T = 0.5  #: s, the shift of every case
LEAD_IN = 0.05  #: s
AT = 0.15  #: s, default injection: during the opening (request at LEAD_IN, opening over 0.45 T)
DURATION = 0.2  #: s, default duration
LATENT_AT, LATENT_DURATION = 0.02, 0.4  #: s, a latent fault: on before the shift, through its opening
DWELL = 0.25  #: s after the shift
ECU_TS = 0.002  #: s, the soft ECU's sampling time in every case
BITRATE = 1_000_000  #: bit/s of the wire model for the cases that need it (the run's traffic loads it ~60 %)
NAME = re.compile(r"[a-z0-9][a-z0-9._-]{0,63}")
HEALTHY = "healthy"  #: the case without a fault: the baseline of every other case


@dataclass(frozen=True)
class FaultCase:
    """One row of the matrix.

    Attributes:
        name: unique, ``group.target.kind`` for the built-in cases.
        group: healthy, sensor, hydraulic or bus.
        description: one line for the tables.
        fault: a ``[[fault]]`` table (without ``at``/``duration``), or None.
        bus_fault: a ``[[bus_fault]]`` table (without ``at``/``duration``), or None.
        expect: the ECU_STATUS.FaultCode name the ECU must report; None: not observable.
        unobservable: why the soft ECU cannot observe it (when ``expect`` is None).
        at: injection instant [s].
        duration: [s].
        bus_timing: run with the wire model (``--bus-timing`` at :data:`BITRATE`).
        condition_s: from the injection until the fault's condition is on the wire (a drift grows); the
            detection deadline counts from then.
        latent: the fault stays latent while the clutch holds (soft_ecu.diagnostics.LATENT): it is
            injected before the shift (:data:`LATENT_AT`), whose request starts its deadline.
        status_starved: the fault also keeps the ECU's status off the bus (a babbler): the code can
            only be read once the fault ends, so its deadline runs from the fault's end.
    """

    name: str
    group: str
    description: str
    fault: dict | None = None
    bus_fault: dict | None = None
    expect: str | None = None
    unobservable: str = ""
    at: float = AT
    duration: float = DURATION
    bus_timing: bool = False
    status_starved: bool = False
    condition_s: float = 0.0  #: from the injection until the fault's condition is on the wire [s]
    latent: bool = False  #: the fault shows only when a shift moves the clutch (soft_ecu.diagnostics.LATENT)

    @property
    def observable(self) -> bool:
        return self.expect is not None

    @property
    def injected(self) -> bool:
        return self.fault is not None or self.bus_fault is not None

    def scenario(self) -> dict[str, Any]:
        """The case's scenario as a table (``bench.scenario.from_dict`` validates it)."""
        data: dict[str, Any] = {
            "name": f"fault-{self.name}"[:64], "description": self.description, "clock": "lockstep",
            "lead_in": LEAD_IN, "plant": {"pipeline": "short-rigid"}, "ecu": {"Ts": ECU_TS},
            "shift": [{"command": "full", "T": SHIFT_T, "dwell": DWELL}],
        }
        timing = {"at": self.at, "duration": self.duration}
        if self.fault is not None:
            data["fault"] = [{**copy.deepcopy(self.fault), **timing}]
        if self.bus_fault is not None:
            data["bus_fault"] = [{**copy.deepcopy(self.bus_fault), **timing}]
        return data

    def as_dict(self) -> dict:
        return {"name": self.name, "group": self.group, "description": self.description, "fault": self.fault,
                "bus_fault": self.bus_fault, "expect": self.expect, "unobservable": self.unobservable,
                "at": self.at, "duration": self.duration, "bus_timing": self.bus_timing,
                "status_starved": self.status_starved, "condition_s": self.condition_s, "latent": self.latent}

    @classmethod
    def from_dict(cls, data: dict) -> "FaultCase":
        return cls(data["name"], data["group"], data["description"], data.get("fault"), data.get("bus_fault"),
                   data.get("expect"), data.get("unobservable", ""), data["at"], data["duration"],
                   data.get("bus_timing", False), data.get("status_starved", False),
                   data.get("condition_s", 0.0), data.get("latent", False))


def _bus(name: str, description: str, table: dict, expect: str | None, unobservable: str = "", **more) -> FaultCase:
    return FaultCase(f"bus.{name}", "bus", description, bus_fault=table, expect=expect, unobservable=unobservable,
                     **more)


def bus_cases() -> list[FaultCase]:
    """The transport's faults (hil_common.bus_faults) and what the soft ECU must make of them."""
    s, c = "SENSOR_FRAME", "VALVE_COMMAND"
    from plant_emulator.node import DEFAULT_COMMAND_TIMEOUT_FACTOR

    command_timeout = DEFAULT_COMMAND_TIMEOUT_FACTOR * ECU_TS  # the plant's driver drops the current then
    max_delta = ("E2E profile 1 with the catalogue's max delta counter of 14 accepts every counter step of 1..14 "
                 "(OKSOMELOST): the frames' data is fresh and their CRC good")
    no_timestamps = ("the frames carry no send time: a constant latency of a few sensor periods is invisible to "
                     "the receiver (its E2E counter and CRC are intact)")
    return [
        _bus("sensor_frame.drop_burst", "50 consecutive SENSOR_FRAME frames lost",
             {"kind": "drop_burst", "message": s, "magnitude": 50}, "SENSOR_TIMEOUT"),
        _bus("sensor_frame.drop_all", "every SENSOR_FRAME frame lost for the fault's duration",
             {"kind": "drop", "message": s}, "SENSOR_TIMEOUT"),
        _bus("sensor_frame.drop_rate", "30 % of the SENSOR_FRAME frames lost at random (seeded)",
             {"kind": "drop", "message": s, "magnitude": 0.3, "seed": 1}, None,
             "isolated losses are OKSOMELOST for E2E profile 1 and never a 10-period silence: the ECU rides "
             "through on the last good values, as designed"),
        _bus("sensor_frame.delay_small", "every SENSOR_FRAME frame 2 ms late",
             {"kind": "delay", "message": s, "magnitude": 0.002}, None, no_timestamps),
        _bus("sensor_frame.delay_large", "every SENSOR_FRAME frame 50 ms late (a stalled gateway)",
             {"kind": "delay", "message": s, "magnitude": 0.05}, "SENSOR_TIMEOUT"),
        _bus("sensor_frame.bad_crc", "every SENSOR_FRAME frame with a wrong E2E CRC",
             {"kind": "bad_crc", "message": s}, "SENSOR_E2E"),
        _bus("sensor_frame.counter_freeze", "SENSOR_FRAME's alive counter frozen (CRC valid)",
             {"kind": "counter_freeze", "message": s}, "SENSOR_E2E"),
        _bus("sensor_frame.counter_jump", "SENSOR_FRAME's alive counter advancing 4 counts per frame (CRC valid)",
             {"kind": "counter_jump", "message": s, "magnitude": 3}, None, max_delta),
        _bus("sensor_frame.wrong_length", "SENSOR_FRAME frames 6 bytes long instead of 8",
             {"kind": "wrong_length", "message": s, "magnitude": 6}, "SENSOR_TIMEOUT"),
        _bus("sensor_frame.reorder", "SENSOR_FRAME frames delivered in swapped pairs",
             {"kind": "reorder", "message": s}, None, max_delta),
        _bus("plant.silent", "the plant falls silent on the ECU's bus",
             {"kind": "silent", "node": "PLANT"}, "SENSOR_TIMEOUT"),
        _bus("valve_command.drop_all", "every VALVE_COMMAND frame lost",
             {"kind": "drop", "message": c}, "CURRENT_MISMATCH", condition_s=command_timeout),
        _bus("valve_command.bad_crc", "every VALVE_COMMAND frame with a wrong E2E CRC: the plant's driver holds "
             "the last valid command, a latent fault like COMMAND_IGNORED", {"kind": "bad_crc", "message": c},
             "CURRENT_MISMATCH", latent=True, at=LATENT_AT, duration=LATENT_DURATION),
        _bus("ecu.silent", "the ECU falls silent", {"kind": "silent", "node": "ECU"}, "CURRENT_MISMATCH",
             status_starved=True),
        _bus("babble", "a babbling node floods the bus with identifier 0x000 (1 Mbit/s wire model)",
             {"kind": "babble"}, "SENSOR_TIMEOUT", bus_timing=True, status_starved=True),
    ]


#: the size of each plant fault the matrix injects (the [[fault]] table beyond its type and channel),
#: keyed as the soft ECU's diagnostics table names faults ("TYPE" or "TYPE:CHANNEL"); SI units
MAGNITUDES: dict[str, dict] = {
    "SUPPLY_STEP": {"value": 2.0e6}, "SUPPLY_PRESSURE": {"value": 2.0e6},
    "SUPPLY_RAMP": {"value": 1.5e6, "rate": 2e7},
    "SENSOR_STUCK:SUPPLY_PRESSURE": {"value": 2.0e6}, "SENSOR_OFFSET:SUPPLY_PRESSURE": {"value": 3.0e6},
    "SENSOR_GAIN:SUPPLY_PRESSURE": {"value": 0.6},
    "SENSOR_STUCK:POSITION": {"value": -0.8e-3}, "SENSOR_STUCK:CHAMBER_PRESSURE": {"value": -0.48e6},
    "SENSOR_STUCK:VALVE_CURRENT": {"value": 3.0},
    "SENSOR_OFFSET:POSITION": {"value": 2e-3}, "POSITION_OFFSET": {"value": 2e-3},
    "SENSOR_OFFSET:CHAMBER_PRESSURE": {"value": 1.0e6}, "SENSOR_GAIN:CHAMBER_PRESSURE": {"value": 0.6},
    "SENSOR_DRIFT:POSITION": {"rate": 0.1}, "SENSOR_DRIFT:CHAMBER_PRESSURE": {"rate": 2e7},
    "SENSOR_OFFSET:VALVE_CURRENT": {"value": 0.5},
    "LINE_BLOCKED": {"value": 1e-6}, "SPOOL_STUCK": {"value": 1.0e-3},
    "COIL_SHORT": {"value": 0.2}, "AIR_IN_LINE": {"value": 5e7}, "CHAMBER_LEAK": {"value": 5e-7},
    "COIL_TURN_SHORT": {"value": 0.3}, "SENSOR_NOISE": {"value": 5e-6, "seed": 1},
}
#: faults whose condition is on the wire only some time after the injection (a drift's reading grows):
#: the diagnostics' deadlines count from then. A position drift of 0.1 m/s is 3 mm after 30 ms, well
#: beyond the spring band anywhere on the travel (the spring's table, docs/model.md 3.4, is not monotonic,
#: so no closed form: the figure is the case's statement); a pressure drift and a ramp's crossing are
#: computed (:func:`condition_s`, bench.faults.expect).
CONDITION_S = {"SENSOR_DRIFT:POSITION": 0.03}
#: faults injected at another time than :data:`AT`: a position reading stuck below the travel while
#: the clutch is engaged (x = 0; a reading stuck far from where the clutch is jumps, and trips
#: POSITION_RATE first)
AT_OF = {"SENSOR_STUCK:POSITION": 0.02}


def condition_s(key: str, table: dict) -> float:
    """From the injection until the fault's condition is on the wire [s] (0: at once)."""
    if key == "SENSOR_DRIFT:CHAMBER_PRESSURE":
        from plant_emulator.config import PlantConfig
        from soft_ecu.design_model import DesignModel
        from soft_ecu.diagnostics import SPRING_MARGIN_N

        design = DesignModel.from_plant_config(PlantConfig.from_preset("short-rigid"))
        band = max(a - b for a, b in zip(design.f0_table[1], design.fc_table[1])) + SPRING_MARGIN_N
        return band / design.A / abs(table["rate"])  # the reading's drift takes A p2 across the whole band
    return CONDITION_S.get(key, 0.0)
#: the channel of a sensor kind that the diagnostics table names without one (SENSOR_NOISE)
DEFAULT_CHANNEL = {"SENSOR_NOISE": "POSITION"}


def plant_cases() -> list[FaultCase]:
    """A case for every fault the soft ECU's diagnostics table names, and every one it cannot observe.

    The expected code and why a fault is not observable come from :data:`soft_ecu.diagnostics.DIAGNOSTICS`
    and :data:`~soft_ecu.diagnostics.UNOBSERVABLE`; only the fault's size is the matrix's
    (:data:`MAGNITUDES`). A fault the scenario's [[fault]] cannot inject is left out.
    """
    from bench.scenario import FAULT_TYPES
    from soft_ecu.diagnostics import DIAGNOSTICS, LATENT, UNOBSERVABLE

    keyed: dict[str, tuple[str | None, str]] = {}
    for diag in DIAGNOSTICS.values():
        for key in diag.faults:
            keyed.setdefault(key, (diag.code, ""))
    for key, why in UNOBSERVABLE.items():
        keyed.setdefault(key, (None, why))
    out = []
    for key, (code, why) in keyed.items():
        kind, _, channel = key.partition(":")
        if kind not in FAULT_TYPES:
            continue
        channel = channel or DEFAULT_CHANNEL.get(kind, "")
        table = {"type": kind, **({"channel": channel} if channel else {}), **MAGNITUDES.get(key, {})}
        sensor = kind.startswith("SENSOR_") and channel
        name = f"plant.{channel.lower() + '.' if channel else ''}{kind.lower()}"
        size = ", ".join(f"{k} {v:g}" for k, v in MAGNITUDES.get(key, {}).items() if k != "seed")
        text = f"{kind}{' on ' + channel if channel else ''}{' (' + size + ')' if size else ''}"
        latent = key in LATENT
        timing = {"at": LATENT_AT, "duration": LATENT_DURATION} if latent else (
            {"at": AT_OF[key]} if key in AT_OF else {})
        out.append(FaultCase(name, "sensor" if sensor else "plant", text, fault=table, expect=code,
                             unobservable=why, condition_s=condition_s(key, table), latent=latent, **timing))
    return out


def builtin_cases() -> list[FaultCase]:
    """The whole built-in matrix, the healthy baseline first."""
    healthy = FaultCase(HEALTHY, "healthy", "no fault: the baseline of every other case, and no code may appear")
    return [healthy, *plant_cases(), *bus_cases()]


def select(cases: list[FaultCase], patterns: list[str]) -> list[FaultCase]:
    """The cases whose name matches one of ``patterns`` (names or globs), in matrix order.

    Raises:
        ConfigError: a pattern that matches no case (it names the choices).
    """
    if not patterns:
        return list(cases)
    chosen = set()
    for pattern in patterns:
        hit = {c.name for c in cases if fnmatch.fnmatchcase(c.name, pattern)}
        if not hit:
            raise ConfigError(must_be("fault", f"a case name or glob matching one of {[c.name for c in cases]}",
                                      pattern))
        chosen |= hit
    return [c for c in cases if c.name in chosen]


def load_matrix(path: str) -> list[FaultCase]:
    """The cases a TOML matrix file lists (see the module docstring)."""
    text = read_text(path, "--matrix")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(must_be("--matrix", "a TOML matrix file", f"{path!r}: {exc}", literal=True)) from None
    unknown = sorted(set(data) - {"cases", "case"})
    if unknown:
        raise ConfigError(must_be(f"--matrix {path}: {unknown[0]}", "a known key (cases, [[case]])", "an unknown key",
                                  literal=True))
    names = data.get("cases", [])
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise ConfigError(must_be(f"--matrix {path}: cases", "a list of case names or globs", names))
    cases = select(builtin_cases(), names) if names else []
    own = data.get("case", [])
    if not isinstance(own, list):
        raise ConfigError(must_be(f"--matrix {path}: case", "an array of tables ([[case]])", own))
    cases += [_own_case(item, k, path) for k, item in enumerate(own)]
    seen = set()
    for case in cases:
        if case.name in seen:
            raise ConfigError(must_be(f"--matrix {path}: case name", "unique", case.name))
        seen.add(case.name)
    if not cases:
        raise ConfigError(must_be(f"--matrix {path}", "at least one case (cases = [...] or [[case]])", "none",
                                  literal=True))
    return cases


def _own_case(item: Any, k: int, path: str) -> FaultCase:
    where = f"--matrix {path}: case[{k}]."
    if not isinstance(item, dict):
        raise ConfigError(must_be(where.rstrip("."), "a table", item))
    allowed = {"name", "description", "fault", "bus_fault", "at", "duration", "expect", "unobservable", "bus_timing"}
    unknown = sorted(set(item) - allowed)
    if unknown:
        raise ConfigError(must_be(f"{where}{unknown[0]}", f"a known key (one of {sorted(allowed)})", "an unknown key",
                                  literal=True))
    name = item.get("name")
    if not isinstance(name, str) or not NAME.fullmatch(name):
        raise ConfigError(must_be(f"{where}name", "1..64 lower-case letters, digits, '.', '_' or '-'", name))
    if ("fault" in item) == ("bus_fault" in item) or not isinstance(item.get("fault", item.get("bus_fault")), dict):
        raise ConfigError(must_be(f"{where}fault", "exactly one of fault = {...} or bus_fault = {...}", "neither or "
                                  "both", literal=True))
    expect = item.get("expect")
    if not isinstance(expect, str):
        raise ConfigError(must_be(f"{where}expect", "an ECU_STATUS.FaultCode name, or \"\" (not observable)", expect))
    from bench.scenario import ECU_FAULT_CODES

    if expect and expect not in ECU_FAULT_CODES:
        raise ConfigError(must_be(f"{where}expect", f"one of {list(ECU_FAULT_CODES)} or \"\"", expect))
    if not expect and not isinstance(item.get("unobservable"), str):
        raise ConfigError(must_be(f"{where}unobservable", "why the ECU cannot observe it (with expect = \"\")",
                                  item.get("unobservable")))
    for key in ("at", "duration"):
        value = item.get(key, AT if key == "at" else DURATION)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value <= 60:
            raise ConfigError(must_be(f"{where}{key}", "a time in s, > 0 and <= 60", value))
    timing = item.get("bus_timing", False)
    if not isinstance(timing, bool):
        raise ConfigError(must_be(f"{where}bus_timing", "true or false", timing))
    group = "bus" if "bus_fault" in item else "plant"
    return FaultCase(name, group, str(item.get("description", "")), item.get("fault"), item.get("bus_fault"),
                     expect or None, str(item.get("unobservable", "")), float(item.get("at", AT)),
                     float(item.get("duration", DURATION)), timing)
