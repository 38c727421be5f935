"""Clutch position controller (MODEL.md 7.2-7.5, per-sample algorithm 7.7).

A static (algebraic) control law, evaluated once per sample Ts:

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

The only state is the delayed output. The reference (x*, v*, a*, j*) comes
from `soft_ecu.reference`, sampled at the controller instant.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from soft_ecu.design_model import DesignModel
from soft_ecu.gains import Gains, design_gains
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
    """Mutable holder of the last sample's signals, updated in place (no allocation per call).

    Read the attributes directly, or call `snapshot()` for an immutable copy
    to keep (the holder itself changes at every `step`).
    """

    __slots__ = SIGNAL_NAMES

    def __init__(self, i_rest: float) -> None:
        for name in SIGNAL_NAMES:
            setattr(self, name, 0.0)
        self.i_ref = self.i_out = i_rest
        self.saturated = False

    def snapshot(self) -> ControllerSample:
        return ControllerSample(*(getattr(self, n) for n in SIGNAL_NAMES))


class ClutchController:
    """The per-sample control law of 7.7.

    Args:
        design: the ECU's plant model.
        Ts: controller period [s]; only used for the default gains and recorded.
        gains: `Gains`; default `design_gains(design, Ts)` (7.8).
        computation_delay: output each i_ref one sample later.
        delta_min, q_eps: valve inversion parameters (7.4).
    """

    def __init__(self, design: DesignModel, Ts: float, gains: Gains | None = None,
                 computation_delay: bool = False, *, delta_min: float = DELTA_MIN, q_eps: float = Q_EPS) -> None:
        self.design = design
        self.Ts = check_positive_time("Ts", Ts)
        self.gains = design_gains(design, self.Ts) if gains is None else gains
        if not isinstance(self.gains, Gains):
            raise ValueError(f"`gains` must be a Gains instance or None, got {type(gains).__name__}.")
        self.computation_delay = bool(computation_delay)
        self.inverter = ValveInverter(design, delta_min=delta_min, q_eps=q_eps)
        self.i_rest = design.i_rest  #: rest output = dead-zone centre [A]
        self.signals = ControllerSignals(self.i_rest)
        # hot-path constants
        self._m, self._A, self._b = design.m, design.A, design.b
        self._V0, self._inv_beta, self._Rl = design.V0, 1.0 / design.beta, design.Rl
        self._kx, self._kp = self.gains.kx, self.gains.kp
        self._f_bar, self._df_bar = design.f_bar, design.df_bar
        self._invert = self.inverter.invert
        self._pending = self.i_rest

    def reset(self) -> None:
        """Back to rest: the delayed output and the logged signals restart from the rest current."""
        self._pending = self.i_rest
        self.signals = ControllerSignals(self.i_rest)

    @property
    def i_out(self) -> float:
        """Current held on the output since the last `step` (the rest current before the first)."""
        return self.signals.i_out

    def step(self, x_m: float, p2_m: float, ps_m: float, x_ref: float, v_ref: float = 0.0,
             a_ref: float = 0.0, j_ref: float = 0.0) -> float:
        """Run one sample; return the current to output now [A]. Signals are in `self.signals`."""
        A, m, b = self._A, self._m, self._b
        x_tilde = x_m - x_ref
        p2_ref = (self._f_bar(x_m) + b * v_ref + m * a_ref - self._kx * x_tilde) / A
        p2_tilde = p2_m - p2_ref
        c = (self._V0 + A * x_m) * self._inv_beta  # Vc/beta
        xi = (self._df_bar(x_m) * v_ref + b * a_ref + m * j_ref) / A
        q_ref = A * v_ref - self._kp * c * p2_tilde + c * xi
        p1_est = p2_m + self._Rl * q_ref
        i_ref, saturated = self._invert(q_ref, p1_est, ps_m)
        if self.computation_delay:
            i_out, self._pending = self._pending, i_ref
        else:
            i_out = i_ref
        s = self.signals
        s.x_ref, s.v_ref, s.a_ref, s.j_ref = x_ref, v_ref, a_ref, j_ref
        s.x_tilde, s.p2_ref, s.p2_tilde, s.xi = x_tilde, p2_ref, p2_tilde, xi
        s.q_ref, s.p1_est, s.i_ref, s.i_out, s.saturated = q_ref, p1_est, i_ref, i_out, saturated
        return i_out
