"""What a resolved mapping is made of: per quantity its signal and conversion, per message its
identity, timing, E2E protection and the values of the signals no quantity drives."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from hil_common.e2e_profiles import E2ESettings
from hil_common.quantities import Quantity

#: a value map's key for ECU values the bench has no name for: decoded as UNMAPPED, never sent
OTHER = "OTHER"


@dataclass(frozen=True)
class Conversion:
    """SI = gain * signal value + offset (gain = sign * scale)."""

    gain: float
    offset: float
    unit: str  #: how the mapping or catalogue named the signal's unit ("mm", "x0.001")

    def describe(self, si_unit: str) -> str:
        text = f"{self.unit} (x{self.gain:g})" if self.unit else f"x{self.gain:g}"
        return text + (f" {self.offset:+g} {si_unit}" if self.offset else "")


@dataclass(frozen=True)
class QuantityBinding:
    """One quantity carried by one signal."""

    quantity: Quantity
    message: str
    signal: str
    conversion: Conversion | None = None  #: real quantities
    to_ecu: dict | None = None  #: enum: bench code -> the ECU signal's (physical) value
    to_bench: dict | None = None  #: enum: the ECU signal's value -> bench code
    modulo: int | None = None  #: count: the value wraps at this
    pages: tuple[int, ...] | None = None  #: multiplexer values the signal is sent with; None: always

    def describe(self) -> str:
        q = self.quantity
        if q.kind == "real":
            return self.conversion.describe(q.unit)
        if q.kind == "count":
            return f"count modulo {self.modulo}"
        names = {code: name for name, code in q.names}
        return ", ".join(f"{names.get(code, OTHER)}={value:g}" for code, value in sorted(self.to_ecu.items()))

    def to_dict(self) -> dict:
        out = {"group": self.quantity.group, "message": self.message, "signal": self.signal, "kind": self.quantity.kind}
        if self.conversion is not None:
            out.update(unit=self.quantity.unit, gain=self.conversion.gain, offset=self.conversion.offset,
                       signal_unit=self.conversion.unit)
        if self.to_ecu is not None:
            names = {code: name for name, code in self.quantity.names}
            out["values"] = {names.get(c, OTHER): v for c, v in sorted(self.to_ecu.items())}
            out["decoded"] = {str(v): names.get(c, OTHER) for v, c in sorted(self.to_bench.items())}
        if self.modulo is not None:
            out["modulo"] = self.modulo
        if self.pages is not None:
            out["pages"] = list(self.pages)
        return out


@dataclass(frozen=True)
class MessageSpec:
    """One bound message, resolved: identity, timing, protection, what fills its other signals."""

    name: str
    file: Path  #: the catalogue it comes from
    frame_id: int
    is_extended: bool
    is_fd: bool
    bitrate_switch: bool
    length: int
    period_s: float | None  #: None: sent on event
    groups: tuple[str, ...]
    sender: str  #: PLANT, ECU or BENCH
    e2e: E2ESettings | None
    quantities: tuple[str, ...]
    constants: dict = field(default_factory=dict)  #: signal -> value for signals no quantity drives
    e2e_signals: tuple[str, ...] = ()  #: signals under the E2E header (written by the protection)
    multiplexer: str | None = None
    pages: tuple[int, ...] = ()
    #: (signal, modulo) of a plain alive counter (no E2E) the sender increments every frame
    alive_counter: tuple[str, int] | None = None

    def to_dict(self) -> dict:
        return {"file": str(self.file), "frame_id": self.frame_id, "extended": self.is_extended, "fd": self.is_fd,
                "bitrate_switch": self.bitrate_switch, "length": self.length, "period_s": self.period_s,
                "groups": list(self.groups), "sender": self.sender, "quantities": list(self.quantities),
                "e2e": None if self.e2e is None else {
                    "profile": self.e2e.profile, "data_id": self.e2e.data_id, "data_id_list": list(self.e2e.data_id_list),
                    "data_id_mode": self.e2e.data_id_mode, "offset_bits": self.e2e.offset_bits,
                    "length": self.e2e.length, "max_delta_counter": self.e2e.max_delta_counter,
                    "source": self.e2e.source},
                "constants": self.constants, "e2e_signals": list(self.e2e_signals), "multiplexer": self.multiplexer,
                "pages": list(self.pages), "alive_counter": list(self.alive_counter) if self.alive_counter else None}


def parse_fault_codes(table, path) -> tuple[dict[str, int], list[str]]:
    """A mapping's ``[fault_codes]``: bench fault name -> the value the ECU's fault code signal takes
    for it (``clutch-bench faults --real-ecu``); the problems found, one line each.

    The names are the bench's (fault case names, PLANT_FAULT types); the command that uses the table
    checks them against its cases. Values are whole numbers >= 0 (the signal's raw value).
    """
    if table is None:
        return {}, []
    if not isinstance(table, dict):
        return {}, [f"{path}: [fault_codes]: expected a table of fault name = ECU code value, got {table!r}"]
    out, problems = {}, []
    for name, value in table.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            problems.append(f"{path}: [fault_codes] {name}: expected the ECU's code value, a whole number >= 0, "
                            f"got {value!r}")
        else:
            out[str(name)] = value
    return out, problems

