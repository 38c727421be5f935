"""The mapping file: which of an ECU's signals carries each of the bench's physical quantities.

A mapping (TOML, ``dbc/mappings/*.toml``; the README's "Your ECU's catalogue" walks through one)
binds every quantity of :mod:`hil_common.quantities` to a message and signal of the ECU's
catalogue, with its conversion into SI (``SI = sign * scale * value + offset``, the scale from a
unit name such as ``mm``, ``bar``, ``kPa``, ``mA`` or given as a number), value maps for
enumerated quantities (bench name = the ECU's value or values), or declares it absent. Per
message it states the period (default: the catalogue's cycle time), the E2E protection (merged
with what the catalogue states), constants for signals the bench does not drive, and the bitrate
switch of CAN FD frames.

:func:`load_mapping` loads the catalogue, joins it with the bench's own messages
(:func:`hil_common.catalogue.combine`), resolves every binding and validates all of it before
anything starts; every failure is one line naming the file, the message and the signal, and all of
them are reported at once (:class:`MappingError`). The project's own DBC has its own mapping,
``dbc/mappings/clutch.toml``: its catalogue is one mapping among others.
"""

from __future__ import annotations

import functools
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from hil_common.binding import FrameDecoder, FrameEncoder, signal_bits
from hil_common.catalogue import Catalogue, CatalogueFile, combine, frame_problems, load_catalogue, project_catalogue
from hil_common.errors import ConfigError
from hil_common.mapping_resolve import Resolver
from hil_common.mapping_spec import OTHER, Conversion, MessageSpec, QuantityBinding, parse_fault_codes
from hil_common.quantities import GROUPS, QUANTITIES, RECEIVERS_OF_GROUP, TRUTH

PLANT_STEP_S = 10e-6  #: the plant emulator's integration step (plant_emulator PlantConfig.h, docs/model.md 5.2)
PROJECT_MAPPING = "clutch.toml"


class MappingError(ConfigError):
    """A mapping does not fit its catalogue; one line per problem, all of them."""

    def __init__(self, problems: list[str]):
        self.problems = list(problems)
        super().__init__("\n".join(self.problems))


def mappings_dir() -> Path:
    """The packaged mappings (``dbc/mappings``)."""
    return Path(str(resources.files("dbc") / "mappings"))


def default_mapping_path(catalogue: str | Path | None = None) -> Path | None:
    """The packaged mapping of a packaged catalogue (by file stem); the project's without one."""
    if catalogue is None:
        return mappings_dir() / PROJECT_MAPPING
    catalogue = Path(catalogue).resolve()
    packaged = Path(str(resources.files("dbc"))).resolve()
    candidate = mappings_dir() / f"{catalogue.stem}.toml"
    if packaged in catalogue.parents and candidate.is_file():
        return candidate
    return None


def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise MappingError([f"{path}: no such mapping file"]) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise MappingError([f"{path}: not a TOML mapping: {' '.join(str(exc).split())}"]) from None


def _bound_messages(data: dict, groups) -> set[str]:
    """Messages the quantity entries of ``groups`` name (a raw read, before validation)."""
    out = set()
    for group in groups:
        for entry in (data.get(group) or {}).values():
            if isinstance(entry, dict) and isinstance(entry.get("message"), str):
                out.add(entry["message"])
    return out


@dataclass(frozen=True, eq=False)
class Mapping:
    """A resolved, validated mapping: the bindings phase 2's nodes call.

    Attributes:
        path: the mapping file.
        catalogue: the ECU's catalogue joined with the bench's own messages.
        messages: every message that carries a bound quantity, by name.
        bindings: every bound quantity, by name (the truth from the project's mapping when the
            ECU's mapping has no ``[truth]``).
        absent: quantities the ECU's catalogue does not carry (declared so in the mapping).
    """

    path: Path
    catalogue: Catalogue
    messages: dict[str, MessageSpec]
    bindings: dict[str, QuantityBinding]
    absent: frozenset[str]
    #: bench fault name -> the ECU's fault code value (the mapping's [fault_codes]; clutch-bench faults --real-ecu)
    fault_codes: dict = field(default_factory=dict)

    def available(self, quantity: str) -> bool:
        """True when ``quantity`` is bound; False when it is absent from the ECU's catalogue."""
        if quantity not in QUANTITIES:
            raise KeyError(f"unknown quantity {quantity!r}; expected one of {sorted(QUANTITIES)}")
        return quantity in self.bindings

    def binding(self, quantity: str) -> QuantityBinding:
        """The binding of ``quantity``; KeyError naming the file when it is absent."""
        if not self.available(quantity):
            raise KeyError(f"quantity {quantity!r} is absent: {self.path} declares that the ECU's catalogue "
                           "does not carry it")
        return self.bindings[quantity]

    def messages_of(self, group: str) -> list[MessageSpec]:
        """Messages carrying quantities of ``group`` (sensors, commands, status, request, truth)."""
        if group not in GROUPS:
            raise KeyError(f"unknown group {group!r}; expected one of {list(GROUPS)}")
        return [m for m in self.messages.values() if group in m.groups]

    def sent_by(self, node: str) -> list[MessageSpec]:
        """Bound messages ``node`` (PLANT, ECU or BENCH) transmits."""
        return [m for m in self.messages.values() if m.sender == node]

    def received_by(self, node: str) -> list[MessageSpec]:
        """Bound messages ``node`` (PLANT, ECU or BENCH) reads (quantities.RECEIVERS_OF_GROUP)."""
        return [m for m in self.messages.values() if any(node in RECEIVERS_OF_GROUP[g] for g in m.groups)]

    def encoder(self, message: str) -> FrameEncoder:
        """A fresh encoder of ``message`` (own buffer and E2E counter): one per sending node."""
        spec = self.messages[message]
        return FrameEncoder(spec, self.catalogue.message(message), [self.bindings[q] for q in spec.quantities])

    def decoder(self, message: str) -> FrameDecoder:
        """A fresh decoder of ``message`` (own E2E receiver state): one per receiving node."""
        spec = self.messages[message]
        return FrameDecoder(spec, self.catalogue.message(message), [self.bindings[q] for q in spec.quantities])

    def decoders(self, messages: list[str] | None = None) -> dict[tuple[int, bool], FrameDecoder]:
        """Fresh decoders by (frame id, extended flag), for a receive dispatch."""
        names = list(self.messages) if messages is None else messages
        return {(self.messages[n].frame_id, self.messages[n].is_extended): self.decoder(n) for n in names}

    def to_dict(self) -> dict:
        """The resolved mapping as plain data (``clutch-bench dbc --json``)."""
        return {
            "mapping": str(self.path), "catalogue": str(self.catalogue.ecu.path),
            "absent": sorted(self.absent),
            "quantities": {q: b.to_dict() for q, b in self.bindings.items()},
            "messages": {n: m.to_dict() for n, m in self.messages.items()},
        }


def load_mapping(path: str | Path | None = None, catalogue: str | Path | None = None, *,
                 plant_step_s: float = PLANT_STEP_S) -> Mapping:
    """Load, resolve and validate a mapping against its catalogue.

    Args:
        path: the mapping file; None: the packaged mapping of ``catalogue`` (the project's own
            when ``catalogue`` is None too).
        catalogue: the ECU's catalogue (DBC, ARXML or KCD); None: the mapping's ``catalogue`` key,
            relative to the mapping file.
        plant_step_s: the plant's integration step; every period must be a multiple of it.

    Raises:
        MappingError: every problem, one line each (file, message, signal).
        CatalogueError: a catalogue cannot be loaded or overlaps the bench's own messages.
    """
    if path is None:
        path = default_mapping_path(catalogue)
        if path is None:
            load_catalogue(catalogue)  # a catalogue that is missing or not one is said as such first
            raise MappingError([f"{catalogue}: no mapping given; the bench cannot guess which of this catalogue's "
                                "signals carries which quantity: give a mapping file (--mapping)"])
    path = Path(path)
    data = _read_toml(path)
    ecu = _ecu_catalogue(path, data, catalogue)
    project = project_catalogue()
    project_data = _read_toml(mappings_dir() / PROJECT_MAPPING)
    inherit_truth = TRUTH not in data
    ecu_facing = _bound_messages(project_data, [g for g in GROUPS if g != TRUTH or not inherit_truth])
    bench_names = [m.name for m in project.db.messages if m.name not in ecu_facing]
    joined = combine(ecu, project, bench_names)
    problems = frame_problems(ecu)
    resolver = Resolver(path, data, joined, ecu, plant_step_s, problems, groups=[g for g in GROUPS if g != TRUTH or not inherit_truth])
    messages, bindings, absent = resolver.run()
    if inherit_truth:  # the plant's truth stays in the bench's own messages, bound by the project's mapping
        truth = Resolver(mappings_dir() / PROJECT_MAPPING, {TRUTH: project_data.get(TRUTH, {})}, joined, project,
                         plant_step_s, problems, groups=[TRUTH], bench_file=True)
        more_messages, more_bindings, _ = truth.run()
        messages.update(more_messages)
        bindings.update(more_bindings)
    fault_codes, code_problems = parse_fault_codes(data.get("fault_codes"), path)
    problems += code_problems
    if problems:
        raise MappingError(problems)
    return Mapping(path, joined, messages, bindings, frozenset(absent), fault_codes)


def _ecu_catalogue(path: Path, data: dict, catalogue: str | Path | None) -> CatalogueFile:
    if catalogue is None:
        named = data.get("catalogue")
        if not isinstance(named, str):
            raise MappingError([f"{path}: no catalogue: give the ECU's DBC, ARXML or KCD (--dbc) or a "
                                "`catalogue` key in the mapping"])
        catalogue = (path.parent / named).resolve()
    catalogue = Path(catalogue)
    project = project_catalogue()
    if catalogue.resolve() == project.path.resolve():
        return project  # the very object the bench's own messages come from
    return load_catalogue(catalogue)


@functools.lru_cache(maxsize=None)
def project_mapping() -> Mapping:
    """The project's own catalogue through its own mapping (cached)."""
    return load_mapping()


__all__ = ["Mapping", "MappingError", "MessageSpec", "QuantityBinding", "Conversion", "OTHER", "load_mapping",
           "project_mapping", "default_mapping_path", "mappings_dir", "PLANT_STEP_S", "signal_bits"]
