"""Metrics and verdicts computed from bus frames alone, as a bench wired to a real ECU would.

The live run and ``clutch-bench report`` both call :func:`evaluate` on the list of frames
(the live run from memory, the report from the log), so they cannot disagree.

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

from bench.expected import X_OPEN, expected_shift
from bench.indexes import shift_indexes, tracking_error
from bench.recorder import Frame
from bench.scenario import Scenario
from hil_common.binding import UNMAPPED
from hil_common.codec import Codec
from hil_common.enums import FaultCode, names
from hil_common.mapping import Mapping
from hil_common.shift import DURATION_FRACTION, KIND_OF_COMMAND, SETTLE_FRACTION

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


def message_metrics(decoded: Decoded, periods: dict[str, float], t_start: float, t_end: float,
                    mapping: Mapping, timeout_factor: float = TIMEOUT_FACTOR) -> dict[str, dict]:
    """Per periodic message: counts, rate, cycle statistics, timeouts, E2E counts."""
    out = {}
    for name, period in sorted(periods.items()):
        s = decoded.get(name)
        t = s.t if s is not None else np.array([])
        limit = timeout_factor * period
        edges = np.concatenate(([t_start], t, [t_end]))
        gaps = np.diff(edges)
        timeouts = int(np.sum(gaps > limit + 1e-9))
        dt = np.diff(t)
        entry = {"period_s": period, "frames": int(t.size), "timeouts": timeouts,
                 "rate_hz": float((t.size - 1) / (t[-1] - t[0])) if t.size > 1 and t[-1] > t[0] else 0.0,
                 "cycle_mean_s": float(dt.mean()) if dt.size else None,
                 "cycle_std_s": float(dt.std(ddof=1)) if dt.size > 1 else None,
                 "cycle_min_s": float(dt.min()) if dt.size else None,
                 "cycle_max_s": float(dt.max()) if dt.size else None}
        spec = mapping.messages.get(name)
        if spec is not None and spec.e2e is not None:
            receiver = mapping.decoder(name).e2e  # a fresh receiver: the log's own sequence
            for payload in (s.payloads if s is not None else []):
                receiver.check(payload)
            c = receiver.counters
            entry["e2e"] = {"profile": spec.e2e.profile, "ok": c.ok, "crc_errors": c.crc_errors,
                            "repeated": c.repeated, "jumps": c.jumps, "lost_frames": c.lost_frames,
                            "wrong_sequence": c.wrong_sequence, "errors": c.errors}
        out[name] = entry
    return out


def _held(t_query: np.ndarray, t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Zero-order hold of (t, y) at the query times (NaN before the first sample)."""
    idx = np.searchsorted(t, t_query + 1e-12, side="right") - 1
    out = np.where(idx >= 0, y[np.clip(idx, 0, None)], np.nan)
    return out


@dataclass
class ShiftRecord:
    """What the bench knows of one request."""

    index: int
    request_id: int
    kind: str
    T: float
    t_request: float
    thresholds: dict[str, float] = field(default_factory=dict)
    t_until: float = math.inf  #: the next request (end of this shift's evaluation)
    expected: tuple[str, float] | None = None  #: (kind, T) the scenario asked for, when it names this shift


def _requests(decoded: Decoded, scenario: Scenario) -> list[ShiftRecord]:
    commands = decoded.quantity("shift_command")
    if commands is None:
        return []
    t_req, command = commands
    T = decoded.quantity("shift_time")
    ids = decoded.quantity("request_id")
    records = []
    for k in range(t_req.size):
        kind = KIND_OF_COMMAND.get(int(command[k]))
        if kind is None:
            continue
        n = len(records)
        step = scenario.shifts[n] if n < len(scenario.shifts) else None
        thresholds = step.thresholds if step is not None else dict(scenario.thresholds)
        records.append(ShiftRecord(n, int(ids[1][k]) if ids is not None else n + 1, kind,
                                   float(T[1][k]) if T is not None else (step.T if step else math.nan),
                                   float(t_req[k]), thresholds,
                                   expected=(step.command, step.T) if step is not None else None))
    for this, following in zip(records, records[1:]):
        this.t_until = following.t_request
    return records


def absent_reason(mapping: Mapping, quantity: str) -> str:
    """Why a figure is not available: the quantity is absent from the ECU's catalogue."""
    return f"{quantity} is absent from the ECU's catalogue ({mapping.path.name} declares it)"


def shift_metrics(decoded: Decoded, record: ShiftRecord, t_end: float, mapping: Mapping | None = None) -> dict:
    """Indexes and verdicts of one shift; figures that need an absent quantity are not available."""
    from hil_common.mapping import project_mapping

    mapping = mapping or project_mapping()
    out = {"index": record.index, "request_id": record.request_id, "kind": record.kind, "T": record.T,
           "t_request": record.t_request}
    truth = decoded.quantity("true_position")
    has_ref = mapping.available("position_ref")
    x_ref_series = decoded.quantity("position_ref") if has_ref else None
    if truth is None or (has_ref and x_ref_series is None):
        what = "true position" if truth is None else "ECU position reference (position_ref)"
        out["error"] = f"no frames with the {what}: cannot evaluate"
        out["verdicts"] = [{"name": "evaluable", "passed": False, "value": None, "limit": None}]
        out["passed"] = False
        return out
    t, x = truth
    x_ref = _held(t, *x_ref_series) if x_ref_series is not None else np.zeros_like(x)
    idx = shift_indexes(t, x, np.nan_to_num(x_ref), kind=record.kind, T=record.T, t0=record.t_request,
                        t_until=record.t_until)
    kind, T = record.expected or (record.kind, record.T)  # what the scenario asked for
    x_start = X_OPEN if kind == "close" else 0.0
    x_exp = expected_shift(kind, T, x_start).at(t - record.t_request)
    window_end = record.t_request + DURATION_FRACTION[record.kind] * record.T
    rms_exp, max_exp, _ = tracking_error(t, x, x_exp, record.t_request, window_end)
    out.update(idx.as_dict())
    out.update({"rms_error_vs_expected": rms_exp, "max_error_vs_expected": max_exp, "window_end": window_end})
    out["rms_pressure_error"] = out["max_pressure_error"] = None
    p2_ref_series = decoded.quantity("pressure_ref") if mapping.available("pressure_ref") else None
    p2 = decoded.quantity("true_chamber_pressure")
    if p2_ref_series is not None and p2 is not None:
        p2_ref = _held(p2[0], *p2_ref_series)
        out["rms_pressure_error"], out["max_pressure_error"], _ = tracking_error(
            p2[0], p2[1], np.nan_to_num(p2_ref), record.t_request, window_end)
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


def ecu_events(decoded: Decoded, mapping: Mapping | None = None) -> list[dict]:
    """ECU state and fault-code changes seen in the ECU's status (the bench's names; "unmapped" for
    an ECU value its mapping gives no name; None for an absent quantity)."""
    from hil_common.mapping import project_mapping

    mapping = mapping or project_mapping()
    state, fault = decoded.quantity("ecu_state"), decoded.quantity("fault_code")
    if state is None and fault is None:
        return []
    tables = {q: names(_enum_of(q)) for q in ("ecu_state", "fault_code")}
    stamps = np.unique(np.concatenate([s[0] for s in (state, fault) if s is not None]))
    held = {q: (_held(stamps, *s) if s is not None else np.full(stamps.size, np.nan))
            for q, s in (("ecu_state", state), ("fault_code", fault))}
    events, last = [], None
    for k in range(stamps.size):
        now = tuple(_label(tables[q], held[q][k], mapping.available(q)) for q in ("ecu_state", "fault_code"))
        if now != last and not any(v == "" for v in now):
            events.append({"t": float(stamps[k]), "state": now[0], "fault": now[1]})
            last = now
    return events


def _enum_of(quantity: str):
    from hil_common.enums import EcuState

    return EcuState if quantity == "ecu_state" else FaultCode


def _label(table: dict[int, str], value: float, available: bool) -> str | None:
    if not available:
        return None
    if math.isnan(value):
        return ""  # not yet seen (a page not received yet)
    code = int(value)
    return "unmapped" if code == UNMAPPED else table.get(code, str(code))


def evaluate(frames: list[Frame], scenario: Scenario, *, t_end: float | None = None, bus_load: dict | None = None,
             bus: dict | None = None) -> dict:
    """Every figure of a run, with the verdicts.

    Args:
        frames: the run's frames, in time order.
        scenario: what was run (its mapping decodes the frames).
        t_end: the end of the record (default: the last frame's time).
        bus_load: the run's bus-load assessment (:func:`bench.bus_check.check_bus`); computed from
            ``bus`` (a bus description) when not given.
    """
    from bench.bus_check import assess

    mapping = scenario.mapping
    decoded = decode_frames(frames, mapping=mapping)
    t_start = frames[0].t if frames else 0.0
    t_end = t_end if t_end is not None else (frames[-1].t if frames else 0.0)
    messages = message_metrics(decoded, expected_periods(scenario), t_start, t_end, mapping)
    shifts = [shift_metrics(decoded, r, t_end, mapping) for r in _requests(decoded, scenario)]
    events = ecu_events(decoded, mapping)
    run_verdicts = _run_verdicts(scenario, messages, shifts, events, mapping)
    return {"scenario": scenario.name, "t_start": t_start, "t_end": t_end, "frames": len(frames),
            "bad_frames": decoded.bad, "messages": messages, "shifts": shifts, "ecu_events": events,
            "catalogue": catalogue_summary(mapping), "bus_load": bus_load or assess(scenario, bus or {}),
            "verdicts": run_verdicts,
            "passed": all(v["passed"] is not False for v in run_verdicts)}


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
