"""Clutch position controller (docs/model.md 7.2-7.5, per-sample algorithm 7.7): a thin wrapper.

The law itself is the compiled :func:`soft_ecu.control_kernel.control_step`; this class packs the
design model and gains once, keeps the kernel's state and output arrays, and exposes the logged
signals of the last sample by name. The paper's law, per sample:

    1  x_tilde  = x_m - x*
    2  fb = f_bar(x_m), dfb = df_bar/dx(x_m)
    3  p2_ref   = (fb + b v* + m a* - kx x_tilde)/A            (12)
    4  p2_tilde = p2_m - p2_ref
    5  Vc       = V0 + A x_m
    6  xi       = (dfb v* + b a* + m j*)/A
    7  q_ref    = A v* - kp (Vc/beta) p2_tilde + (Vc/beta) xi
    8  p1_est   = p2_m + Rl q_ref
    9  i_ref    = valve inversion (7.4, eq. 9)
    10 output i_ref (ZOH until the next sample); with `computation_delay`,
       the previous sample's i_ref (the first sample outputs the rest current)

The reference (x*, v*, a*, j*) comes from `soft_ecu.reference`, sampled at the controller
instant: `step` takes the four values, `step_at` the generator's whole output and the row of
this sample (a law may read ahead).

``ClutchController(..., law="enhanced")`` runs the enhanced law of issue 14 on the same kernel
(its equations in :mod:`soft_ecu.enhanced`; `soft_ecu.enhanced.EnhancedController` is this class
with an `EnhancedTuning`); its signals are the paper's, xv_ref, then its own.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from soft_ecu import control_layout as L
from soft_ecu.control_kernel import ControlOptions, Law, control_step, get_law, pack
from soft_ecu.design_model import DesignModel
from soft_ecu.gains import Gains
from soft_ecu.reference import TR_DEFAULT
from soft_ecu.valve_inversion import DELTA_MIN, Q_EPS, ValveInverter

#: relative tolerance of `check_sampling_time`
SAMPLING_RTOL = 1e-9


def check_positive_time(name: str, val: float) -> float:
    """Return `val` as float; ValueError naming `name` unless it is positive and finite."""
    if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val) or val <= 0:
        raise ValueError(f"`{name}` must be positive and finite, got {val!r}.")
    return float(val)


def check_sampling_time(Ts: float, h: float, *, name: str = "Ts") -> int:
    """Return n = Ts/h; ValueError unless Ts is an integer multiple (>= 1) of h (1e-9 relative).

    Use it for the plant step h and also for the reference period Tr.
    """
    Ts = check_positive_time(name, Ts)
    h = check_positive_time("h", h)
    n = round(Ts / h)
    if n < 1 or abs(Ts - n * h) > SAMPLING_RTOL * Ts:
        raise ValueError(f"`{name}` = {Ts!r} s must be an integer multiple of the step {h!r} s.")
    return int(n)


class ControllerSample(NamedTuple):
    """Immutable copy of every signal of one controller sample (for logging)."""

    x_ref: float
    v_ref: float
    a_ref: float
    j_ref: float
    x_tilde: float
    p2_ref: float
    p2_tilde: float
    xi: float
    q_ref: float
    p1_est: float
    i_ref: float  #: current computed at this sample [A]
    i_out: float  #: current output at this sample (i_ref, or the previous one with the delay) [A]
    saturated: bool  #: valve inversion saturated at this sample


SIGNAL_NAMES = ControllerSample._fields


class ControllerSignals:
    """The last sample's signals, read by name from the kernel's output array (no copy).

    Read the attributes directly, or call `snapshot()` for an immutable copy
    to keep (the holder itself changes at every `step`). A law with signals of its own gets a
    subclass with them (`signals_class`).
    """

    __slots__ = ("_out",)

    def __init__(self, out: np.ndarray) -> None:
        self._out = out

    @property
    def saturated(self) -> bool:
        return bool(self._out[L.O_SAT])

    @property
    def xv_ref(self) -> float:
        """Spool reference of the valve inversion [m]."""
        return float(self._out[L.O_XV_REF])

    def snapshot(self) -> ControllerSample:
        vals = self._out.tolist()
        return ControllerSample(*vals[:L.O_SAT], bool(vals[L.O_SAT]))


def _signal(j: int, name: str) -> property:
    return property(lambda self: float(self._out[j]), doc=f"signal {name}")


for _j, _name in enumerate(SIGNAL_NAMES[:L.O_SAT]):
    setattr(ControllerSignals, _name, _signal(_j, _name))


@functools.lru_cache(maxsize=None)
def signals_class(law: Law) -> type:
    """The signals holder of a law: the paper's signals, xv_ref, then the law's own (``law.signal_names``).

    Its `snapshot()` returns ``law.sample_type`` (or a NamedTuple of those names).
    """
    if not law.signal_names:
        return ControllerSignals
    names = (*SIGNAL_NAMES, "xv_ref", *law.signal_names)
    sample = law.sample_type or NamedTuple(f"{law.name.capitalize()}Sample", [(n, float) for n in names])
    if tuple(sample._fields) != names:
        raise ImportError(f"law {law.name!r}: sample_type fields {sample._fields} are not {names}")

    def snapshot(self):
        vals = self._out.tolist()
        vals[L.O_SAT] = bool(vals[L.O_SAT])
        return sample(*vals)

    attrs = {"__slots__": (), "snapshot": snapshot, "sample_type": sample,
             "__doc__": f"Signals of the {law.name} law: {', '.join(names)}."}
    attrs.update({name: _signal(L.O_LAW + j, name) for j, name in enumerate(law.signal_names)})
    return type(f"{law.name.capitalize()}Signals", (ControllerSignals,), attrs)


class ClutchController:
    """The per-sample control law of 7.7 (the compiled kernel behind a small API).

    Args:
        design: the ECU's plant model.
        Ts: controller period [s]; used for the default gains and recorded.
        gains: `Gains`; default: the law's own rule (7.8 for the paper's law).
        computation_delay: output each i_ref one sample later.
        delta_min, q_eps: valve inversion parameters (7.4).
        law: the controller's name (``soft_ecu.control_kernel.law_names()``); default the paper's.
        law_params: the law's own tuning (for ``enhanced``: `EnhancedTuning` fields).
        Tr: period of the reference rows handed to `step_at` [s].
    """

    def __init__(self, design: DesignModel, Ts: float, gains: Gains | None = None,
                 computation_delay: bool = False, *, delta_min: float = DELTA_MIN, q_eps: float = Q_EPS,
                 law: str = "paper", law_params: dict | None = None, Tr: float = TR_DEFAULT) -> None:
        self.design = design
        self.Ts = check_positive_time("Ts", Ts)
        self.law = get_law(law)
        self.gains = self.law.design_gains(design, self.Ts) if gains is None else gains
        if not isinstance(self.gains, Gains):
            raise ValueError(f"`gains` must be a Gains instance or None, got {type(gains).__name__}.")
        self.computation_delay = bool(computation_delay)
        self.options = ControlOptions(self.Ts, self.computation_delay, delta_min, q_eps, law=law,
                                      law_params=dict(law_params or {}), Tr=check_positive_time("Tr", Tr))
        self.packed = pack(design, self.gains, self.options)
        self.i_rest = design.i_rest  #: rest output = dead-zone centre [A]
        self._p, self._tab = self.packed.p, self.packed.tab
        self._state = self.packed.new_state()
        self._out = self.packed.new_out()
        self._ref1 = np.zeros((1, 4))
        self._inverter: ValveInverter | None = None
        self.signals = signals_class(self.law)(self._out)
        # load the compiled law now (from numba's cache), not at the first sample, on scratch arrays
        control_step(self._ref1, 0, 1, 0.0, 0.0, 1.0, self._p, self._tab, self.packed.new_state(),
                     self.packed.new_out())

    @property
    def inverter(self) -> ValveInverter:
        """The valve inversion of this controller's design model, for checks (the law runs its own copy)."""
        if self._inverter is None:
            self._inverter = ValveInverter(self.design, delta_min=self.options.delta_min, q_eps=self.options.q_eps)
        return self._inverter

    def reset(self) -> None:
        """Back to rest: the delayed output and the logged signals restart from the rest current."""
        self._state[:] = self.packed.new_state()
        self._out[:] = self.packed.new_out()

    @property
    def state(self) -> np.ndarray:
        """The law's memory between samples, read-only (layout: ``control_layout`` and the law's module)."""
        view = self._state.view()
        view.flags.writeable = False
        return view

    @property
    def i_out(self) -> float:
        """Current held on the output since the last `step` (the rest current before the first)."""
        return float(self._out[L.O_I_OUT])

    def step(self, x_m: float, p2_m: float, ps_m: float, x_ref: float, v_ref: float = 0.0,
             a_ref: float = 0.0, j_ref: float = 0.0) -> float:
        """Run one sample with the reference values given; return the current to output now [A]."""
        r = self._ref1[0]
        r[0], r[1], r[2], r[3] = x_ref, v_ref, a_ref, j_ref
        return control_step(self._ref1, 0, 1, float(x_m), float(p2_m), float(ps_m), self._p, self._tab,
                            self._state, self._out)

    @property
    def lookahead_rows(self) -> int:
        """Reference rows the law reads past its sample's row (what a lazy reference must have made)."""
        return int(math.floor(self.law.lookahead_s(self._p) / self.options.Tr + 1e-9)) + 1

    def step_at(self, ref: np.ndarray, k: int, x_m: float, p2_m: float, ps_m: float) -> float:
        """Run one sample at row ``k`` of the reference rows ``ref`` (float64[n, 4]); return i_out [A]."""
        return control_step(ref, k, ref.shape[0], float(x_m), float(p2_m), float(ps_m), self._p, self._tab,
                            self._state, self._out)
