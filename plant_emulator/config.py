"""Plant parameters (docs/model.md section 3) as one validated, frozen dataclass.

All values are SI. Tables are ``((x values...), (y values...))`` tuples, piecewise
linear and clamped outside their range; they can be replaced by a user's own tables
(any length >= 2) for a different clutch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from clutch_physics.nominal import AD_TABLE, AF_TABLE, F0_TABLE, FC_TABLE, LINE_PRESETS, NOMINAL, PRESET_ALIASES
from clutch_physics.nominal import Table

#: The nominal tables of docs/model.md 3.3-3.4 (shared with the soft ECU through ``clutch_physics``).
AF_TABLE_DEFAULT: Table = AF_TABLE
AD_TABLE_DEFAULT: Table = AD_TABLE
F0_TABLE_DEFAULT: Table = F0_TABLE
FC_TABLE_DEFAULT: Table = FC_TABLE

#: Pipeline configurations of docs/model.md 3.6 (line length l [m], line bulk modulus beta_e [Pa]),
#: by full name and by alias.
PIPELINE_PRESETS: dict[str, dict[str, float]] = {
    name: {"l": l, "beta_e": beta_e} for name, (l, beta_e) in LINE_PRESETS.items()}
PIPELINE_PRESETS.update({alias: PIPELINE_PRESETS[name] for alias, name in PRESET_ALIASES.items()})

_POSITIVE = ("m", "A", "V0", "beta", "beta_e", "l", "nu0", "rho0", "r0", "mv", "k",
             "Kf", "N", "r_coil", "L", "Cd", "Cv", "ps", "xv_max", "x_max", "Vmax",
             "w_ci", "h")
_NON_NEGATIVE = ("b", "F0", "bv")


@dataclass(frozen=True)
class PlantConfig:
    """Every parameter of the full-order plant model (docs/model.md section 3), SI units.

    Attributes:
        m: Actuator moving mass [kg].
        A: Piston area [m^2].
        b: Actuator viscous friction [N s/m].
        V0: Chamber volume at x = 0 [m^3].
        beta: Oil bulk modulus in the chamber [Pa].
        beta_e: Effective bulk modulus of the line (incl. wall elasticity) [Pa].
        l: Line length [m].
        nu0: Kinematic viscosity [m^2/s].
        rho0: Oil density [kg/m^3].
        r0: Line inner radius [m].
        n_modes: Number of pipeline modes (paper: 4).
        mv: Spool mass [kg].
        F0: Valve spring preload [N].
        k: Valve spring stiffness [N/m].
        Kf: Magnetic force constant [N/A].
        bv: Spool viscous friction [N s/m].
        N: Coil turns [-] (only informative with the linear coil model).
        r_coil: Coil resistance [Ohm].
        L: Coil inductance [H].
        Cd: Orifice discharge coefficient [-].
        Cv: Orifice velocity coefficient [-].
        theta_deg: Jet angle [deg].
        ps: Supply pressure (gauge) [Pa].
        p0: Tank pressure (gauge) [Pa].
        xvd: Upper limit of the dumping region (dead zone start) [m].
        xvf: Lower limit of the filling region (dead zone end) [m].
        xv_max: Spool travel (upper stop) [m].
        x_max: Clutch travel (upper stop) [m].
        Vmax: Current driver voltage limit (+-) [V].
        w_ci: Current loop bandwidth [rad/s].
        h: Fixed integration step [s].
        Af_table: Filling orifice area, (xv [m], area [m^2]).
        Ad_table: Dumping orifice area, (xv [m], area [m^2]).
        f0_table: Opening spring branch, (x [m], force [N]).
        fc_table: Closing spring branch, (x [m], force [N]); fc <= f0 everywhere.
    """

    m: float = NOMINAL["m"]
    A: float = NOMINAL["A"]
    b: float = NOMINAL["b"]
    V0: float = NOMINAL["V0"]
    beta: float = NOMINAL["beta"]
    beta_e: float = NOMINAL["beta_e"]
    l: float = NOMINAL["l"]  # noqa: E741 - the spec's symbol
    nu0: float = NOMINAL["nu0"]
    rho0: float = NOMINAL["rho0"]
    r0: float = NOMINAL["r0"]
    n_modes: int = NOMINAL["n_modes"]
    mv: float = NOMINAL["mv"]
    F0: float = NOMINAL["F0"]
    k: float = NOMINAL["k"]
    Kf: float = NOMINAL["Kf"]
    bv: float = NOMINAL["bv"]
    N: float = NOMINAL["N"]
    r_coil: float = NOMINAL["r_coil"]
    L: float = NOMINAL["L"]
    Cd: float = NOMINAL["Cd"]
    Cv: float = NOMINAL["Cv"]
    theta_deg: float = NOMINAL["theta_deg"]
    ps: float = NOMINAL["ps"]
    p0: float = NOMINAL["p0"]
    xvd: float = NOMINAL["xvd"]
    xvf: float = NOMINAL["xvf"]
    xv_max: float = NOMINAL["xv_max"]
    x_max: float = NOMINAL["x_max"]
    Vmax: float = NOMINAL["Vmax"]
    w_ci: float = NOMINAL["w_ci"]
    h: float = 10e-6
    Af_table: Table = AF_TABLE_DEFAULT
    Ad_table: Table = AD_TABLE_DEFAULT
    f0_table: Table = F0_TABLE_DEFAULT
    fc_table: Table = FC_TABLE_DEFAULT

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name.endswith("_table") or f.name == "n_modes":
                continue
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"PlantConfig.{f.name}: expected a finite number, got {value!r}")
        for name in _POSITIVE:
            if getattr(self, name) <= 0:
                raise ValueError(f"PlantConfig.{name}: expected > 0, got {getattr(self, name)!r}")
        for name in _NON_NEGATIVE:
            if getattr(self, name) < 0:
                raise ValueError(f"PlantConfig.{name}: expected >= 0, got {getattr(self, name)!r}")
        if isinstance(self.n_modes, bool) or not isinstance(self.n_modes, int) or self.n_modes < 1:
            raise ValueError(f"PlantConfig.n_modes: expected an integer >= 1, got {self.n_modes!r}")
        self._check_ranges()
        for name in ("Af_table", "Ad_table", "f0_table", "fc_table"):
            _check_table(name, getattr(self, name), non_negative=name in ("Af_table", "Ad_table"))
        self._check_hysteresis()

    def _check_ranges(self) -> None:
        if self.Cd > 1.0:
            raise ValueError(f"PlantConfig.Cd: expected 0 < Cd <= 1, got {self.Cd!r}")
        if self.Cv > 1.0:
            raise ValueError(f"PlantConfig.Cv: expected 0 < Cv <= 1, got {self.Cv!r}")
        if not 0.0 <= self.theta_deg <= 90.0:  # 90 deg: radial jet, no axial flow force
            raise ValueError(f"PlantConfig.theta_deg: expected 0 <= theta_deg <= 90, got {self.theta_deg!r}")
        if self.p0 < 0:
            raise ValueError(f"PlantConfig.p0: expected >= 0 (gauge tank pressure), got {self.p0!r}")
        if self.ps <= self.p0:
            raise ValueError(f"PlantConfig.ps: expected ps > p0 = {self.p0!r}, got {self.ps!r}")
        if self.xvd < 0:
            raise ValueError(f"PlantConfig.xvd: expected >= 0, got {self.xvd!r}")
        if self.xvd >= self.xvf:
            raise ValueError(f"PlantConfig.xvd: expected xvd < xvf = {self.xvf!r} (dead zone inverted), "
                             f"got {self.xvd!r}")
        if self.xv_max <= self.xvf:
            raise ValueError(f"PlantConfig.xv_max: expected xv_max > xvf = {self.xvf!r}, got {self.xv_max!r}")

    def _check_hysteresis(self) -> None:
        xs = np.union1d(self.f0_table[0], self.fc_table[0])
        f0 = np.interp(xs, *self.f0_table)
        fc = np.interp(xs, *self.fc_table)
        bad = np.nonzero(fc > f0 + 1e-9 * np.maximum(1.0, np.abs(f0)))[0]
        if bad.size:
            raise ValueError(f"PlantConfig.fc_table: expected fc(x) <= f0(x) everywhere, "
                             f"violated at x = {xs[bad[0]]!r} m")

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_preset(cls, name: str, **overrides: Any) -> "PlantConfig":
        """Build a configuration from a pipeline preset of docs/model.md 3.6.

        Args:
            name: "short-rigid", "long-rigid", "short-flexible", "long-flexible" or
                one of the aliases "sr", "lr", "sf", "lf".
            **overrides: any other field to change.

        Raises:
            ValueError: unknown preset name or invalid resulting configuration.
        """
        if name not in PIPELINE_PRESETS:
            raise ValueError(f"preset name: expected one of {sorted(PIPELINE_PRESETS)}, got {name!r}")
        return cls(**{**PIPELINE_PRESETS[name], **overrides})

    def with_(self, **changes: Any) -> "PlantConfig":
        """Return a validated copy with some fields changed."""
        return replace(self, **changes)

    def check_frame_period(self, period_s: float) -> int:
        """Check that h divides ``period_s``; return the number of steps per period.

        Raises:
            ValueError: if period_s / h is not a positive integer (1e-9 relative).
        """
        if not (isinstance(period_s, (int, float)) and math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s: expected a positive finite duration, got {period_s!r}")
        ratio = period_s / self.h
        n = round(ratio)
        if n < 1 or abs(ratio - n) > 1e-9 * ratio:
            raise ValueError(f"period_s: expected an integer multiple of h = {self.h!r} s, "
                             f"got {period_s!r} s (ratio {ratio!r})")
        return n

    # ----------------------------------------------------------------- derived values
    @property
    def KB(self) -> float:
        """Bernoulli force coefficient 2*Cd*Cv*cos(theta) [-]."""
        return 2.0 * self.Cd * self.Cv * math.cos(math.radians(self.theta_deg))

    @property
    def c0(self) -> float:
        """Sonic speed in the line [m/s]."""
        return math.sqrt(self.beta_e / self.rho0)

    @property
    def area_line(self) -> float:
        """Line cross-section pi*r0^2 [m^2]."""
        return math.pi * self.r0 ** 2

    @property
    def Z0(self) -> float:
        """Characteristic impedance [Pa s/m^3]."""
        return self.rho0 * self.c0 / self.area_line

    @property
    def Dn(self) -> float:
        """Dissipation number [-]."""
        return self.l * self.nu0 / (self.c0 * self.r0 ** 2)

    @property
    def Cl(self) -> float:
        """Line compliance [m^3/Pa]."""
        return self.area_line * self.l / self.beta_e

    @property
    def Il(self) -> float:
        """Line inertance [Pa s^2/m^3]."""
        return self.rho0 * self.l / self.area_line

    @property
    def Rl(self) -> float:
        """Laminar (Poiseuille) resistance 8*Z0*Dn [Pa s/m^3]."""
        return 8.0 * self.rho0 * self.nu0 * self.l / (math.pi * self.r0 ** 4)

    @property
    def w_nu(self) -> float:
        """Viscous frequency nu0/r0^2 [1/s]."""
        return self.nu0 / self.r0 ** 2

    @property
    def w1(self) -> float:
        """First (quarter-wave) line frequency pi*c0/(2l) [rad/s]."""
        return math.pi * self.c0 / (2.0 * self.l)

    @property
    def Kpi(self) -> float:
        """Current loop proportional gain L*w_ci [V/A]."""
        return self.L * self.w_ci

    @property
    def Kii(self) -> float:
        """Current loop integral gain r*w_ci [V/(A s)]."""
        return self.r_coil * self.w_ci

    @property
    def kappa(self) -> np.ndarray:
        """Modal coupling constants (2i-1)*pi/4, i = 1..n."""
        return (2.0 * np.arange(1, self.n_modes + 1) - 1.0) * math.pi / 4.0

    @property
    def sigma(self) -> np.ndarray:
        """Modal signs (-1)^(i+1)."""
        return np.where(np.arange(1, self.n_modes + 1) % 2 == 1, 1.0, -1.0)

    @property
    def w_modes(self) -> np.ndarray:
        """Undamped modal frequencies (i - 1/2)*pi*c0/l [rad/s]."""
        return (np.arange(1, self.n_modes + 1) - 0.5) * math.pi * self.c0 / self.l

    @property
    def d_ff(self) -> float:
        """Steady-state correction feed-through d = 1 - S_n (docs/model.md 2.5.3)."""
        return 1.0 - float(np.sum(self.sigma / self.kappa))

    @property
    def Rc(self) -> float:
        """Steady-state correction resistance Rl*(1 - T_n) [Pa s/m^3]."""
        return self.Rl * (1.0 - float(np.sum(1.0 / (2.0 * self.kappa ** 2))))

    @property
    def p2_rest(self) -> float:
        """Rest chamber pressure f_bar(0)/A (docs/model.md 2.8) [Pa]."""
        return self.f_bar(0.0) / self.A

    @property
    def xv_rest(self) -> float:
        """Rest spool position, dead-zone centre [m]."""
        return 0.5 * (self.xvd + self.xvf)

    @property
    def i_rest(self) -> float:
        """Rest coil current (k*xv_rest + F0)/Kf [A]."""
        return (self.k * self.xv_rest + self.F0) / self.Kf

    def f_bar(self, x: float | np.ndarray) -> float | np.ndarray:
        """Mean spring force (f0 + fc)/2 at position x [N] (clamped tables)."""
        val = 0.5 * (np.interp(x, *self.f0_table) + np.interp(x, *self.fc_table))
        return float(val) if np.ndim(val) == 0 else val

    @property
    def f_bar_table(self) -> Table:
        """Mean spring force as a table on the union of the two grids (m, N)."""
        xs = np.union1d(self.f0_table[0], self.fc_table[0])
        return tuple(float(v) for v in xs), tuple(float(v) for v in self.f_bar(xs))


def _check_table(name: str, table: Any, non_negative: bool) -> None:
    try:
        xs, ys = table
        xs = np.asarray(xs, dtype=float)
        ys = np.asarray(ys, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"PlantConfig.{name}: expected ((x...), (y...)) of numbers, got {table!r}") from exc
    if xs.ndim != 1 or ys.ndim != 1:
        raise ValueError(f"PlantConfig.{name}: expected two flat sequences")
    if xs.size < 2:
        raise ValueError(f"PlantConfig.{name}: expected at least 2 points, got {xs.size}")
    if xs.size != ys.size:
        raise ValueError(f"PlantConfig.{name}: expected x and y of equal length, got {xs.size} and {ys.size}")
    if not (np.all(np.isfinite(xs)) and np.all(np.isfinite(ys))):
        raise ValueError(f"PlantConfig.{name}: expected finite values")
    if np.any(np.diff(xs) <= 0):
        raise ValueError(f"PlantConfig.{name}: expected strictly increasing x values")
    if non_negative and np.any(ys < 0):
        raise ValueError(f"PlantConfig.{name}: expected areas >= 0, got min {ys.min()!r}")
