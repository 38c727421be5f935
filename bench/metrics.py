"""Metrics and verdicts computed from bus frames alone, as a bench wired to a real ECU would.

The live run and ``clutch-bench report`` both feed their frames one by one to the same
accumulator (:class:`bench.metric_stream.RunAccumulator`: the live run as the recorder logs each
frame, the report as it reads the log; :func:`evaluate` for a list of frames), so they cannot
disagree, and a run's memory does not grow with its length.

Frames are decoded through the scenario's mapping (:mod:`hil_common.mapping`), so the figures are
the same whatever the ECU's catalogue: quantities in SI units and the bench's codes, whichever
message, identifier, scaling, byte order, page or CAN FD frame carries them. Per shift (requests
found in the frames carrying ``shift_command``): the docs/model.md 8.2 indexes of the true position
against the ECU's own reference x* (zero-order held at the truth instants) and against the bench's
expected trajectory (:mod:`bench.expected`, derived from the scenario), the chamber-pressure error
against p2*, and a verdict per threshold. A quantity the ECU's catalogue does not carry (declared
absent in its mapping) makes the figures that need it *not available*: their value is None, their
verdict is not judged (``passed`` None, with the reason), never invented. Per message: frame
count, rate, cycle-time statistics from the frames' timestamps, timeouts (silences longer than
``timeout_factor`` periods) and, for E2E-protected messages, the receiver's counts (CRC errors,
repeated counters, jumps, lost frames, wrong sequences) through the message's own E2E profile.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Iterable

import numpy as np

from bench.metric_stream import RunAccumulator
from bench.recorder import Frame
from bench.scenario import Scenario
from hil_common.binding import UNMAPPED
from hil_common.codec import Codec
from hil_common.enums import FaultCode, names
from hil_common.mapping import Mapping
from hil_common.shift import DURATION_FRACTION, SETTLE_FRACTION
from bench.shift_window import ShiftRecord, ShiftWindow  # noqa: F401  (ShiftRecord: its old home)

TIMEOUT_FACTOR = 10.0
END_TOLERANCE_S = 0.01  #: a log may end this much before a shift's settling time and still cover it
THRESHOLD_OF_INDEX = {"rms_error": "rms_error", "max_error": "max_error", "opening_time": "opening_time",
                      "closing_time": "closing_time", "traction_interruption": "traction_interruption"}
#: the quantities each figure needs besides the plant's true position
NEEDS = {"rms_error": ("position_ref",), "max_error": ("position_ref",), "rms_pressure_error": ("pressure_ref",),
         "max_pressure_error": ("pressure_ref",)}


@dataclass
class MessageSeries:
    """Decoded frames of one message: timestamps, one array per quantity (mapped messages) or per
    signal (the bench's own messages), and the payloads. A quantity a multiplexed frame's page does
    not carry is NaN in that frame's slot."""

    t: np.ndarray
    values: dict[str, np.ndarray]
    payloads: list[bytes]

    @property
    def signals(self) -> dict[str, np.ndarray]:  # the name the bench's own messages had
        return self.values


@dataclass
class Decoded:
    """Every frame of a log, decoded."""

    messages: dict[str, MessageSeries]
    bad: dict  #: unknown_ids, wrong_length, unmapped_values (ECU values without a bench name)
    quantity_message: dict[str, str] = field(default_factory=dict)  #: quantity -> the message carrying it

    def quantity(self, name: str) -> tuple[np.ndarray, np.ndarray] | None:
        """(t, values) of a quantity at the frames that carry it; None when none did."""
        message = self.quantity_message.get(name)
        series = self.messages.get(message) if message else None
        if series is None or name not in series.values:
            return None
        y = series.values[name]
        keep = ~np.isnan(y)
        if not keep.any():
            return None
        return series.t[keep], y[keep]

    def get(self, name: str) -> MessageSeries | None:
        return self.messages.get(name)

    def __getitem__(self, name: str) -> MessageSeries:
        return self.messages[name]


def decode_frames(frames: Iterable[Frame], codec: Codec | None = None, mapping: Mapping | None = None) -> Decoded:
    """Group frames by message (identifier and extended flag) and decode them through the mapping
    (the ECU's messages) or the project's codec (the bench's own); unknown ids and bad lengths are counted."""
    from hil_common.mapping import project_mapping

    codec = codec or Codec()
    mapping = mapping or project_mapping()
    own = mapping.catalogue.own - set(mapping.messages)
    readers = {}
    for name, decoder in ((n, mapping.decoder(n)) for n in mapping.messages):
        readers[(decoder.frame_id, decoder.is_extended_id)] = (name, decoder.length, decoder.values)
    for m in codec.db.messages:
        if m.name in own:
            readers[(m.frame_id, bool(m.is_extended_frame))] = (m.name, m.length, codec[m.name].decode)
    decoders = {name: mapping.decoder(name) for name in mapping.messages}
    times: dict[str, list[float]] = {}
    rows: dict[str, list[dict]] = {}
    payloads: dict[str, list[bytes]] = {}
    bad = {"unknown_ids": {}, "wrong_length": {}, "unmapped_values": {}}
    for f in frames:
        key = (f.arbitration_id, bool(getattr(f, "is_extended", False)))
        reader = readers.get(key)
        if reader is None:
            label = hex(f.arbitration_id) + ("x" if key[1] else "")
            bad["unknown_ids"][label] = bad["unknown_ids"].get(label, 0) + 1
            continue
        name, length, decode = reader
        if len(f.data) != length:
            bad["wrong_length"][name] = bad["wrong_length"].get(name, 0) + 1
            continue
        if name in decoders:
            decode = decoders[name].values  # counts the ECU's values that have no bench name
        times.setdefault(name, []).append(f.t)
        rows.setdefault(name, []).append(decode(f.data))
        payloads.setdefault(name, []).append(f.data)
    unmapped: Counter = Counter()
    for decoder in decoders.values():
        for (q, value), n in decoder.unmapped.items():
            unmapped[f"{q}={value:g}"] += n
    bad["unmapped_values"] = dict(unmapped)
    series = {}
    for name, ts in times.items():
        keys = list(dict.fromkeys(k for r in rows[name] for k in r))
        values = {k: np.array([r.get(k, math.nan) for r in rows[name]], dtype=float) for k in keys}
        series[name] = MessageSeries(np.array(ts), values, payloads[name])
    return Decoded(series, bad, {q: b.message for q, b in mapping.bindings.items()})


def expected_periods(scenario: Scenario, codec: Codec | None = None) -> dict[str, float]:
    """Periods the scenario makes each periodic message run at (:attr:`Scenario.periods`)."""
    return dict(scenario.periods)



def absent_reason(mapping: Mapping, quantity: str) -> str:
    """Why a figure is not available: the quantity is absent from the ECU's catalogue."""
    return f"{quantity} is absent from the ECU's catalogue ({mapping.path.name} declares it)"


def shift_result(window: ShiftWindow, seen: set[str], t_end: float, mapping: Mapping) -> dict:
    """Indexes and verdicts of one shift; figures that need an absent quantity are not available.

    Args:
        window: the shift's samples, reduced (:class:`bench.shift_window.ShiftWindow`).
        seen: the quantities the record has samples of (anywhere in it).
        t_end: the end of the record (a shift not settled by then is incomplete).
    """
    record = window.record
    out = {"index": record.index, "request_id": record.request_id, "kind": record.kind, "T": record.T,
           "t_request": record.t_request}
    has_ref = mapping.available("position_ref")
    if "true_position" not in seen or (has_ref and "position_ref" not in seen):
        what = "true position" if "true_position" not in seen else "ECU position reference (position_ref)"
        out["error"] = f"no frames with the {what}: cannot evaluate"
        out["verdicts"] = [{"name": "evaluable", "passed": False, "value": None, "limit": None}]
        out["passed"] = False
        return out
    figures = window.figures()
    rms_p, max_p = figures.pop("rms_pressure_error"), figures.pop("max_pressure_error")
    out.update({k: figures[k] for k in ("kind", "T", "t0", "rms_error", "max_error", "opening_time", "closing_time",
                                         "traction_interruption", "samples")})
    out.update({"rms_error_vs_expected": figures["rms_error_vs_expected"],
                "max_error_vs_expected": figures["max_error_vs_expected"], "window_end": record.window_end})
    out["rms_pressure_error"] = out["max_pressure_error"] = None
    if mapping.available("pressure_ref") and "pressure_ref" in seen and "true_chamber_pressure" in seen:
        out["rms_pressure_error"], out["max_pressure_error"] = rms_p, max_p
    out["not_available"] = {}
    for figure, quantities in NEEDS.items():
        for q in quantities:
            if not mapping.available(q):
                out[figure] = None
                out["not_available"][figure] = absent_reason(mapping, q)
    out["verdicts"] = _verdicts(out, record.thresholds)
    settled = record.t_request + (DURATION_FRACTION[record.kind] + SETTLE_FRACTION) * record.T
    out["complete"] = t_end + END_TOLERANCE_S >= settled  # an interrupted run or a cut log may end mid-shift
    if not out["complete"]:
        out["verdicts"].append({"name": "recorded to its end", "passed": False, "value": t_end, "limit": settled})
    out["passed"] = all(v["passed"] is not False for v in out["verdicts"])
    return out


def _verdicts(figures: dict, thresholds: dict[str, float]) -> list[dict]:
    verdicts = []
    missing = figures.get("not_available", {})
    for index, key in THRESHOLD_OF_INDEX.items():
        if key not in thresholds:
            continue
        value = figures.get(index)
        applicable = {"opening_time": figures["kind"] in ("full", "open"),
                      "closing_time": figures["kind"] in ("full", "close"),
                      "traction_interruption": figures["kind"] == "full"}.get(index, True)
        if not applicable:
            continue
        if index in missing:
            verdicts.append(not_judged(index, thresholds[key], missing[index]))
            continue
        passed = value is not None and not (isinstance(value, float) and math.isnan(value)) and value <= thresholds[key]
        verdicts.append({"name": index, "passed": bool(passed), "value": value, "limit": thresholds[key]})
    return verdicts


def not_judged(name: str, limit, reason: str) -> dict:
    """A verdict the bench cannot give: the figure it needs is not available (reported as skipped)."""
    return {"name": name, "passed": None, "value": None, "limit": limit, "available": False, "reason": reason}



def status_label(quantity: str, value: float, available: bool) -> str | None:
    """An ECU state or fault code as the bench names it: "unmapped" for an ECU value its mapping
    names no bench code for, "" when not seen yet, None for a quantity absent from the catalogue."""
    from hil_common.enums import EcuState

    if not available:
        return None
    if math.isnan(value):
        return ""  # not yet seen (a page not received yet)
    code = int(value)
    table = _NAMES.get(quantity)
    if table is None:
        table = _NAMES[quantity] = names(EcuState if quantity == "ecu_state" else FaultCode)
    return "unmapped" if code == UNMAPPED else table.get(code, str(code))


_NAMES: dict[str, dict[int, str]] = {}


def accumulator(scenario: Scenario, *, plots: bool = True, compiled: bool = False) -> RunAccumulator:
    """A fresh accumulator of the run's figures (feed it every frame, then :func:`results`; ``compiled``:
    see :class:`~bench.metric_stream.RunAccumulator`)."""
    return RunAccumulator(scenario, timeout_factor=TIMEOUT_FACTOR, plots=plots, compiled=compiled)


def results(acc: RunAccumulator, *, t_end: float | None = None, bus_load: dict | None = None,
            bus: dict | None = None) -> dict:
    """Every figure of a run fed to ``acc``, with the verdicts (the record ends at ``t_end``,
    default its last frame); the run's bus-load assessment is computed from ``bus`` (a bus
    description) when ``bus_load`` is not given."""
    from bench.bus_check import assess

    acc.finish()
    scenario, mapping = acc.scenario, acc.mapping
    t_start = acc.t_start if acc.t_start is not None else 0.0
    t_end = t_end if t_end is not None else (acc.t_last if acc.frames else 0.0)
    messages = {name: s.result(t_start, t_end) for name, s in acc.stats.items()}
    shifts = [shift_result(w, acc.seen, t_end, mapping) for w in sorted(acc.done, key=lambda w: w.record.index)]
    run_verdicts = _run_verdicts(scenario, messages, shifts, acc.events, mapping)
    return {"scenario": scenario.name, "t_start": t_start, "t_end": t_end, "frames": acc.frames,
            "bad_frames": acc.bad, "messages": messages, "shifts": shifts, "ecu_events": list(acc.events),
            "catalogue": catalogue_summary(mapping), "bus_load": bus_load or assess(scenario, bus or {}),
            "verdicts": run_verdicts,
            "passed": all(v["passed"] is not False for v in run_verdicts)}


def evaluate(frames: Iterable[Frame], scenario: Scenario, *, t_end: float | None = None, bus_load: dict | None = None,
             bus: dict | None = None) -> dict:
    """Every figure of a run, with the verdicts: ``frames`` (in time order) fed one by one to an
    accumulator, as the live run feeds its own (:func:`accumulator`, :func:`results`).

    Args:
        frames: the run's frames, in time order.
        scenario: what was run (its mapping decodes the frames).
        t_end: the end of the record (default: the last frame's time).
        bus_load: the run's bus-load assessment (:func:`bench.bus_check.check_bus`); computed from
            ``bus`` (a bus description) when not given.
    """
    acc = accumulator(scenario, plots=False)
    for f in frames:
        acc.add(f)
    return results(acc, t_end=t_end, bus_load=bus_load, bus=bus)


def catalogue_summary(mapping: Mapping) -> dict:
    """Which catalogue and mapping the figures were decoded with, and what they do not carry."""
    return {"catalogue": str(mapping.catalogue.ecu.path), "mapping": str(mapping.path),
            "absent": sorted(mapping.absent),
            "not_available": {q: absent_reason(mapping, q) for q in sorted(mapping.absent)}}


def _run_verdicts(scenario: Scenario, messages: dict, shifts: list[dict], events: list[dict],
                  mapping: Mapping) -> list[dict]:
    expected_faults = {f.expect_fault for f in (*scenario.faults, *scenario.bus_faults) if f.expect_fault}
    timeouts = sum(m["timeouts"] for m in messages.values())
    e2e = sum(m.get("e2e", {}).get("errors", 0) for m in messages.values())
    verdicts = [
        {"name": "all shifts served",
         "passed": len(shifts) == len(scenario.shifts) and all(s["passed"] for s in shifts),
         "value": sum(bool(s["passed"]) for s in shifts), "limit": len(scenario.shifts)},
        {"name": "timeouts", "passed": timeouts <= scenario.thresholds["timeouts"], "value": timeouts,
         "limit": scenario.thresholds["timeouts"]},
        {"name": "e2e_errors", "passed": e2e <= scenario.thresholds["e2e_errors"], "value": e2e,
         "limit": scenario.thresholds["e2e_errors"]},
    ]
    if mapping.available("fault_code"):
        seen_faults = {e["fault"] for e in events if e["fault"] not in ("NONE", None)}
        verdicts.append({"name": "ecu faults as expected", "passed": seen_faults == expected_faults,
                         "value": sorted(seen_faults), "limit": sorted(expected_faults)})
    else:
        verdicts.append(not_judged("ecu faults as expected", sorted(expected_faults),
                                   absent_reason(mapping, "fault_code")))
    return verdicts
