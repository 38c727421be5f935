"""Resolving a mapping file against its catalogue, and every check it must pass (one line each).

:class:`Resolver` turns the TOML tables into :class:`~hil_common.mapping_spec.QuantityBinding` and
:class:`~hil_common.mapping_spec.MessageSpec` objects, appending every problem it finds to a
shared list (the caller raises them together).
"""

from __future__ import annotations

import math
from pathlib import Path

from cantools.database.can import Message, Signal

from hil_common import e2e_sources
from hil_common.binding import UNMAPPED, signal_bits
from hil_common.catalogue import Catalogue, CatalogueFile
from hil_common.e2e_profiles import E2ESettings
from hil_common.mapping_spec import OTHER, Conversion, MessageSpec, QuantityBinding
from hil_common.quantities import (COMMANDS, GROUPS, QUANTITIES, SENDER_OF_GROUP, SENSORS, STATUS, TRUTH, UNITS,
                                   carrying_problems, quantities_of)

TOP_KEYS = {"format", "catalogue", "description", "absent", "messages", "fault_codes", *GROUPS}
ENTRY_KEYS = {"message", "signal", "unit", "scale", "sign", "offset", "values"}
MESSAGE_KEYS = {"period", "e2e", "constants", "bitrate_switch", "alive_counter"}
#: groups whose enumerated values the bench or the plant decode: every ECU value needs a bench name
DECODED_GROUPS = {COMMANDS, STATUS}
#: groups whose messages are sent periodically, so need a period
PERIODIC_GROUPS = {SENSORS, COMMANDS, TRUTH}


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _signal_range(signal: Signal) -> tuple[float, float]:
    return (-math.inf if signal.minimum is None else signal.minimum,
            math.inf if signal.maximum is None else signal.maximum)


class Resolver:
    """Resolve the quantity tables of ``groups`` in ``data`` against ``file`` (part of ``joined``).

    Args:
        path: the mapping file (named in every problem).
        data: its parsed TOML.
        joined: the ECU's catalogue joined with the bench's own messages.
        file: the catalogue the mapped messages must come from.
        plant_step_s: every period must be a multiple of it.
        problems: where problems are appended.
        groups: the quantity groups to resolve.
        bench_file: the messages are the bench's own (the project's truth), not the ECU's.
    """

    def __init__(self, path: Path, data: dict, joined: Catalogue, file: CatalogueFile, plant_step_s: float,
                 problems: list[str], *, groups: list[str], bench_file: bool = False):
        self.path, self.data, self.joined, self.file = path, data, joined, file
        self.step, self.problems, self.groups, self.bench_file = plant_step_s, problems, groups, bench_file

    def _say(self, where: str, what: str) -> None:
        self.problems.append(f"{self.path}: {where}: {what}")

    def run(self) -> tuple[dict[str, MessageSpec], dict[str, QuantityBinding], set[str]]:
        if not self.bench_file:
            self._check_top()
        absent = self._absent()
        entries = self._entries(absent)
        self._coverage(entries, absent)
        bindings = {}
        for q, (group, entry) in entries.items():
            b = self._bind(q, group, entry)
            if b is not None:
                bindings[q] = b
        self._shared_signals(bindings)
        self._count_moduli(bindings)
        return self._messages(bindings), bindings, absent

    # -- the tables ---------------------------------------------------------------------
    def _check_top(self) -> None:
        unknown = sorted(set(self.data) - TOP_KEYS)
        if unknown:
            self._say("top level", f"unknown keys {unknown}; expected some of {sorted(TOP_KEYS)}")
        if self.data.get("format", 1) != 1:
            self._say("format", f"mapping format {self.data['format']!r} is not 1")
        if not isinstance(self.data.get("messages", {}), dict):
            self._say("messages", "expected a table of message tables")

    def _absent(self) -> set[str]:
        given = self.data.get("absent", [])
        if not isinstance(given, list) or not all(isinstance(q, str) for q in given):
            self._say("absent", f"expected a list of quantity names, got {given!r}")
            return set()
        out = set()
        for q in given:
            quantity = QUANTITIES.get(q)
            if quantity is None or quantity.group == TRUTH:
                self._say("absent", f"{q!r} is not a quantity an ECU catalogue carries; expected some of "
                          f"{[x.name for x in QUANTITIES.values() if x.group != TRUTH]}")
            elif quantity.required:
                self._say("absent", f"{q} cannot be absent: the loop cannot close without it")
            elif q in out:
                self._say("absent", f"{q} is listed twice")
            else:
                out.add(q)
        return out

    def _entries(self, absent: set[str]) -> dict[str, tuple[str, dict]]:
        out: dict[str, tuple[str, dict]] = {}
        for group in self.groups:
            table = self.data.get(group, {})
            if not isinstance(table, dict):
                self._say(f"[{group}]", "expected a table of quantities")
                continue
            for q, entry in table.items():
                where = f"[{group}] {q}"
                quantity = QUANTITIES.get(q)
                if quantity is None:
                    self._say(where, f"unknown quantity; [{group}] has {[x.name for x in quantities_of(group)]}")
                    continue
                if quantity.group != group:
                    self._say(where, f"{q} is a {quantity.group} quantity: map it under [{quantity.group}]")
                if q in out:
                    self._say(where, f"{q} is mapped twice (also under [{out[q][0]}])")
                    continue
                if q in absent:
                    self._say(where, f"{q} is mapped and also declared absent")
                if not isinstance(entry, dict) or not isinstance(entry.get("message"), str) or not isinstance(
                        entry.get("signal"), str):
                    self._say(where, "expected a table with `message` and `signal` names")
                    continue
                unknown = sorted(set(entry) - ENTRY_KEYS)
                if unknown:
                    self._say(where, f"unknown keys {unknown}; expected some of {sorted(ENTRY_KEYS)}")
                out[q] = (group, entry)
        return out

    def _coverage(self, entries: dict, absent: set[str]) -> None:
        for group in self.groups:
            for quantity in quantities_of(group):
                if quantity.name in entries or quantity.name in absent:
                    continue
                if group == TRUTH:
                    self._say(f"[{TRUTH}] {quantity.name}", "not mapped: a [truth] table maps every truth quantity")
                else:
                    self._say(f"[{group}] {quantity.name}", "neither mapped nor declared absent (absent = [...])")

    # -- one binding --------------------------------------------------------------------
    def _bind(self, q: str, group: str, entry: dict) -> QuantityBinding | None:
        where = f"[{group}] {q}"
        name, signal_name = entry["message"], entry["signal"]
        message = self.file.message(name)
        if message is None or (name in self.joined.own) != self.bench_file:
            own = " (one of the bench's own messages)" if name in self.joined.own else ""
            self._say(where, f"message {name}{own} is not a message of the ECU's catalogue {self.file.path}")
            return None
        signal = next((s for s in message.signals if s.name == signal_name), None)
        if signal is None:
            self._say(where, f"message {name} of {self.file.path} has no signal {signal_name}; it has "
                      f"{[s.name for s in message.signals]}")
            return None
        where = f"{where} -> message {name} signal {signal_name} ({self.file.path})"
        pages = None
        if signal.is_multiplexer:
            self._say(where, "is the message's multiplexer; map the signals it selects")
            return None
        if signal.multiplexer_ids is not None:
            selector = next(s for s in message.signals if s.name == signal.multiplexer_signal)
            if selector.multiplexer_ids is not None:
                self._say(where, "nested multiplexing is not supported")
                return None
            pages = tuple(sorted(signal.multiplexer_ids))
        quantity = QUANTITIES[q]
        kind = {"real": self._real, "enum": self._enum, "count": self._count}[quantity.kind]
        return kind(where, quantity, name, signal, entry, pages)

    def _real(self, where, quantity, message, signal, entry, pages) -> QuantityBinding | None:
        if "values" in entry:
            self._say(where, f"`values` applies to enumerated quantities; {quantity.name} is in {quantity.unit}")
        sign = entry.get("sign", 1)
        if sign not in (1, -1):
            self._say(where, f"sign must be 1 or -1, got {sign!r}")
            return None
        offset = entry.get("offset", 0.0)
        if not _number(offset):
            self._say(where, f"offset must be a number ({quantity.unit}), got {offset!r}")
            return None
        factor, unit = self._factor(where, quantity, signal, entry)
        if factor is None:
            return None
        conversion = Conversion(sign * factor, float(offset), unit)
        for problem in carrying_problems(signal, quantity, conversion.gain, conversion.offset):
            self._say(where, problem)
        return QuantityBinding(quantity, message, signal.name, conversion=conversion, pages=pages)

    def _factor(self, where, quantity, signal, entry) -> tuple[float | None, str]:
        declared = UNITS.get(signal.unit or "")
        if "unit" in entry and "scale" in entry:
            self._say(where, "give `unit` or `scale`, not both")
            return None, ""
        if "scale" in entry:
            scale = entry["scale"]
            if not _number(scale) or scale == 0:
                self._say(where, f"scale must be a non-zero number ({quantity.unit} per signal unit), got {scale!r}")
                return None, ""
            return float(scale), signal.unit or ""
        unit = entry.get("unit")
        if unit is None:
            if declared is None or declared[0] != quantity.unit:
                self._say(where, f"the signal's unit {signal.unit or ''!r} is not a {quantity.unit} unit the bench "
                          f"knows; give `unit` (one of {[u for u, d in UNITS.items() if d[0] == quantity.unit]}) "
                          "or `scale`")
                return None, ""
            return declared[1], signal.unit
        if unit not in UNITS or UNITS[unit][0] != quantity.unit:
            self._say(where, f"unit {unit!r} is not a {quantity.unit} unit; expected one of "
                      f"{[u for u, d in UNITS.items() if d[0] == quantity.unit]}")
            return None, ""
        if declared is not None and declared != UNITS[unit]:
            self._say(where, f"the mapping says {unit!r} but the catalogue's signal is in {signal.unit!r}")
            return None, ""
        return UNITS[unit][1], unit

    def _enum(self, where, quantity, message, signal, entry, pages) -> QuantityBinding | None:
        extra = sorted(set(entry) & {"unit", "scale", "sign", "offset"})
        if extra:
            self._say(where, f"{extra} apply to physical quantities; {quantity.name} is enumerated")
        if signal.is_float:
            self._say(where, "an enumerated quantity needs an integer signal")
            return None
        choices = {int(k): str(v) for k, v in (signal.choices or {}).items()}
        by_name = {v: k for k, v in choices.items()}
        codes = quantity.codes
        lo, hi = _signal_range(signal)
        table = entry.get("values")
        if table is None:
            table = self._default_values(where, quantity, signal, choices)
            if table is None:
                return None
        if not isinstance(table, dict):
            self._say(where, f"values must be a table of bench name = ECU value(s), got {table!r}")
            return None
        to_ecu, to_bench = {}, {}
        names = {c: n for n, c in codes.items()} | {UNMAPPED: OTHER}
        for bench_name, ecu_values in table.items():
            if bench_name != OTHER and bench_name not in codes:
                self._say(where, f"value map names {bench_name!r}, not one of the bench's {list(codes)} (or "
                          f"{OTHER} for ECU values the bench has no name for)")
                continue
            code = UNMAPPED if bench_name == OTHER else codes[bench_name]
            for ecu in ecu_values if isinstance(ecu_values, list) else [ecu_values]:
                raw = by_name.get(ecu) if isinstance(ecu, str) else ecu if isinstance(ecu, int) else None
                if raw is None:
                    self._say(where, f"value map: {bench_name} = {ecu!r} is not a value of the signal (its table: "
                              f"{list(by_name) or 'none'})")
                    continue
                value = raw * signal.scale + signal.offset
                if not lo <= value <= hi:
                    self._say(where, f"value map: {bench_name} = {ecu!r} is outside the signal's range [{lo:g}, {hi:g}]")
                    continue
                if value in to_bench and to_bench[value] != code:
                    self._say(where, f"value map: ECU value {ecu!r} is given to both {names[to_bench[value]]} and "
                              f"{bench_name}")
                    continue
                # a bench name sends the first ECU value the map gives it; UNMAPPED (a code the bench has
                # no name for on this catalogue) sends the first value named OTHER
                to_ecu.setdefault(code, value)
                to_bench[value] = code
        if quantity.group in DECODED_GROUPS:
            for raw, label in sorted(choices.items()):
                if raw * signal.scale + signal.offset not in to_bench:
                    self._say(where, f"the ECU's value {raw} {label!r} has no bench name in the value map (the "
                              f"bench reads this signal; map it to one of {list(codes)})")
        return QuantityBinding(quantity, message, signal.name, to_ecu=to_ecu, to_bench=to_bench, pages=pages)

    def _default_values(self, where, quantity, signal, choices) -> dict | None:
        names = set(choices.values())
        codes = quantity.codes
        if names and names <= set(codes):
            return {label: label for label in names}  # the ECU's table uses the bench's names
        if not choices and signal.length == 1 and len(codes) == 2:
            return {name: code for name, code in codes.items()}  # a flag: 0 and 1 as the bench numbers them
        self._say(where, f"give a value map (values = {{ {', '.join(f'{n} = ...' for n in codes)} }}): the signal's "
                  f"table {sorted(names) or 'is empty'} does not use the bench's names")
        return None

    def _count(self, where, quantity, message, signal, entry, pages) -> QuantityBinding | None:
        extra = sorted(set(entry) - {"message", "signal"})
        if extra:
            self._say(where, f"{extra} do not apply to a counter")
        lo, hi = _signal_range(signal)
        if signal.is_float or signal.is_signed or signal.scale != 1 or signal.offset != 0 or lo != 0 or hi < 1:
            self._say(where, "a counter needs an unsigned integer signal with scale 1, offset 0 and range 0..n")
            return None
        return QuantityBinding(quantity, message, signal.name, modulo=int(hi) + 1, pages=pages)

    def _shared_signals(self, bindings: dict[str, QuantityBinding]) -> None:
        seen: dict[tuple[str, str], str] = {}
        for q, b in bindings.items():
            key = (b.message, b.signal)
            if key in seen:
                self._say(f"[{b.quantity.group}] {q} -> message {b.message} signal {b.signal}",
                          f"the signal already carries {seen[key]}")
            seen.setdefault(key, q)

    def _count_moduli(self, bindings: dict[str, QuantityBinding]) -> None:
        a, b = bindings.get("request_id"), bindings.get("status_request_id")
        if a is not None and b is not None and a.modulo != b.modulo:
            self._say(f"[status] status_request_id -> message {b.message} signal {b.signal}",
                      f"the echo wraps at {b.modulo} but request_id ({a.message}.{a.signal}) wraps at {a.modulo}")

    # -- messages -----------------------------------------------------------------------
    def _messages(self, bindings: dict[str, QuantityBinding]) -> dict[str, MessageSpec]:
        tables = self.data.get("messages", {}) if isinstance(self.data.get("messages", {}), dict) else {}
        by_message: dict[str, list[QuantityBinding]] = {}
        for b in bindings.values():
            by_message.setdefault(b.message, []).append(b)
        for name in sorted(set(tables) - set(by_message)):
            self._say(f"[messages.{name}]", "binds no quantity: no mapped quantity lives in this message")
        out = {}
        for name, bound in by_message.items():
            table = tables.get(name, {})
            if not isinstance(table, dict):
                self._say(f"[messages.{name}]", "expected a table")
                table = {}
            spec = self._message(name, self.file.message(name), bound, table)
            if spec is not None:
                out[name] = spec
        return out

    def _message(self, name: str, message: Message, bound: list[QuantityBinding], table: dict) -> MessageSpec | None:
        where = f"message {name} ({self.file.path})"
        unknown = sorted(set(table) - MESSAGE_KEYS)
        if unknown:
            self._say(f"[messages.{name}]", f"unknown keys {unknown}; expected some of {sorted(MESSAGE_KEYS)}")
        groups = tuple(sorted({b.quantity.group for b in bound}, key=GROUPS.index))
        senders = {SENDER_OF_GROUP[g] for g in groups}
        if len(senders) > 1:
            self._say(where, f"carries quantities of {list(groups)}, which different nodes send ({sorted(senders)})")
        period = self._period(where, message, table, groups)
        e2e = self._e2e(where, message, table)
        header = e2e.header_bits() if e2e is not None else frozenset()
        e2e_signals = tuple(s.name for s in message.signals if signal_bits(s, message.length) & header)
        for b in bound:
            if b.signal in e2e_signals:
                self._say(f"{where} signal {b.signal}", f"carries {b.quantity.name} but lies under the E2E header")
        multiplexer, pages = self._pages(where, message, bound)
        driven = {b.signal for b in bound}
        alive = self._alive_counter(where, message, table, driven | set(e2e_signals) | {multiplexer})
        if alive is not None:
            driven.add(alive[0])
        constants = self._constants(where, message, table, driven, set(e2e_signals), multiplexer)
        brs = self._bitrate_switch(where, message, table)
        return MessageSpec(name=name, file=self.file.path, frame_id=message.frame_id,
                           is_extended=bool(message.is_extended_frame), is_fd=bool(message.is_fd), bitrate_switch=brs,
                           length=message.length, period_s=period, groups=groups, sender=senders.pop(), e2e=e2e,
                           quantities=tuple(b.quantity.name for b in bound), constants=constants,
                           e2e_signals=e2e_signals, multiplexer=multiplexer, pages=pages, alive_counter=alive)

    def _period(self, where, message: Message, table: dict, groups) -> float | None:
        period = table.get("period")
        if period is None and message.cycle_time:
            period = message.cycle_time / 1000.0
        if period is None:
            if set(groups) & PERIODIC_GROUPS:
                self._say(where, f"no period: give `period` (s) in [messages.{message.name}] or a cycle time in "
                          "the catalogue (its frames are sent periodically)")
            return None
        if not _number(period) or period <= 0:
            self._say(where, f"period must be a positive number of seconds, got {period!r}")
            return None
        n = round(period / self.step)
        if n < 1 or abs(period - n * self.step) > 1e-9 * period:
            self._say(where, f"period {period:g} s is not a multiple of the plant step {self.step:g} s")
        return float(period)

    def _e2e(self, where, message: Message, table: dict) -> E2ESettings | None:
        problems: list[str] = []
        mapped = {}
        if "e2e" in table:
            if isinstance(table["e2e"], dict):
                mapped = e2e_sources.from_mapping(table["e2e"], message.length, problems)
            else:
                problems.append(f"e2e: expected a table, got {table['e2e']!r}")
        stated = e2e_sources.from_catalogue(self.file, message, problems)
        stated_by = f"the {self.file.format.upper()} ({'END-TO-END-PROTECTION' if self.file.format == 'arxml' else 'E2E attributes'})"
        settings = e2e_sources.resolve(mapped, stated, stated_by, message.length, problems)
        for p in problems:
            self._say(where, p)
        return settings if not problems else None

    def _alive_counter(self, where, message: Message, table: dict, taken: set) -> tuple[str, int] | None:
        name = table.get("alive_counter")
        if name is None:
            return None
        signal = next((s for s in message.signals if s.name == name), None)
        if signal is None:
            self._say(where, f"alive_counter {name!r} is not a signal of the message")
            return None
        if name in taken:
            self._say(f"{where} signal {name}", "alive_counter names a signal the bench already drives")
            return None
        lo, hi = _signal_range(signal)
        if signal.is_float or signal.is_signed or signal.scale != 1 or signal.offset != 0 or lo != 0 or hi < 1:
            self._say(f"{where} signal {name}", "an alive counter needs an unsigned integer signal with scale 1, "
                      "offset 0 and range 0..n")
            return None
        return name, int(hi) + 1

    def _pages(self, where, message: Message, bound: list[QuantityBinding]) -> tuple[str | None, tuple[int, ...]]:
        if not message.is_multiplexed():
            return None, ()
        selectors = [s for s in message.signals if s.is_multiplexer]
        if len(selectors) != 1:
            self._say(where, f"has {len(selectors)} multiplexers; one is supported")
            return None, ()
        pages = {p for b in bound if b.pages for p in b.pages}
        if not pages:
            pages = {p for s in message.signals if s.multiplexer_ids for p in s.multiplexer_ids}
        return selectors[0].name, tuple(sorted(pages))

    def _constants(self, where, message: Message, table: dict, bound: set, header: set, multiplexer) -> dict:
        given = table.get("constants", {})
        if not isinstance(given, dict):
            self._say(f"[messages.{message.name}] constants", "expected a table of signal = value")
            given = {}
        signals = {s.name: s for s in message.signals}
        for name in given:
            if name not in signals:
                self._say(f"{where} signal {name}", "a constant for a signal the message does not have")
            elif name in bound or name in header or name == multiplexer:
                self._say(f"{where} signal {name}", "a constant for a signal the bench drives (a quantity, the E2E "
                          "header or the multiplexer)")
        out = {}
        for s in message.signals:
            if s.name in bound or s.name in header or s.name == multiplexer:
                continue
            lo, hi = _signal_range(s)
            value = given.get(s.name)
            if value is None:
                value = s.raw_initial * s.scale + s.offset if s.raw_initial is not None else 0
            if not _number(value) or not lo <= value <= hi:
                self._say(f"{where} signal {s.name}", f"no quantity drives it and its value {value!r} is outside "
                          f"[{lo:g}, {hi:g}]: give it a constant in [messages.{message.name}] constants")
                continue
            out[s.name] = value
        return out

    def _bitrate_switch(self, where, message: Message, table: dict) -> bool:
        if "bitrate_switch" in table:
            value = table["bitrate_switch"]
            if not isinstance(value, bool):
                self._say(where, f"bitrate_switch must be true or false, got {value!r}")
                return False
            if value and not message.is_fd:
                self._say(where, "bitrate_switch applies to CAN FD frames; this one is classic CAN")
                return False
            return value
        if not message.is_fd:
            return False
        attrs = message.dbc.attributes if message.dbc is not None else {}
        if "CANFD_BRS" in attrs:  # Vector's attribute: "0" or "1" (enum index or text)
            return str(attrs["CANFD_BRS"].value) in ("1", "True")
        return True


__all__ = ["Resolver"]
