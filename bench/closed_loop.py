"""The closed loop as one compiled call: a whole gear shift with no Python per step.

:func:`batch_benchmark_shift` runs docs/model.md 8.1's benchmark shift like
:func:`bench.offline.benchmark_shift` (the per-sample reference, which calls ``Plant.advance``
and ``ClutchEcu.sample``), with the same two compiled functions those call and in the order of
the lockstep phase schedule (:data:`LOOP_SCHEDULE`, from the nodes' own ``PHASE``, the schedule
the lockstep driver runs): on the plant's grid the plant advances to t_k
(``plant_emulator.kernel.advance_kernel``, SENSE), then the ECU samples at t_k
(``soft_ecu.control_kernel.control_step``, ACT) and its command is held (ZOH); the signals are
recorded at the 8.2 instants (0.1 ms) into preallocated arrays and the 8.2 indexes are computed
from them by the same code as the reference.

The plant's sensor models (``sensors``: lag, gaussian noise, quantisation) run at every grid
period with the per-sample loop's noise stream (``plant_emulator.sensors.measure_compiled``).

What the bus does can be included (:class:`BusOptions`):

* ``quantise``: the DBC's scaling of every signal the ECU reads (SENSOR_FRAME) and sends
  (VALVE_COMMAND.CurrentDemand), taken from the catalogue; a value outside its signal's range
  fails the run as the codec would.
* ``bitrate``: the transport delay of the sensor and command frames. The plant releases
  SENSOR_FRAME at t_k; the ECU computes when it has received it (plus ``ecu_compute_s``) and
  releases VALVE_COMMAND; the plant applies the command from its first step at or after the
  instant it has received it. Both frames queue behind the other periodic frames of the DBC,
  all released in phase at their periods (``hil_common.bus_timing``: worst-case stuffing,
  non-preemptive arbitration by identifier).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np
from numba import njit

from bench.offline import (BENCHMARK_T0, BENCHMARK_TAIL, RECORD_PERIOD_S, OfflineResult, ShiftRequest, Trace,
                           evaluate_shifts, integer_ratio)
from hil_common.bus_timing import reaction_latencies
from hil_common.busload import periodic_frames, periods_for_sampling
from hil_common.contract import load_database
from hil_common.phases import PhaseSchedule
from plant_emulator import kernel as PK
from plant_emulator.config import PlantConfig
from plant_emulator.node import PlantNode
from plant_emulator.sensors import M_FLAGS, SensorConfig, compiled_models, measure_compiled, noise_draws
from soft_ecu import control_layout as CL
from soft_ecu.control_kernel import ControlOptions, control_step, get_law, pack
from soft_ecu.design_model import DesignModel
from soft_ecu.ecu_logic import ShiftCommand, shift_trajectory
from soft_ecu.gains import Gains
from soft_ecu.node import EcuNode

#: the signals the ECU reads and sends, in the kernel's quantisation rows
QUANTISED_SIGNALS = (("SENSOR_FRAME", "ClutchPosition"), ("SENSOR_FRAME", "ChamberPressure"),
                     ("SENSOR_FRAME", "SupplyPressure"), ("SENSOR_FRAME", "ValveCurrent"),
                     ("VALVE_COMMAND", "CurrentDemand"))
Q_X, Q_P2, Q_PS, Q_I, Q_CMD = range(5)
# recorded columns (the Trace fields after t and x_ref, which do not depend on the plant)
REC_X, REC_V, REC_P1, REC_P2, REC_P2_REF, REC_XV, REC_I, REC_I_DEMAND, REC_SAT = range(9)
N_REC = 9
# status codes of the kernel
OK, OUT_OF_RANGE, NOT_FINITE = 0, 1, 2

#: the lockstep order of the loop's two nodes; the kernel below runs the plant's step, then the
#: controller's, within one grid instant, which is this order (checked here, once, at import)
LOOP_SCHEDULE = PhaseSchedule.of_nodes([PlantNode, EcuNode])
LOOP_SCHEDULE.require_before(PlantNode.NAME, EcuNode.NAME)


class LoopFailure(ValueError):
    """The closed loop could not run to the end (a reason a sweep point fails)."""


@dataclass(frozen=True)
class BusOptions:
    """What the bus adds to the loop (nothing by default: the ideal sampled-data loop).

    Attributes:
        quantise: the DBC's scaling of SENSOR_FRAME and VALVE_COMMAND.CurrentDemand.
        bitrate: nominal bitrate [bit/s] for the transport delay; None: no delay.
        data_bitrate: CAN FD data-phase bitrate [bit/s] (with ``fd``; None: no bit rate switch).
        fd: every frame as CAN FD.
        ecu_compute_s: the ECU's reaction time from receiving SENSOR_FRAME to releasing the command.
        periods: periods [s] of the other periodic messages, by name (default: the DBC's).
    """

    quantise: bool = False
    bitrate: float | None = None
    data_bitrate: float | None = None
    fd: bool = False
    ecu_compute_s: float = 0.0
    periods: Mapping[str, float] = field(default_factory=dict)


def dbc_scalings() -> np.ndarray:
    """(scale, offset, minimum, maximum) of each of ``QUANTISED_SIGNALS``, from the catalogue."""
    db = load_database()
    rows = []
    for message, signal in QUANTISED_SIGNALS:
        s = db.get_message_by_name(message).get_signal_by_name(signal)
        rows.append((s.scale, s.offset, s.minimum, s.maximum))
    return np.array(rows, dtype=np.float64)


@functools.lru_cache(maxsize=64)
def _plant_arrays(config: PlantConfig) -> PK.Packed:
    return PK.pack(config)


@functools.lru_cache(maxsize=32)
def _trajectory(T: float):
    return shift_trajectory(ShiftCommand.FULL_SHIFT, T, 0.0)


@dataclass
class Schedule:
    """The ECU's reference over a run, decided before it starts (it does not depend on the plant).

    ``rows`` stacks the hold before the shift (x* = 0), the shift's reference and the hold after
    it (x* = its final value); control sample c reads rows[ctl_k[c]] with look-ahead up to
    ctl_end[c] (the end of its own block), exactly as ``ClutchEcu`` hands them to the law.
    """

    rows: np.ndarray
    ctl_k: np.ndarray
    ctl_end: np.ndarray
    t_start: float
    x_ref_rec: np.ndarray


def benchmark_schedule(T: float, t_request: float, grid: float, n_grid: int, per_control: int,
                       per_record: int) -> Schedule:
    """The schedule of one full shift requested at ``t_request`` (``ClutchEcu``'s serve/finish rules)."""
    traj = _trajectory(T)
    n = traj.xvaj.shape[0]
    rows = np.zeros((n + 2, 4))
    rows[1:n + 1] = traj.xvaj
    hold_after = float(traj.r[-1])
    rows[n + 1, 0] = hold_after
    k_ctl = np.arange(n_grid // per_control + 1) * per_control
    t_ctl = k_ctl * grid
    served = t_ctl >= t_request - 1e-12
    if not served.any():
        raise LoopFailure(f"the run ends before the request at {t_request!r} s is served")
    c0 = int(np.argmax(served))
    t_start = float(t_ctl[c0])
    elapsed = t_ctl - t_start
    idx = np.clip(np.floor(elapsed / traj.Tr + 1e-6).astype(np.int64), 0, n - 1)
    after = np.flatnonzero((elapsed >= traj.t[-1]) & served)
    c_fin = int(after[0]) if after.size else len(t_ctl)  # the sample that finishes the shift
    ctl_k = np.where(np.arange(len(t_ctl)) < c0, 0, 1 + idx)
    ctl_end = np.full(len(t_ctl), n + 1)
    ctl_k[:c0], ctl_end[:c0] = 0, 1
    ctl_k[c_fin + 1:], ctl_end[c_fin + 1:] = n + 1, n + 2
    k_rec = np.arange(n_grid // per_record + 1) * per_record
    t_rec = k_rec * grid
    rec_idx = np.clip(np.floor((t_rec - t_start) / traj.Tr + 1e-6).astype(np.int64), 0, n - 1)
    x_ref_rec = np.where(k_rec < c0 * per_control, 0.0, traj.xvaj[rec_idx, 0])
    x_ref_rec = np.where(k_rec >= c_fin * per_control, hold_after, x_ref_rec)
    return Schedule(rows, ctl_k.astype(np.int64), ctl_end.astype(np.int64), t_start, x_ref_rec)


def command_delay_steps(Ts: float, n_ctl: int, h: float, bus: BusOptions) -> np.ndarray:
    """Steps of h from each control instant until the plant has its command (0: no delay).

    Raises:
        LoopFailure: the bus cannot carry the traffic at this bitrate (overload).
    """
    if bus.bitrate is None:
        return np.zeros(0, dtype=np.int64)
    return _delay_steps(Ts, n_ctl, h, float(bus.bitrate), bus.data_bitrate, bool(bus.fd), float(bus.ecu_compute_s),
                        tuple(sorted(bus.periods.items())))


@functools.lru_cache(maxsize=32)
def _delay_steps(Ts, n_ctl, h, bitrate, data_bitrate, fd, compute_s, periods):
    frames = periodic_frames({**periods_for_sampling(Ts), **dict(periods)}, bitrate, data_bitrate=data_bitrate, fd=fd)
    command = next(f for f in frames if f.name == "VALVE_COMMAND")
    others = [f for f in frames if f.name != "VALVE_COMMAND"]
    try:
        latency = reaction_latencies(others, "SENSOR_FRAME", command, (n_ctl - 1) * Ts, compute_s)
    except ValueError as exc:
        raise LoopFailure(f"{exc} at {bitrate / 1e6:g} Mbit/s with Ts = {Ts * 1e3:g} ms") from None
    steps = np.ceil(np.asarray(latency) / h - 1e-9).astype(np.int64)
    return np.maximum(steps, 1)


@njit(cache=True, inline="always")
def _quantise(v, q, j):
    return round((v - q[j, 1]) / q[j, 0]) * q[j, 0] + q[j, 1]


@njit(cache=True, inline="always")
def _in_range(v, q, j):
    return q[j, 2] <= v <= q[j, 3]


@njit(cache=True)
def _closed_loop(st, pp, lin, tab, acc, pout, cp, ctab, cst, cout, rows, ctl_k, ctl_end,
                 n_grid, steps_grid, per_control, per_record, quantise, q, delay, sensing, models, noise, lag,
                 rec, ctl_sat, status):
    """Run the loop over n_grid plant grid periods; status receives (code, detail)."""
    n_ctl = ctl_k.shape[0]
    truth4 = np.empty(4)
    meas = np.empty(4)
    fifo_step = np.empty(n_ctl, dtype=np.int64)
    fifo_val = np.empty(n_ctl)
    head = 0
    tail = 0
    has_delay = delay.shape[0] > 0
    i_cmd = cout[CL.O_I_OUT]
    now = 0
    for k in range(n_grid + 1):
        if k:
            target = k * steps_grid
            while head < tail and fifo_step[head] < target:
                s = fifo_step[head]
                if s > now:
                    PK.advance_kernel(st, i_cmd, s - now, True, pp, lin, tab, pout, acc)
                    now = s
                i_cmd = fifo_val[head]
                head += 1
            PK.advance_kernel(st, i_cmd, target - now, True, pp, lin, tab, pout, acc)
            now = target
            if not (math.isfinite(pout[PK.O_X]) and math.isfinite(pout[PK.O_P2])):
                status[0] = NOT_FINITE
                status[1] = k
                return
            if sensing:  # the plant's sensors measure at the end of every grid period (Plant.advance)
                truth4[0], truth4[1], truth4[2], truth4[3] = pout[PK.O_X], pout[PK.O_P2], pp[PK.P_PS], pout[PK.O_I]
                measure_compiled(truth4, models, noise[k - 1], lag, meas)
        if k % per_control == 0:
            c = k // per_control
            if sensing and k:
                x_m, p2_m, ps_m, i_m = meas[0], meas[1], meas[2], meas[3]
            else:  # before the first period: the true values (Plant.sample)
                x_m, p2_m, ps_m, i_m = pout[PK.O_X], pout[PK.O_P2], pp[PK.P_PS], pout[PK.O_I]
            if quantise:
                for j, v in ((Q_X, x_m), (Q_P2, p2_m), (Q_PS, ps_m), (Q_I, i_m)):
                    if not _in_range(v, q, j):
                        status[0] = OUT_OF_RANGE
                        status[1] = j
                        status[2] = v
                        return
                x_m = _quantise(x_m, q, Q_X)
                p2_m = _quantise(p2_m, q, Q_P2)
                ps_m = _quantise(ps_m, q, Q_PS)
            i_new = control_step(rows, ctl_k[c], ctl_end[c], x_m, p2_m, ps_m, cp, ctab, cst, cout)
            if quantise:
                if not _in_range(i_new, q, Q_CMD):
                    status[0] = OUT_OF_RANGE
                    status[1] = Q_CMD
                    status[2] = i_new
                    return
                i_new = _quantise(i_new, q, Q_CMD)
            ctl_sat[c] = cout[CL.O_SAT] != 0.0
            if has_delay:
                fifo_step[tail] = now + delay[c]
                fifo_val[tail] = i_new
                tail += 1
            else:
                i_cmd = i_new
        if k % per_record == 0:
            r = k // per_record
            rec[r, REC_X] = pout[PK.O_X]
            rec[r, REC_V] = pout[PK.O_V]
            rec[r, REC_P1] = pout[PK.O_P1]
            rec[r, REC_P2] = pout[PK.O_P2]
            rec[r, REC_P2_REF] = cout[CL.O_P2_REF]
            rec[r, REC_XV] = pout[PK.O_XV]
            rec[r, REC_I] = pout[PK.O_I]
            rec[r, REC_I_DEMAND] = i_cmd
            rec[r, REC_SAT] = cout[CL.O_SAT]
    status[0] = OK


def batch_closed_loop(config: PlantConfig, Ts: float, T: float, t_end: float, *, t_request: float = BENCHMARK_T0,
                      design: DesignModel | None = None, gains: Gains | None = None, computation_delay: bool = False,
                      controller: str = "paper", controller_params: dict | None = None,
                      bus: BusOptions = BusOptions(), sensors: SensorConfig | None = None,
                      record_period_s: float = RECORD_PERIOD_S) -> OfflineResult:
    """One full shift of time T requested at ``t_request``, simulated until ``t_end`` in one compiled call.

    Args mirror :func:`bench.offline.run_closed_loop`; ``design`` defaults to the ECU designed for
    ``config`` (``DesignModel.from_plant_config``), ``gains`` to the law's rule. ``sensors`` are
    the plant's sensor models (lag, noise, quantisation of ``plant_emulator.sensors``), applied
    at every grid period as ``Plant.advance`` does: with the same seed the per-sample loop
    measures the same values. ``bus.quantise`` then applies the DBC's scaling on top.

    Raises:
        ValueError: a bad argument (the message names it).
        LoopFailure: the run could not complete (a signal out of its DBC range, the bus overloaded,
            a non-finite state).
    """
    design = design or DesignModel.from_plant_config(config)
    law = get_law(controller)
    gains = gains or law.design_gains(design, Ts)
    ctl = pack(design, gains, ControlOptions(Ts, computation_delay, law=controller,
                                             law_params=dict(controller_params or {})))
    grid = math.gcd(round(Ts * 1e9), round(record_period_s * 1e9)) * 1e-9
    steps_grid = config.check_frame_period(grid)
    per_control, per_record = integer_ratio(Ts, grid, "Ts"), integer_ratio(record_period_s, grid, "record period")
    n_grid = int(math.floor(t_end / grid + 1e-9))
    sched = benchmark_schedule(T, t_request, grid, n_grid, per_control, per_record)
    n_ctl, n_rec = len(sched.ctl_k), len(sched.x_ref_rec)
    delay = command_delay_steps(Ts, n_ctl, config.h, bus)
    plant = _plant_arrays(config)
    st = PK.rest_state(config, plant.n_state)
    pout = np.zeros(PK.N_OUT)
    PK.truth_of_state(st, pout)
    rec = np.zeros((n_rec, N_REC))
    ctl_sat = np.zeros(n_ctl, dtype=np.bool_)
    status = np.zeros(3)
    q = dbc_scalings()
    models = compiled_models(sensors, grid)
    sensing = bool(models[M_FLAGS].any())
    noise = noise_draws(sensors, n_grid if sensing else 0)
    lag = np.array([pout[PK.O_X], pout[PK.O_P2], config.ps, pout[PK.O_I]])
    _closed_loop(st, plant.p.copy(), plant.lin, plant.tab, np.zeros(PK.N_ACC), pout, ctl.p, ctl.tab,
                 ctl.new_state(), ctl.new_out(), sched.rows, sched.ctl_k, sched.ctl_end, n_grid, steps_grid,
                 per_control, per_record, bool(bus.quantise), q, delay, sensing, models, noise, lag, rec, ctl_sat,
                 status)
    _raise_for(status, grid)
    k_rec = np.arange(n_rec) * per_record
    trace = Trace(t=k_rec * grid, x=rec[:, REC_X], x_ref=sched.x_ref_rec, v=rec[:, REC_V], p1=rec[:, REC_P1],
                  p2=rec[:, REC_P2], p2_ref=rec[:, REC_P2_REF], xv=rec[:, REC_XV], i=rec[:, REC_I],
                  i_demand=rec[:, REC_I_DEMAND], saturated=rec[:, REC_SAT] != 0.0,
                  control_t=(np.arange(n_ctl) * per_control) * grid, control_saturated=ctl_sat)
    request = ShiftRequest(t_request, ShiftCommand.FULL_SHIFT, T)
    return evaluate_shifts(trace, [(request, sched.t_start)])


def _raise_for(status: np.ndarray, grid: float) -> None:
    code = int(status[0])
    if code == OUT_OF_RANGE:
        message, signal = QUANTISED_SIGNALS[int(status[1])]
        s = load_database().get_message_by_name(message).get_signal_by_name(signal)
        raise LoopFailure(f"{message}.{signal} = {float(status[2])!r} is outside its DBC range "
                          f"[{s.minimum:g}, {s.maximum:g}]")
    if code == NOT_FINITE:
        raise LoopFailure(f"the plant state became non-finite at t = {status[1] * grid:.6f} s (unstable)")


def batch_benchmark_shift(config: PlantConfig, Ts: float, T: float, **kwargs) -> OfflineResult:
    """docs/model.md 8.1's benchmark, as :func:`bench.offline.benchmark_shift`, in one compiled call."""
    return batch_closed_loop(config, Ts, T, BENCHMARK_T0 + T + BENCHMARK_TAIL, **kwargs)
