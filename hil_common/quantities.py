"""The bench's physical quantities: SI unit, the model's physical range, required resolution, and
the check that a catalogue's signal can carry them.

This is the one place the physical ranges live (docs/model.md sections 2.8, 3.2, 3.5, 4.3, 8.3):
the project's own DBC is checked against them (``tests/test_dbc_contract.py``) exactly as any
ECU catalogue is, through a mapping (:mod:`hil_common.mapping`). A signal must cover the range
with a margin of 5% of its span on both sides (none below zero for a quantity that cannot be
negative), in its declared and in its representable range, with a step no coarser than the
required resolution.

Enumerated quantities use the bench's names and codes: the project DBC's value tables, through the
enums of :mod:`hil_common.enums` (the one source of every code).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cantools.database.can import Signal

from hil_common.enums import DriverEnable, EcuState, FaultCode, NoYes, ShiftCommand, codes

MARGIN = 0.05  #: each range must exceed the physical one by 5% of its span on both sides

SENSORS, COMMANDS, STATUS, REQUEST, TRUTH = "sensors", "commands", "status", "request", "truth"
GROUPS = (SENSORS, COMMANDS, STATUS, REQUEST, TRUTH)
#: who sends the messages of each group (the project DBC's node names)
SENDER_OF_GROUP = {SENSORS: "PLANT", TRUTH: "PLANT", COMMANDS: "ECU", STATUS: "ECU", REQUEST: "BENCH"}
#: who reads them (the bench watches the loop's frames as the project's DBC says; the ECU never sees truth)
RECEIVERS_OF_GROUP = {SENSORS: ("ECU", "BENCH"), COMMANDS: ("PLANT", "BENCH"), STATUS: ("BENCH",),
                      REQUEST: ("ECU",), TRUTH: ("BENCH",)}

ECU_STATES = codes(EcuState)
FAULT_CODES = codes(FaultCode)
SHIFT_COMMANDS = codes(ShiftCommand)
OFF_ON = codes(DriverEnable)
NO_YES = codes(NoYes)


@dataclass(frozen=True)
class Quantity:
    """One physical quantity the bench exchanges with an ECU (or the plant's truth)."""

    name: str
    group: str
    kind: str  #: "real" (SI value), "enum" (bench codes), "count" (an integer that wraps)
    unit: str = ""  #: SI unit of a real quantity
    low: float = 0.0  #: physical range the model needs
    high: float = 0.0
    resolution: float = 0.0  #: coarsest step acceptable, SI
    non_negative: bool = False  #: no margin is needed below zero
    required: bool = False  #: cannot be declared absent (the loop cannot close without it)
    names: tuple[tuple[str, int], ...] = ()  #: enum: the bench's (name, code) pairs
    description: str = ""

    @property
    def codes(self) -> dict[str, int]:
        """Enum: bench name -> code."""
        return dict(self.names)


def _real(name, group, unit, low, high, resolution, description, *, non_negative=False, required=False):
    return Quantity(name, group, "real", unit, low, high, resolution, non_negative, required, (), description)


def _enum(name, group, names, description, *, required=False):
    return Quantity(name, group, "enum", required=required, names=tuple(names.items()), description=description)


def _count(name, group, description):
    return Quantity(name, group, "count", description=description)


QUANTITIES: dict[str, Quantity] = {q.name: q for q in (
    _real("clutch_position", SENSORS, "m", 0.0, 12e-3, 1e-6, "piston position x; 0 = engaged", required=True),
    _real("chamber_pressure", SENSORS, "Pa", 0.0, 5.2e6, 1e3, "chamber pressure p2 (p2 <= ps, ps up to 5.2 MPa)"),
    _real("supply_pressure", SENSORS, "Pa", 0.0, 5.2e6, 1e3, "supply pressure ps, 4.2..5.2 MPa", non_negative=True),
    _real("valve_current", SENSORS, "A", 0.0, 2.0, 1e-3, "coil current i (i*_max = 2 A)"),
    _real("current_demand", COMMANDS, "A", 0.0, 2.0, 1e-3, "valve current demand i*", non_negative=True,
          required=True),
    _enum("driver_enable", COMMANDS, OFF_ON, "valve driver enable"),
    _enum("ecu_state", STATUS, ECU_STATES, "the ECU's shift state"),
    _enum("fault_code", STATUS, FAULT_CODES, "the ECU's active fault"),
    _real("position_ref", STATUS, "m", 0.0, 12e-3, 1e-6, "the ECU's position reference x*"),
    _real("pressure_ref", STATUS, "Pa", 0.0, 5.2e6, 1e3, "the ECU's chamber pressure reference p2*"),
    _count("status_request_id", STATUS, "id of the last shift request the ECU accepted"),
    _enum("valve_saturated", STATUS, NO_YES, "the ECU's valve inversion saturated"),
    _enum("shift_command", REQUEST, SHIFT_COMMANDS, "requested manoeuvre", required=True),
    _real("shift_time", REQUEST, "s", 0.25, 1.3, 1e-3, "requested gear-shift time T (the paper's)",
          non_negative=True),
    _count("request_id", REQUEST, "id the bench gives each shift request"),
    _real("true_position", TRUTH, "m", 0.0, 12e-3, 1e-6, "true piston position x"),
    _real("true_velocity", TRUTH, "m/s", -0.2, 0.2, 1e-4, "true piston velocity v (|v| <= ~0.2 m/s)"),
    _real("line_pressure", TRUTH, "Pa", 0.0, 5.2e6, 1e3, "pressure p1 at the valve end of the line"),
    _real("true_chamber_pressure", TRUTH, "Pa", 0.0, 5.2e6, 1e3, "true chamber pressure p2"),
    _real("spool_position", TRUTH, "m", 0.0, 1.6e-3, 1e-6, "spool position xv in [0, xv_max]", non_negative=True),
    _real("valve_flow", TRUTH, "m^3/s", -1.32e-4, 1.32e-4, 1e-7, "flow q1 from the valve (1.32e-4 at 5 MPa)"),
    _real("actuator_flow", TRUTH, "m^3/s", -1.32e-4, 1.32e-4, 1e-7, "flow q2 into the chamber"),
    _real("true_coil_current", TRUTH, "A", 0.0, 2.0, 1e-3, "true coil current i"),
)}

#: unit name -> (SI unit, factor into SI). Names as catalogues write them.
UNITS: dict[str, tuple[str, float]] = {
    "m": ("m", 1.0), "mm": ("m", 1e-3), "um": ("m", 1e-6), "µm": ("m", 1e-6), "cm": ("m", 1e-2),
    "Pa": ("Pa", 1.0), "hPa": ("Pa", 1e2), "kPa": ("Pa", 1e3), "MPa": ("Pa", 1e6),
    "bar": ("Pa", 1e5), "mbar": ("Pa", 1e2), "psi": ("Pa", 6894.757293168361),
    "A": ("A", 1.0), "mA": ("A", 1e-3),
    "s": ("s", 1.0), "ms": ("s", 1e-3), "us": ("s", 1e-6), "µs": ("s", 1e-6),
    "m/s": ("m/s", 1.0), "mm/s": ("m/s", 1e-3),
    "m^3/s": ("m^3/s", 1.0), "m3/s": ("m^3/s", 1.0), "l/min": ("m^3/s", 1e-3 / 60), "cm^3/s": ("m^3/s", 1e-6),
}


def quantities_of(group: str) -> list[Quantity]:
    """The quantities of one group, in table order."""
    return [q for q in QUANTITIES.values() if q.group == group]


def representable(signal: Signal) -> tuple[float, float]:
    """The physical range the raw bits can hold, from length, sign, scale and offset."""
    if signal.is_signed:
        lo, hi = -(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1
    else:
        lo, hi = 0, (1 << signal.length) - 1
    a, b = lo * signal.scale + signal.offset, hi * signal.scale + signal.offset
    return min(a, b), max(a, b)


def needed_range(quantity: Quantity) -> tuple[float, float]:
    """The range (SI) a signal must cover: the physical range with its margin."""
    margin = MARGIN * (quantity.high - quantity.low)
    low = quantity.low - margin
    if quantity.non_negative and quantity.low == 0:
        low = 0.0
    return low, quantity.high + margin


def carrying_problems(signal: Signal, quantity: Quantity, gain: float = 1.0, offset: float = 0.0) -> list[str]:
    """Why ``signal`` cannot carry ``quantity``; empty when it can.

    Args:
        signal: the catalogue's signal (its physical value in the catalogue's unit).
        quantity: a real quantity.
        gain, offset: the mapping's conversion, SI = gain * signal value + offset (gain != 0).

    Returns:
        One phrase per problem (resolution, declared range, representable range).
    """
    if signal.is_float:
        return []  # a float signal carries any range at a resolution finer than the model needs
    out = []
    low, high = needed_range(quantity)
    step = abs(gain * signal.scale)
    if step > quantity.resolution * (1 + 1e-9):
        out.append(f"resolution {step:g} {quantity.unit} is coarser than the {quantity.resolution:g} {quantity.unit} "
                   f"{quantity.name} needs")
    declared = (-math.inf if signal.minimum is None else signal.minimum,
                math.inf if signal.maximum is None else signal.maximum)
    for (lo, hi), what in ((declared, "declared"), (representable(signal), "representable")):
        si = sorted((gain * lo + offset, gain * hi + offset))
        if not (si[0] <= low + _slack(low) and si[1] >= high - _slack(high)):
            out.append(f"{what} range [{si[0]:g}, {si[1]:g}] {quantity.unit} does not cover "
                       f"[{low:g}, {high:g}] {quantity.unit} ({quantity.name} {quantity.low:g}..{quantity.high:g} "
                       f"with a {MARGIN:.0%} margin)")
    return out


def _slack(value: float) -> float:
    """Floating-point tolerance of a bound computed through a scale."""
    return abs(value) * 1e-9 + 1e-15
