"""The closed loop offline, one sample at a time: plant and soft ECU coupled in-process with a ZOH at Ts.

This is the reference of the batch closed loop (:mod:`bench.closed_loop`, one compiled call per
shift), which must give the same indexes; both record at 0.1 ms and share :func:`evaluate_shifts`.

It calls the very per-cycle functions the CAN nodes call (:meth:`Plant.advance` and
:meth:`ClutchEcu.sample`), with the same two-phase ordering as lockstep (the plant advances to
t_k, then the ECU samples at t_k and its command is held over [t_k, t_k + Ts)). With
``quantise_sensors`` the sensor values go through the DBC's SENSOR_FRAME encoding, exactly
what the ECU node reads from the bus.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from bench.indexes import ShiftIndexes, shift_indexes
from hil_common.codec import Codec
from plant_emulator.config import PlantConfig
from plant_emulator.plant import Plant
from plant_emulator.sensors import SensorConfig
from soft_ecu.design_model import DesignModel
from soft_ecu.ecu_logic import ClutchEcu, ShiftCommand
from soft_ecu.gains import Gains

RECORD_PERIOD_S = 1e-4  #: docs/model.md 8.2 samples the error every 0.1 ms
BENCHMARK_T0 = 0.05  #: docs/model.md 8.1
BENCHMARK_TAIL = 0.15
_KIND = {ShiftCommand.FULL_SHIFT: "full", ShiftCommand.OPEN: "open", ShiftCommand.CLOSE: "close"}


@dataclass(frozen=True)
class ShiftRequest:
    """A request served at the first control sample at or after ``t``."""

    t: float
    command: ShiftCommand
    T: float
    request_id: int = 1


@dataclass
class Trace:
    """Recorded signals, one row per record instant."""

    t: np.ndarray
    x: np.ndarray
    x_ref: np.ndarray
    v: np.ndarray
    p1: np.ndarray
    p2: np.ndarray
    p2_ref: np.ndarray
    xv: np.ndarray
    i: np.ndarray
    i_demand: np.ndarray
    saturated: np.ndarray  #: per record instant, whether the last control sample saturated
    control_t: np.ndarray  #: control sample instants
    control_saturated: np.ndarray


@dataclass
class OfflineResult:
    trace: Trace
    shifts: list[ShiftIndexes] = field(default_factory=list)
    saturated_fraction: list[float] = field(default_factory=list)
    peaks: dict[str, float] = field(default_factory=dict)


def integer_ratio(a: float, b: float, what: str) -> int:
    n = round(a / b)
    if n < 1 or abs(n * b - a) > 1e-9 * a:
        raise ValueError(f"{what}: {a!r} s is not an integer multiple of {b!r} s")
    return n


class _SensorQuantiser:
    """The SENSOR_FRAME's own encoding, applied to offline sensor values."""

    def __init__(self):
        self.mc = Codec()["SENSOR_FRAME"]

    def __call__(self, x: float, p2: float, ps: float, i: float) -> tuple[float, float, float]:
        d = self.mc.decode(self.mc.encode({"SensorCrc": 0, "SensorCounter": 0, "ClutchPosition": x,
                                           "ChamberPressure": p2, "SupplyPressure": ps, "ValveCurrent": i}))
        return d["ClutchPosition"], d["ChamberPressure"], d["SupplyPressure"]


def run_closed_loop(config: PlantConfig, Ts: float, requests: list[ShiftRequest], t_end: float, *,
                    design: DesignModel | None = None, gains: Gains | None = None,
                    computation_delay: bool = False, quantise_sensors: bool = False,
                    record_period_s: float = RECORD_PERIOD_S, controller: str = "paper", tuning=None,
                    controller_params: dict | None = None, sensors: SensorConfig | None = None) -> OfflineResult:
    """Simulate the loop until ``t_end`` and compute the indexes of every full/open/close request.

    ``controller``, ``tuning`` and ``controller_params`` select the ECU's law and its own
    parameters (`ClutchEcu`); ``sensors`` are the plant's sensor models (noise, lag,
    quantisation; default ideal).
    """
    design = design or DesignModel.from_plant_config(config)
    plant = Plant(config, sensors)
    ecu = ClutchEcu(design, Ts, gains=gains, computation_delay=computation_delay, controller=controller,
                    tuning=tuning, controller_params=controller_params)
    grid = math.gcd(round(Ts * 1e9), round(record_period_s * 1e9)) * 1e-9
    config.check_frame_period(grid)
    per_control, per_record = integer_ratio(Ts, grid, "Ts"), integer_ratio(record_period_s, grid, "record period")
    n_grid = int(math.floor(t_end / grid + 1e-9))
    quantise = _SensorQuantiser() if quantise_sensors else None
    rec = _Recorder(n_grid // per_record + 1)
    pending = sorted(requests, key=lambda r: r.t)
    starts: list[tuple[ShiftRequest, float]] = []
    sample, i_cmd, driver_on = None, ecu.i_out, True
    ctl_t, ctl_sat = [], []
    for k in range(n_grid + 1):
        t = k * grid
        if k:
            sample = plant.advance(i_cmd, grid, driver_on)
        if k % per_control == 0:
            while pending and pending[0].t <= t + 1e-12:
                req = pending.pop(0)
                ecu.request(req.command, req.T, req.request_id)
                starts.append((req, t))
            s = (sample or plant.sample()).sensors
            x_m, p2_m, ps_m = quantise(s.x, s.p2, s.ps, s.i) if quantise else (s.x, s.p2, s.ps)
            i_cmd, driver_on = ecu.sample(t, x_m, p2_m, ps_m), ecu.driver_enable
            ctl_t.append(t)
            ctl_sat.append(ecu.saturated)
        if k % per_record == 0:
            truth = (sample or plant.sample()).truth
            rec.add(t, truth, ecu, i_cmd)
    trace = rec.finish(np.array(ctl_t), np.array(ctl_sat, dtype=bool))
    return evaluate_shifts(trace, starts)


class _Recorder:
    NAMES = ("t", "x", "x_ref", "v", "p1", "p2", "p2_ref", "xv", "i", "i_demand", "saturated")

    def __init__(self, n: int):
        self.data = np.zeros((len(self.NAMES), n))
        self.n = 0

    def add(self, t: float, truth, ecu: ClutchEcu, i_cmd: float) -> None:
        self.data[:, self.n] = (t, truth.x, ecu.reference_at(t), truth.v, truth.p1, truth.p2, ecu.p2_ref,
                                truth.xv, truth.i, i_cmd, float(ecu.saturated))
        self.n += 1

    def finish(self, control_t: np.ndarray, control_saturated: np.ndarray) -> Trace:
        cols = {name: self.data[j, : self.n].copy() for j, name in enumerate(self.NAMES)}
        cols["saturated"] = cols["saturated"].astype(bool)
        return Trace(**cols, control_t=control_t, control_saturated=control_saturated)


def evaluate_shifts(trace: Trace, starts: list[tuple[ShiftRequest, float]]) -> OfflineResult:
    result = OfflineResult(trace)
    for req, t_start in starts:
        kind = _KIND.get(req.command)
        if kind is None:
            continue
        idx = shift_indexes(trace.t, trace.x, trace.x_ref, kind=kind, T=req.T, t0=t_start)
        result.shifts.append(idx)
        window = (trace.control_t >= t_start) & (trace.control_t <= t_start + req.T)
        result.saturated_fraction.append(float(np.mean(trace.control_saturated[window])) if window.any() else 0.0)
    result.peaks = {"p1": float(trace.p1.max()), "p2": float(trace.p2.max()), "i": float(trace.i.max())}
    return result


def benchmark_shift(config: PlantConfig, Ts: float, T: float, **kwargs) -> OfflineResult:
    """docs/model.md 8.1's benchmark: one full shift of time T from t0 = 0.05 s, until t0 + T + 0.15 s."""
    request = ShiftRequest(BENCHMARK_T0, ShiftCommand.FULL_SHIFT, T)
    return run_closed_loop(config, Ts, [request], BENCHMARK_T0 + T + BENCHMARK_TAIL, **kwargs)
