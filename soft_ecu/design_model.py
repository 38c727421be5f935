"""The ECU's own model of the plant (docs/model.md sections 3, 6 and 7).

`DesignModel` holds only what the controller needs: actuator and chamber
constants, the valve map (9) and the flow law (10) with its orifice tables,
the mean spring curve f_bar = (f0 + fc)/2 and three numbers of the installed
line, its Poiseuille resistance Rl, its first natural frequency w1 and its
compliance Cl. The flow-force coefficient KB and Cl are used only by the
enhanced controller (`soft_ecu.enhanced`); the paper's law ignores both.

The model is built from the nominal data sheets of docs/model.md (``clutch_physics.nominal``,
short-rigid line), from explicit line numbers (`DesignModel.for_line`), from a line preset
(`DesignModel.for_preset_numbers`) or, by duck typing, from any object that carries the
`PlantConfig` field names (`DesignModel.from_plant_config`). The soft ECU imports nothing from
`plant_emulator`: a production ECU has the data sheets and its own identification, never the
emulator's objects.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass, field, fields, replace
from typing import Any

from clutch_physics.nominal import (AD_TABLE, AF_TABLE, F0_TABLE, FC_TABLE, LINE_PRESETS, NOMINAL,  # noqa: F401
                                    PRESET_ALIASES, Table, canonical_preset, line_constants)
from clutch_physics.tables import interp_clamped


def line_compliance(l: float, beta_e: float, r0: float = NOMINAL["r0"]) -> float:
    """Line compliance Cl = pi r0^2 l/beta_e [m^3/Pa] (docs/model.md 2.5.2)."""
    for name, val in (("l", l), ("beta_e", beta_e), ("r0", r0)):
        if not (math.isfinite(val) and val > 0):
            raise ValueError(f"`{name}` must be positive and finite, got {val!r}.")
    return math.pi * r0**2 * l / beta_e


_RL_SR, _W1_SR = line_constants(0.3, 600e6)
_CL_SR = line_compliance(0.3, 600e6)
#: Merritt's flow-force coefficient 2 Cd Cv cos(69 deg) with Cd = 0.61, Cv = 0.98 (docs/model.md 2.3)
KB_NOMINAL = 2.0 * NOMINAL["Cd"] * NOMINAL["Cv"] * math.cos(math.radians(NOMINAL["theta_deg"]))


def _check_table(name: str, table: Any) -> Table:
    try:
        xs = tuple(float(v) for v in table[0])
        ys = tuple(float(v) for v in table[1])
    except (TypeError, IndexError, ValueError) as exc:
        raise ValueError(f"`{name}` must be ((x...), (y...)) of numbers.") from exc
    if len(table) != 2 or len(xs) != len(ys) or len(xs) < 2:
        raise ValueError(f"`{name}` must hold two sequences of equal length >= 2.")
    if not all(math.isfinite(v) for v in xs + ys):
        raise ValueError(f"`{name}` must be finite.")
    if any(b <= a for a, b in zip(xs, xs[1:])):
        raise ValueError(f"`{name}` x values must be strictly increasing.")
    return xs, ys


@dataclass(frozen=True)
class DesignModel:
    """Controller-side plant model. SI units; defaults are docs/model.md, short-rigid line."""

    m: float = NOMINAL["m"]  #: actuator moving mass [kg]
    A: float = NOMINAL["A"]  #: piston area [m^2]
    b: float = NOMINAL["b"]  #: actuator viscous friction [N s/m]
    V0: float = NOMINAL["V0"]  #: chamber volume at x = 0 [m^3]
    beta: float = NOMINAL["beta"]  #: oil bulk modulus in the chamber [Pa]
    Cd: float = NOMINAL["Cd"]  #: orifice discharge coefficient [-]
    rho: float = NOMINAL["rho0"]  #: oil density [kg/m^3]
    k: float = NOMINAL["k"]  #: valve spring stiffness [N/m]
    F0: float = NOMINAL["F0"]  #: valve spring preload [N]
    Kf: float = NOMINAL["Kf"]  #: force constant [N/A]
    xvd: float = NOMINAL["xvd"]  #: dumping edge of the dead zone [m]
    xvf: float = NOMINAL["xvf"]  #: filling edge of the dead zone [m]
    xv_max: float = NOMINAL["xv_max"]  #: spool travel [m]
    Af_table: Table = AF_TABLE  #: filling orifice area ((xv [m]), (A [m^2]))
    Ad_table: Table = AD_TABLE  #: dumping orifice area ((xv [m]), (A [m^2]))
    f0_table: Table = F0_TABLE  #: opening spring branch ((x [m]), (f [N]))
    fc_table: Table = FC_TABLE  #: closing spring branch ((x [m]), (f [N]))
    Rl: float = _RL_SR  #: Poiseuille resistance of the installed line [Pa s/m^3]
    w1: float = _W1_SR  #: first natural frequency of the installed line [rad/s]
    #: line compliance pi r0^2 l/beta_e of the installed line [m^3/Pa] (used by the enhanced controller)
    Cl: float = _CL_SR
    #: flow (Bernoulli) force coefficient KB of the spool, FB = KB*area*dp (used by the enhanced controller)
    KB: float = KB_NOMINAL
    #: half-width of the central difference used for df_bar/dx [m]; 0 = segment slope (docs/model.md default)
    slope_smoothing: float = 0.0
    #: current saturation i*_max [A] (docs/model.md 3.2)
    i_max: float = NOMINAL["i_max"]

    # derived, filled in __post_init__
    fbar_x: tuple[float, ...] = field(init=False, repr=False, compare=False)
    fbar_y: tuple[float, ...] = field(init=False, repr=False, compare=False)
    fbar_slope: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        positive = ("m", "A", "V0", "beta", "Cd", "rho", "k", "Kf", "w1", "i_max")
        non_negative = ("b", "Rl", "Cl", "KB", "slope_smoothing", "xvd")
        for name in positive + non_negative + ("F0", "xvf", "xv_max"):
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val):
                raise ValueError(f"`{name}` must be a finite number, got {val!r}.")
            object.__setattr__(self, name, float(val))
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(f"`{name}` must be > 0, got {getattr(self, name)!r}.")
        for name in non_negative:
            if getattr(self, name) < 0:
                raise ValueError(f"`{name}` must be >= 0, got {getattr(self, name)!r}.")
        if not self.xvd < self.xvf < self.xv_max:
            raise ValueError(
                f"`xvd`, `xvf`, `xv_max` must satisfy xvd < xvf < xv_max, got "
                f"{self.xvd!r}, {self.xvf!r}, {self.xv_max!r}.")
        tables = {n: _check_table(n, getattr(self, n)) for n in ("Af_table", "Ad_table", "f0_table", "fc_table")}
        for n, t in tables.items():
            object.__setattr__(self, n, t)
        af, ad = tables["Af_table"][1], tables["Ad_table"][1]
        if any(v < 0 for v in af + ad):
            raise ValueError("`Af_table` and `Ad_table` areas must be >= 0.")
        if any(q < p for p, q in zip(af, af[1:])) or af[-1] <= 0:
            raise ValueError("`Af_table` must be non-decreasing with a positive maximum (valve inversion).")
        if any(q > p for p, q in zip(ad, ad[1:])) or ad[0] <= 0:
            raise ValueError("`Ad_table` must be non-increasing with a positive maximum (valve inversion).")
        if self.i_rest > self.i_max:
            raise ValueError(f"`i_max` must exceed the dead-zone centre current {self.i_rest:.4g} A.")
        # f_bar on the union of both branches' breakpoints; exact for piecewise-linear tables.
        (x0s, y0s), (xcs, ycs) = tables["f0_table"], tables["fc_table"]
        xs = tuple(sorted(set(x0s) | set(xcs)))
        ys = tuple(0.5 * (interp_clamped(x0s, y0s, x) + interp_clamped(xcs, ycs, x)) for x in xs)
        slopes = tuple((ys[j + 1] - ys[j]) / (xs[j + 1] - xs[j]) for j in range(len(xs) - 1))
        object.__setattr__(self, "fbar_x", xs)
        object.__setattr__(self, "fbar_y", ys)
        object.__setattr__(self, "fbar_slope", slopes)

    # ---------------------------------------------------------------- constructors
    @classmethod
    def for_line(cls, l: float, beta_e: float, *, rho0: float = NOMINAL["rho0"], nu0: float = NOMINAL["nu0"],
                 r0: float = NOMINAL["r0"], **overrides: Any) -> DesignModel:
        """Defaults of docs/model.md with Rl, w1 and Cl of a line of length `l` and bulk modulus `beta_e`."""
        rl, w1 = line_constants(l, beta_e, rho0, nu0, r0)
        overrides.setdefault("rho", rho0)
        overrides.setdefault("Cl", line_compliance(l, beta_e, r0))
        return cls(Rl=rl, w1=w1, **overrides)

    @classmethod
    def for_preset_numbers(cls, name: str, **overrides: Any) -> DesignModel:
        """Build from the docs/model.md 3.6 table (no `plant_emulator` needed)."""
        l, beta_e = LINE_PRESETS[canonical_preset(name)]
        return cls.for_line(l, beta_e, **overrides)

    @classmethod
    def from_plant_config(cls, cfg: Any, **overrides: Any) -> DesignModel:
        """Read the `PlantConfig` field names from any object (duck typing).

        The ECU "knows" the plant perfectly in this case; pass `overrides` to
        detune (e.g. ``Cd=0.7``) for robustness studies.
        """
        kw: dict[str, Any] = {}
        names = {"rho": "rho0"}
        for f in fields(cls):
            if not f.init or f.name in ("slope_smoothing", "i_max"):
                continue
            src = names.get(f.name, f.name)
            if f.name in overrides:
                continue
            try:
                kw[f.name] = getattr(cfg, src)
            except AttributeError as exc:
                raise ValueError(f"plant config has no field `{src}` needed by DesignModel.") from exc
        kw.update(overrides)
        return cls(**kw)

    @classmethod
    def from_preset(cls, name: str, **overrides: Any) -> DesignModel:
        """The nominal data sheets with the line of preset `name` (same as `for_preset_numbers`)."""
        return cls.for_preset_numbers(name, **overrides)

    def with_(self, **changes: Any) -> DesignModel:
        """Copy with some fields changed (validated again)."""
        return replace(self, **changes)

    # ---------------------------------------------------------------- derived values
    @property
    def Kq(self) -> float:
        """Flow coefficient Cd*sqrt(2/rho) of (10) [m^3/s per m^2 per sqrt(Pa)]."""
        return self.Cd * math.sqrt(2.0 / self.rho)

    def current_for_spool(self, xv: float) -> float:
        """Inverse of (9): i = (k*xv + F0)/Kf."""
        return (self.k * xv + self.F0) / self.Kf

    def spool_for_current(self, i: float) -> float:
        """Valve map (9): xv = (Kf*i - F0)/k."""
        return (self.Kf * i - self.F0) / self.k

    @property
    def i_d(self) -> float:
        """Current at the dumping edge xvd [A]."""
        return self.current_for_spool(self.xvd)

    @property
    def i_f(self) -> float:
        """Current at the filling edge xvf [A]."""
        return self.current_for_spool(self.xvf)

    @property
    def i_rest(self) -> float:
        """Dead-zone centre current (id + if)/2 [A]: the ECU's rest output."""
        return 0.5 * (self.i_d + self.i_f)

    @property
    def k_h0(self) -> float:
        """Hydraulic stiffness beta*A^2/V0 at x = 0 [N/m]."""
        return self.beta * self.A**2 / self.V0

    def k_h(self, x: float) -> float:
        """Hydraulic stiffness beta*A^2/(V0 + A*x) [N/m]."""
        return self.beta * self.A**2 / (self.V0 + self.A * x)

    def f_bar(self, x: float) -> float:
        """Mean spring force (f0 + fc)/2 at x [N], clamped outside the table."""
        return interp_clamped(self.fbar_x, self.fbar_y, x)

    def df_bar(self, x: float) -> float:
        """df_bar/dx [N/m].

        Segment slope (right-continuous, so x = 0 gives the first segment), 0
        outside the table, consistent with the clamped f_bar. With
        `slope_smoothing` = d > 0, the central difference over +-d instead.
        """
        d = self.slope_smoothing
        if d > 0.0:
            return (self.f_bar(x + d) - self.f_bar(x - d)) / (2.0 * d)
        xs = self.fbar_x
        if x < xs[0] or x > xs[-1]:
            return 0.0
        j = min(bisect_right(xs, x) - 1, len(xs) - 2)
        return self.fbar_slope[j]
