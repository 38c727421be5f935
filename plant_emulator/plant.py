"""The plant emulator: configuration + compiled kernel + sensors behind one small API.

``Plant.advance`` is what the CAN node calls once per frame period. It holds the
current demand (ZOH), runs the compiled fixed-step kernel and returns a
``PlantSample`` with the measured and the true signals.

Faults (docs/faults.md) are switched on with ``Plant.inject(FaultSpec(...))`` and off with
``Plant.clear``; they act from the plant's current instant on, where they physically happen:
sensor faults in the sensor model, the others in the kernel's fault block or its tables.
"""

from __future__ import annotations

import enum
from typing import Callable, NamedTuple

import numpy as np

from plant_emulator import kernel as K
from plant_emulator.config import PlantConfig
from plant_emulator.faults import ActiveFault, Channel, FaultKind, FaultSpec, as_enum, check_against
from plant_emulator.pipeline import discretise
from plant_emulator.sensors import Measured, SensorBank, SensorConfig, SensorFaults


class Mode(enum.IntEnum):
    """Hysteresis mode of the piston (docs/model.md 2.7)."""

    SLIP_BACKWARD = -1
    STICK = 0  #: also used while resting on an end stop
    SLIP_FORWARD = 1


class Truth(NamedTuple):
    """True plant signals at the sample instant (SI units)."""

    x: float
    v: float
    p1: float
    p2: float
    xv: float
    vv: float
    q1: float
    q2: float
    i: float
    mode: Mode


class PlantSample(NamedTuple):
    """What ``Plant.advance`` returns."""

    t: float
    sensors: Measured
    truth: Truth


class SimResult(NamedTuple):
    """Arrays returned by ``Plant.simulate``, one row per frame (t = 0 included)."""

    t: np.ndarray
    i_demand: np.ndarray
    truth: np.ndarray      #: shape (n, 10), columns as ``Truth`` (mode as float)
    sensors: np.ndarray    #: shape (n, 4), columns x, p2, ps, i

    def col(self, name: str) -> np.ndarray:
        """A truth column by name ("x", "p1", ...)."""
        return self.truth[:, Truth._fields.index(name)]


_MODES = {-1.0: Mode.SLIP_BACKWARD, 0.0: Mode.STICK, 1.0: Mode.SLIP_FORWARD}
_R0 = K.N_OUT  #: where the readings start in Plant.values
#: where each reading and each truth signal sits in ``Plant.values`` (by Measured's and Truth's field names)
READING_INDEX = {"x": _R0, "p2": _R0 + 1, "ps": _R0 + 2, "i": _R0 + 3}
TRUTH_INDEX = {"x": 0, "v": 1, "p1": 2, "p2": 3, "xv": 4, "vv": 5, "q1": 6, "q2": 7, "i": 8}
_I_LIMIT = 1e6  # [A]; anything beyond is a caller bug, not a current demand
_tuple_new = tuple.__new__  # builds the NamedTuples without their Python-level __new__
#: fault-block entries whose being non-zero means the kernel's fault branches must run
_KERNEL_SWITCHES = (K.P_F_PS_RAMP, K.P_F_COIL_OPEN, K.P_F_ILIM, K.P_F_JAM, K.P_F_LEAK, K.P_F_BLOCK)
#: LINE_BLOCKED: the largest per-step gain h*beta/Vb*|dq2/dpL| the trapped volume may have
_BLOCKED_STEP_GAIN = 0.5


class Plant:
    """Full-order hydraulic clutch plant (docs/model.md section 2) on a fixed step h.

    Args:
        config: plant parameters.
        sensors: sensor models; None means ideal sensors (measured == truth).

    The plant starts at the rest equilibrium of docs/model.md 2.8 with the current
    demand ``config.i_rest`` (dead-zone centre). To emulate a disabled coil driver
    call ``advance(..., driver_on=False)`` (V = 0, the coil current decays with L/r);
    a zero demand with the driver on actively drives the current to 0 with up to -Vmax.
    """

    def __init__(self, config: PlantConfig, sensors: SensorConfig | None = None):
        self.config = config
        self._packed = K.pack(config)
        self._p, self._lin, self._tab = self._packed.p, self._packed.lin, self._packed.tab
        self._h = config.h
        self._ps = config.ps
        self._state = np.zeros(self._packed.n_state)
        #: the truth (Truth's order, the mode as its float code) then the readings (x, p2, ps, i) of the last
        #: sample, in one array: what the CAN node's compiled encoders read (READING_INDEX, TRUTH_INDEX)
        self.values = np.zeros(K.N_OUT + 4)
        self._out = self.values[:K.N_OUT]  # a view: the kernel writes the truth in place
        self._acc = np.zeros(K.N_ACC)
        self._sensors = SensorBank(sensors)
        self._last_duration = -1.0
        self._last_steps = 0
        self._p_nominal = self._p.copy()
        self._faults: dict[tuple, ActiveFault] = {}
        self._noise_rngs: dict[int, np.random.Generator] = {}
        self._ps_ramp = False
        self._missing: frozenset[Channel] = frozenset()
        self._reading: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self._reading_steps = -1
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Return to the rest equilibrium at t = 0 with no fault, and clear the volume integrals."""
        self._p[:] = self._p_nominal
        self._lin = self._packed.lin
        self._faults.clear()
        self._noise_rngs.clear()
        self._ps_ramp = False
        self._missing = frozenset()
        self._reading_steps = -1
        self._ps = self.config.ps
        self._state[:] = K.rest_state(self.config, self._packed.n_state)
        self._steps = 0
        self._acc[:] = 0.0
        self._sync_out()
        self._sensors.reset(self._truth_for_sensors())

    @property
    def t(self) -> float:
        """Simulated time [s] (integer number of steps times h)."""
        return self._steps * self._h

    @property
    def state(self) -> np.ndarray:
        """A read-only view of the kernel state vector (layout in ``kernel``)."""
        view = self._state.view()
        view.flags.writeable = False
        return view

    @property
    def volume_integrals(self) -> tuple[float, float, float]:
        """(int q1 dt, int q2 dt, int A*v dt) since the last reset [m^3]."""
        return float(self._acc[0]), float(self._acc[1]), float(self._acc[2])

    @property
    def i_rest(self) -> float:
        """Current demand that holds the rest equilibrium [A]."""
        return self.config.i_rest

    def truth(self) -> Truth:
        """True signals now."""
        o = self._out
        return Truth(o[0], o[1], o[2], o[3], o[4], o[5], o[6], o[7], o[8], _MODES[o[9]])

    def sample(self) -> PlantSample:
        """The sample now, without advancing (ideal sensors: the sensor models act in ``advance``)."""
        truth = self.truth()
        return PlantSample(self.t, Measured(truth.x, truth.p2, self._ps, truth.i), truth)

    @property
    def supply_pressure(self) -> float:
        """Supply pressure in use now [Pa] (``config.ps`` unless changed by a fault)."""
        return self._ps

    def set_supply_pressure(self, ps: float) -> None:
        """Change the supply pressure from now on; ``config.ps`` stays nominal.

        The same as ``inject(FaultSpec(FaultKind.SUPPLY_STEP, magnitude=ps))``; setting
        ``config.ps`` clears the supply fault (step or ramp) instead.

        Raises:
            ValueError: if ps is not finite or not above the tank pressure p0.
        """
        ps = float(ps)
        if not (ps == ps and ps != float("inf") and ps > self.config.p0):
            raise ValueError(f"ps: expected a finite pressure > p0 = {self.config.p0!r} Pa, got {ps!r}")
        if ps == self.config.ps:
            self.clear(FaultKind.SUPPLY_STEP)
            self.clear(FaultKind.SUPPLY_RAMP)
        else:
            self.inject(FaultSpec(FaultKind.SUPPLY_STEP, magnitude=ps))

    # ------------------------------------------------------------------ faults
    @property
    def active_faults(self) -> tuple[ActiveFault, ...]:
        """The faults that are on, in the order they were injected."""
        return tuple(self._faults.values())

    @property
    def frames_missing(self) -> frozenset[Channel]:
        """Channels whose frame must not be sent now (SENSOR_FRAME_MISSING faults).

        On the DBC of today all four channels share SENSOR_FRAME, so the node leaves the frame
        out when this is not empty.
        """
        return self._missing

    @property
    def blocked_line_pressure(self) -> float | None:
        """Pressure trapped at a blocked line's end [Pa] (LINE_BLOCKED), None if the line is open."""
        return float(self._p[K.P_F_PL]) if self._p[K.P_F_BLOCK] else None

    @property
    def leak_volume(self) -> float:
        """Oil lost through a chamber leak since the last reset, int q_leak dt [m^3]."""
        return float(self._acc[K.A_QL])

    def check(self, spec: FaultSpec) -> None:
        """Raise the ValueError :meth:`inject` would raise for ``spec`` now; change nothing."""
        if not isinstance(spec, FaultSpec):
            raise ValueError(f"spec: expected a FaultSpec, got {spec!r}")
        check_against(spec, self.config, ps_now=self._ps, min_trapped_volume=self._min_trapped_volume())

    def inject(self, spec: FaultSpec) -> ActiveFault:
        """Switch a fault on from now on; it replaces an active fault of the same ``spec.slot``.

        Args:
            spec: the fault (kinds, fields and units: ``faults.PARAMETERS``, docs/faults.md).

        Returns:
            The active fault (its start time, and the value it holds for the *_STUCK_LAST/HERE kinds).

        Raises:
            ValueError: a magnitude out of the range this plant admits (the message names the field).
        """
        if not isinstance(spec, FaultSpec):
            raise ValueError(f"spec: expected a FaultSpec, got {spec!r}")
        check_against(spec, self.config, ps_now=self._ps, min_trapped_volume=self._min_trapped_volume())
        self._note_reading()
        old = self._faults.pop(spec.slot, None)
        if old is not None:
            self._switch(old, on=False, replaced=True)
        fault = ActiveFault(spec, self.t, self._held(spec))
        self._faults[spec.slot] = fault
        if spec.kind is FaultKind.SENSOR_NOISE:
            c = int(spec.channel)
            self._noise_rngs[c] = np.random.default_rng([spec.seed, c])
        self._switch(fault, on=True, replaced=old is not None and old.spec.kind is spec.kind)
        return fault

    def clear(self, kind: FaultKind | int | str | None = None,
              channel: Channel | int | str | None = None) -> tuple[ActiveFault, ...]:
        """Switch faults off from now on: all, those of one kind, and/or those on one channel.

        Clearing a fault that is not active does nothing (the returned tuple says what was cleared).

        Returns:
            The faults that were cleared.

        Raises:
            ValueError: an unknown kind or channel.
        """
        kind = None if kind is None else as_enum(FaultKind, kind, "kind")
        channel = None if channel is None else as_enum(Channel, channel, "channel")
        gone = [f for f in self._faults.values()
                if (kind is None or f.spec.kind is kind) and (channel is None or f.spec.channel is channel)]
        self._note_reading()
        for fault in reversed(gone):
            del self._faults[fault.spec.slot]
            self._switch(fault, on=False, replaced=False)
        return tuple(gone)

    def _note_reading(self) -> None:
        """Keep what the sensors read at the last sample, before a fault changes ps or p2."""
        if self._reading_steps != self._steps:
            self._reading = self._sensors.last(self._truth_for_sensors())
            self._reading_steps = self._steps

    def _held(self, spec: FaultSpec) -> float | None:
        if spec.kind is FaultKind.SENSOR_STUCK_LAST:
            return self._reading[spec.channel]
        if spec.kind is FaultKind.SPOOL_STUCK_HERE:
            return float(self._state[K.S_XV])
        return None

    def _min_trapped_volume(self) -> float:
        """Smallest LINE_BLOCKED volume for which the explicit trapped-volume update is stable."""
        dq2_dpl = abs(float(np.sum(self._lin[:, K.L_SIG] * self._lin[:, K.L_GEP])))
        return self._h * self.config.beta * dq2_dpl / _BLOCKED_STEP_GAIN

    def _switch(self, fault: ActiveFault, on: bool, replaced: bool) -> None:
        """Apply (on) or undo (off) one fault's effect; ``replaced``: a fault of the same slot follows."""
        spec, p, nom = fault.spec, self._p, self._p_nominal
        kind = spec.kind
        if kind.is_sensor:
            self._sync_sensor_faults()
            return
        if kind in (FaultKind.SUPPLY_STEP, FaultKind.SUPPLY_RAMP):
            self._switch_supply(spec, on, replaced)
        elif kind is FaultKind.AIR_IN_LINE:
            if on:
                line = discretise(self.config.with_(beta_e=spec.magnitude), self._h)
                self._lin, p[K.P_REFF] = K.line_table(line), line.R_eff
            else:
                self._lin, p[K.P_REFF] = self._packed.lin, nom[K.P_REFF]
        elif kind is FaultKind.CHAMBER_LEAK:
            p[K.P_F_LEAK] = nom[K.P_CDK] * spec.magnitude if on else 0.0
        elif kind in (FaultKind.SPOOL_STUCK, FaultKind.SPOOL_STUCK_HERE):
            p[K.P_F_JAM] = 1.0 if on else 0.0
            p[K.P_F_XV_JAM] = (spec.magnitude if fault.held is None else fault.held) if on else 0.0
        elif kind is FaultKind.COIL_OPEN:
            p[K.P_F_COIL_OPEN] = 1.0 if on else 0.0
        elif kind is FaultKind.COIL_SHORT:
            p[K.P_F_ILIM] = spec.magnitude if on else 0.0
        elif kind is FaultKind.COIL_TURN_SHORT:
            keep = 1.0 - spec.magnitude  # fraction of turns still in the circuit
            for i, scale in ((K.P_R, keep), (K.P_L, keep * keep), (K.P_KF, keep)):
                p[i] = nom[i] * scale if on else nom[i]
        elif kind is FaultKind.LINE_BLOCKED:
            self._switch_blockage(spec, on, replaced)
        p[K.P_F_ON] = 1.0 if any(p[i] != 0.0 for i in _KERNEL_SWITCHES) else 0.0

    def _switch_supply(self, spec: FaultSpec, on: bool, replaced: bool) -> None:
        p = self._p
        if spec.kind is FaultKind.SUPPLY_RAMP:  # the kernel moves p[P_PS] from ps now
            p[K.P_F_PS_RAMP] = 1.0 if on else 0.0
            p[K.P_F_PS_START] = self._ps if on else 0.0
            p[K.P_F_PS_RATE] = spec.rate if on else 0.0
            p[K.P_F_PS_FLOOR] = spec.magnitude if on else 0.0
            p[K.P_F_PS_K] = 0.0
            self._ps_ramp = on
            if on:
                return
        if on or not replaced:  # a replaced supply fault leaves ps to its successor
            self._ps = spec.magnitude if on else self.config.ps
            p[K.P_PS] = self._ps

    def _switch_blockage(self, spec: FaultSpec, on: bool, replaced: bool) -> None:
        p, st = self._p, self._state
        if on:
            if not replaced:  # the trapped volume starts at the chamber's pressure
                p[K.P_F_PL] = st[K.S_P2]
            p[K.P_F_BLOCK], p[K.P_F_VB] = 1.0, spec.magnitude
            return
        if not replaced:  # the trapped oil joins the chamber: V_b*pL + V_ch*p2 is conserved
            vb, vch = p[K.P_F_VB], self.config.V0 + self.config.A * st[K.S_X]
            st[K.S_P2] = (vb * p[K.P_F_PL] + vch * st[K.S_P2]) / (vb + vch)
            self._out[K.O_P2] = st[K.S_P2]
            p[K.P_F_PL] = 0.0
        p[K.P_F_BLOCK], p[K.P_F_VB] = 0.0, 0.0

    def _sync_sensor_faults(self) -> None:
        active = [f for f in self._faults.values() if f.spec.kind.is_sensor]
        live = {int(f.spec.channel) for f in active if f.spec.kind is FaultKind.SENSOR_NOISE}
        for c in set(self._noise_rngs) - live:
            del self._noise_rngs[c]
        self._sensors.set_faults(SensorFaults(active, self._noise_rngs))
        self._missing = frozenset(f.spec.channel for f in active if f.spec.kind is FaultKind.SENSOR_FRAME_MISSING)

    # ------------------------------------------------------------------ stepping
    def steps_for(self, duration_s: float) -> int:
        """Number of h steps in ``duration_s``; ValueError if not an integer multiple of h."""
        if duration_s == self._last_duration:
            return self._last_steps
        n = self.config.check_frame_period(duration_s)
        self._last_duration, self._last_steps = duration_s, n
        return n

    def advance(self, i_demand: float, duration_s: float, driver_on: bool = True) -> PlantSample:
        """Advance by ``duration_s`` holding the current demand ``i_demand`` [A].

        Args:
            i_demand: coil current demand, held over the interval (ZOH).
            duration_s: interval length, an integer multiple of h.
            driver_on: False emulates a disabled driver (V = 0).

        Returns:
            The sample at the end of the interval.

        Raises:
            ValueError: duration not a multiple of h, or a non-finite demand.
        """
        o, meas = self.advance_values(i_demand, duration_s, driver_on)
        o[9] = _MODES[o[9]]
        return _tuple_new(PlantSample, (self._steps * self._h, _tuple_new(Measured, meas), _tuple_new(Truth, o)))

    def advance_values(self, i_demand: float, duration_s: float, driver_on: bool = True) -> tuple[list, tuple]:
        """:meth:`advance` without the sample's tuples (the CAN node's per-cycle path): the truth as a
        list in ``Truth``'s order (the mode as its float code) and the readings (x, p2, ps, i)."""
        n = self._last_steps if duration_s == self._last_duration else self.steps_for(duration_s)
        if not -_I_LIMIT < i_demand < _I_LIMIT:  # also rejects NaN
            raise ValueError(f"i_demand: expected a finite current, got {i_demand!r}")
        K.advance_kernel(self._state, float(i_demand), n, driver_on, self._p, self._lin,
                         self._tab, self._out, self._acc)
        self._steps += n
        if self._ps_ramp:
            self._ps = float(self._p[K.P_PS])
        o = self._out.tolist()
        if self._sensors.passthrough:
            meas = (o[0], o[3], self._ps, o[8])
        else:
            meas = self._sensors.measure((o[0], o[3], self._ps, o[8]), duration_s, self._steps * self._h)
        v = self.values
        v[_R0], v[_R0 + 1], v[_R0 + 2], v[_R0 + 3] = meas
        return o, meas

    def sample_of(self, o: list, meas: tuple) -> PlantSample:
        """The sample of what :meth:`advance_values` returned (at the plant's time now)."""
        truth = list(o)
        truth[9] = _MODES[truth[9]]
        return _tuple_new(PlantSample, (self._steps * self._h, _tuple_new(Measured, tuple(meas)),
                                        _tuple_new(Truth, truth)))

    def simulate(self, i_demand_of_t: Callable[[float], float], t_end: float,
                 frame_period: float) -> SimResult:
        """Run from the current state to ``t_end`` with the demand sampled every frame.

        ``i_demand_of_t(t)`` is sampled at the start of each frame and held.
        Returns arrays including the initial sample.
        """
        n_frames = int(round((t_end - self.t) / frame_period))
        if n_frames < 1:
            raise ValueError(f"t_end: expected > t + frame_period, got {t_end!r}")
        t = np.empty(n_frames + 1)
        dem = np.empty(n_frames + 1)
        truth = np.empty((n_frames + 1, K.N_OUT))
        meas = np.empty((n_frames + 1, 4))
        t[0] = self.t
        truth[0] = self._out
        meas[0] = (self._out[0], self._out[3], self._ps, self._out[8])
        for j in range(n_frames):
            dem[j] = i_demand_of_t(self.t)
            s = self.advance(dem[j], frame_period)
            t[j + 1] = s.t
            truth[j + 1] = self._out
            meas[j + 1] = s.sensors
        dem[-1] = dem[-2]
        return SimResult(t, dem, truth, meas)

    # ------------------------------------------------------------------ helpers
    def _sync_out(self) -> None:
        K.truth_of_state(self._state, self._out)

    def _truth_for_sensors(self) -> tuple[float, float, float, float]:
        o = self._out
        return float(o[0]), float(o[3]), self._ps, float(o[8])
