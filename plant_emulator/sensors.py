"""Sensor models: true plant values -> measured values (LVDT x, p2, ps, Hall current).

Each channel applies, in this order: a first-order lag (sensor dynamics), additive
gaussian noise, then quantisation (ADC). Everything is off by default, in which
case the measured value is exactly the true value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

CHANNELS = ("x", "p2", "ps", "i")


@dataclass(frozen=True)
class ChannelConfig:
    """One measurement channel.

    Attributes:
        noise_std: Standard deviation of additive gaussian noise, in the channel's SI unit (0: off).
        tau: First-order lag time constant [s] (0: off).
        quant: Quantisation step in the channel's SI unit (0: off); rounds to the nearest step.
    """

    noise_std: float = 0.0
    tau: float = 0.0
    quant: float = 0.0

    def __post_init__(self) -> None:
        for name in ("noise_std", "tau", "quant"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"ChannelConfig.{name}: expected a finite number >= 0, got {value!r}")

    @property
    def active(self) -> bool:
        """True if any effect is switched on."""
        return self.noise_std > 0 or self.tau > 0 or self.quant > 0


@dataclass(frozen=True)
class SensorConfig:
    """Sensor channels of the plant.

    Attributes:
        position: LVDT on the clutch position x [m].
        p2: Chamber pressure sensor [Pa].
        ps: Supply pressure sensor [Pa].
        current: Hall current sensor [A].
        seed: Seed of the noise generator (reproducible noise); None draws fresh entropy.
    """

    position: ChannelConfig = field(default_factory=ChannelConfig)
    p2: ChannelConfig = field(default_factory=ChannelConfig)
    ps: ChannelConfig = field(default_factory=ChannelConfig)
    current: ChannelConfig = field(default_factory=ChannelConfig)
    seed: int | None = 0

    def channels(self) -> tuple[ChannelConfig, ChannelConfig, ChannelConfig, ChannelConfig]:
        """Channels in the order of ``CHANNELS`` (x, p2, ps, i)."""
        return self.position, self.p2, self.ps, self.current


class Measured(NamedTuple):
    """Measured values [m, Pa, Pa, A]."""

    x: float
    p2: float
    ps: float
    i: float


class SensorBank:
    """Stateful sensor processing (lag memories, noise generator)."""

    def __init__(self, config: SensorConfig | None = None):
        self.config = config or SensorConfig()
        chans = self.config.channels()
        self._tau = np.array([c.tau for c in chans])
        self._std = np.array([c.noise_std for c in chans])
        self._quant = np.array([c.quant for c in chans])
        self._lag_on = bool(np.any(self._tau > 0))
        self._noise_on = bool(np.any(self._std > 0))
        self._quant_on = bool(np.any(self._quant > 0))
        self.passthrough = not (self._lag_on or self._noise_on or self._quant_on)
        self._rng = np.random.default_rng(self.config.seed)
        self._lag = np.zeros(4)
        self._alpha_dt = -1.0
        self._alpha = np.ones(4)

    def reset(self, truth: tuple[float, float, float, float]) -> None:
        """Initialise the lag memories at the true values and re-seed the noise."""
        self._lag[:] = truth
        self._rng = np.random.default_rng(self.config.seed)

    def measure(self, truth: tuple[float, float, float, float], dt: float) -> Measured:
        """Turn true (x, p2, ps, i) into measured values after an interval dt [s].

        The lag is updated exactly for a true value held over dt (the value at the
        end of the interval).
        """
        if self.passthrough:
            return Measured(*truth)
        y = np.asarray(truth, dtype=float)
        if self._lag_on:
            if dt != self._alpha_dt:
                with np.errstate(divide="ignore"):
                    self._alpha = np.where(self._tau > 0, -np.expm1(-dt / np.where(self._tau > 0, self._tau, 1.0)), 1.0)
                self._alpha_dt = dt
            self._lag += self._alpha * (y - self._lag)
            y = self._lag.copy()
        if self._noise_on:
            y = y + self._std * self._rng.standard_normal(4)
        if self._quant_on:
            q = self._quant
            y = np.where(q > 0, np.round(y / np.where(q > 0, q, 1.0)) * q, y)
        return Measured(float(y[0]), float(y[1]), float(y[2]), float(y[3]))
