"""The BENCH node: sends the scenario's requests and faults on time, watches every message,
and keeps the live figures the dashboard shows (the bus log is the recorder's, a listener on the
bench's handle: :class:`bench.recorder.Recorder`).

It speaks the ECU's catalogue through the mapping: a shift request is the request quantities
(shift command, shift time, request id) in whatever message carries them; the ECU's status and the
plant's truth are read as quantities. A quantity the ECU's catalogue does not carry (absent in the
mapping) is None in the live view, never invented.
"""

from __future__ import annotations

import collections
import threading
from dataclasses import dataclass, field

import can

from bench.scenario import Scenario
from hil_common.codec import Codec
from hil_common.contract import BENCH
from hil_common.mapping import Mapping
from hil_common.node import NodeABC
from hil_common.quantities import REQUEST
from hil_common.shift import COMMAND_OF_KIND

TRACE_POINTS = 400
#: the quantities the live view shows (BenchNode._on_message)
SHOWN = frozenset({"ecu_state", "fault_code", "position_ref", "pressure_ref", "line_pressure", "true_chamber_pressure",
                   "true_coil_current", "true_position"})
#: live trace key -> the quantity it follows (x and p2 are the plant's truth, x* and p2* the ECU's status)
TRACE_QUANTITIES = {"x": "true_position", "x_ref": "position_ref", "p2": "true_chamber_pressure",
                    "p2_ref": "pressure_ref"}


@dataclass(order=True)
class _Event:
    t: float
    order: int
    message: str = field(compare=False)
    values: dict = field(compare=False)
    label: str = field(compare=False)


@dataclass
class LiveView:
    """What the dashboard reads (copied under the node's lock); None: the ECU's catalogue does not carry it."""

    t: float = 0.0
    ecu_state: int | None = 0
    fault_code: int | None = 0
    x: float = 0.0
    x_ref: float | None = 0.0
    p1: float = 0.0
    p2: float = 0.0
    p2_ref: float | None = 0.0
    current: float = 0.0
    phase: str = "waiting"
    shift_index: int = -1
    trace: dict = field(default_factory=dict)  #: t and the TRACE_QUANTITIES the catalogue carries


class BenchNode(NodeABC):
    """BENCH: event messages only; its step sends whatever the scenario has due."""

    NAME = BENCH

    def __init__(self, bus: can.BusABC, scenario: Scenario, *, periods: dict[str, float],
                 codec: Codec | None = None, timeout_factor: float = 10.0, mapping: Mapping | None = None):
        mapping = mapping or scenario.mapping
        super().__init__(bus, mapping=mapping, codec=codec, timeout_factor=timeout_factor)
        for name, period in periods.items():  # the periods the scenario makes each message run at
            if name in self.monitors:
                self.monitors[name].period_ns = None if period is None else round(period * 1e9)
        self.scenario = scenario
        #: the mapped messages that carry something the live view shows
        self._shown = frozenset(name for name, entry in self.rx.items() if entry.mapped
                                and SHOWN.intersection(self.mapping.messages[name].quantities))
        self.request_message = self.mapping.binding("shift_command").message
        self.events = self._schedule(scenario)
        self.lock = threading.Lock()
        available = self.mapping.available
        self.view = LiveView(ecu_state=0 if available("ecu_state") else None,
                             fault_code=0 if available("fault_code") else None,
                             x_ref=0.0 if available("position_ref") else None,
                             p2_ref=0.0 if available("pressure_ref") else None)
        keys = ["t"] + [k for k, q in TRACE_QUANTITIES.items() if available(q)]
        self.view.trace = {k: collections.deque(maxlen=TRACE_POINTS) for k in keys}
        self._trace_t = self.view.trace["t"]
        #: (points, the view's field they follow: a trace key is the field's name)
        self._traced = tuple((self.view.trace[k], k) for k in keys[1:])

    def _schedule(self, scenario: Scenario) -> list[_Event]:
        events, order = [], 0
        for k, shift in enumerate(scenario.shifts):
            values = {"shift_command": COMMAND_OF_KIND[shift.command], "request_id": k + 1, "shift_time": shift.T}
            events.append(_Event(shift.t_request, order, self.request_message, values,
                                 f"shift {k + 1}: {shift.command} T={shift.T:g} s"))
            order += 1
        for fault in scenario.faults:  # each one cleared alone: faults of a scenario may overlap
            where = f"{fault.type}" + (f" on {fault.channel}" if fault.channel else "")
            events.append(_Event(fault.at, order, "PLANT_FAULT", fault.signals(), f"fault {where}"))
            order += 1
            if fault.duration is not None:
                events.append(_Event(fault.at + fault.duration, order, "PLANT_FAULT", fault.signals(clear=True),
                                     f"fault {where} cleared"))
                order += 1
        return sorted(events)

    # -- node hooks -------------------------------------------------------------------
    def _tick(self, now_ns: int) -> None:
        t = now_ns * 1e-9
        while self.events and self.events[0].t <= t + 1e-12:
            event = self.events.pop(0)
            self.send(event.message, event.values, now_ns)
            if event.message == self.request_message and "shift_command" in event.values:
                with self.lock:
                    self.view.shift_index += 1
                    self.view.phase = event.label
        self.view.t = t  # one store, atomic: no lock (the lock keeps a frame's several fields together)

    def _compose(self, name: str, now_ns: int):
        return None

    def _on_message(self, name: str, values: dict[str, float], now_ns: int) -> None:
        if name not in self._shown:  # nothing the live view shows (the bench's own messages, the sensors,
            return  # the command): counted by the monitors
        view, lock = self.view, self.lock
        lock.acquire()  # (acquire and release: half the cost of `with`, and this runs for most frames)
        try:
            if "ecu_state" in values:
                view.ecu_state = int(values["ecu_state"])
            if "fault_code" in values:
                view.fault_code = int(values["fault_code"])
            if "position_ref" in values:
                view.x_ref = values["position_ref"]
            if "pressure_ref" in values:
                view.p2_ref = values["pressure_ref"]
            if "line_pressure" in values:
                view.p1 = values["line_pressure"]
            if "true_chamber_pressure" in values:
                view.p2 = values["true_chamber_pressure"]
            if "true_coil_current" in values:
                view.current = values["true_coil_current"]
            if "true_position" in values:
                view.x = values["true_position"]
                self._trace_t.append(now_ns * 1e-9)
                for points, attr in self._traced:
                    points.append(getattr(view, attr))
        finally:
            lock.release()

    def _on_timeout(self, name: str, now_ns: int) -> None:
        pass  # counted by the monitor; the verdict counts timeouts from the log

    def snapshot(self) -> LiveView:
        with self.lock:
            v = self.view
            return LiveView(v.t, v.ecu_state, v.fault_code, v.x, v.x_ref, v.p1, v.p2, v.p2_ref, v.current, v.phase,
                            v.shift_index, {k: list(d) for k, d in v.trace.items()})


__all__ = ["BenchNode", "LiveView", "REQUEST", "TRACE_QUANTITIES"]
