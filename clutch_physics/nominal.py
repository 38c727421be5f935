"""Nominal data sheets (docs/model.md 3.1-3.4) and the pipeline presets of 3.6, in SI units.

These are the values both the plant emulator (``PlantConfig`` defaults) and the soft ECU's
design model (``DesignModel`` defaults) start from. Tables are ``((x...), (y...))`` tuples,
piecewise linear and clamped outside their range.
"""

from __future__ import annotations

import math
from types import MappingProxyType

Table = tuple[tuple[float, ...], tuple[float, ...]]

_MM = 1e-3
_MM2 = 1e-6

#: Table 1 of the paper and docs/model.md 3.2, SI units (names as ``PlantConfig``'s fields).
NOMINAL = MappingProxyType({
    "m": 0.755, "A": 665e-6, "b": 1800.0, "V0": 166e-6, "beta": 600e6, "beta_e": 600e6, "l": 0.3,
    "nu0": 94e-6, "rho0": 852.0, "r0": 3.25e-3, "n_modes": 4, "mv": 0.021, "F0": 2.02, "k": 7570.0,
    "Kf": 7.9, "bv": 53.0, "N": 410.0, "r_coil": 2.7, "L": 42e-3, "Cd": 0.61, "Cv": 0.98,
    "theta_deg": 69.0, "ps": 5.0e6, "p0": 0.0, "xvd": 0.70e-3, "xvf": 0.85e-3, "xv_max": 1.6e-3,
    "x_max": 12e-3, "Vmax": 12.0, "w_ci": 2000.0, "i_max": 2.0,
})

#: Orifice area of the filling edge, docs/model.md 3.3 (m, m^2).
AF_TABLE: Table = (
    tuple(v * _MM for v in (0.85, 0.90, 1.00, 1.10, 1.20, 1.30, 1.40, 1.50, 1.60)),
    tuple(v * _MM2 for v in (0.0, 0.05, 0.25, 0.55, 0.90, 1.25, 1.58, 1.85, 2.00)),
)
#: Orifice area of the dumping edge, docs/model.md 3.3 (m, m^2).
AD_TABLE: Table = (
    tuple(v * _MM for v in (0.0, 0.05, 0.15, 0.25, 0.35, 0.45, 0.55, 0.65, 0.70)),
    tuple(v * _MM2 for v in (2.00, 1.95, 1.72, 1.42, 1.08, 0.73, 0.40, 0.12, 0.0)),
)
_F0_N = (300.0, 700.0, 1060.0, 1350.0, 1570.0, 1720.0, 1800.0, 1830.0, 1810.0,
         1760.0, 1700.0, 1650.0, 1620.0)
#: Opening (upper) branch of the Belleville spring, docs/model.md 3.4 (m, N).
F0_TABLE: Table = (tuple(j * _MM for j in range(13)), _F0_N)
#: Closing (lower) branch, fc = 0.8*f0, docs/model.md 3.4 (m, N).
FC_TABLE: Table = (tuple(j * _MM for j in range(13)), tuple(round(0.8 * f, 9) for f in _F0_N))

#: Pipeline configurations of docs/model.md 3.6: name -> (line length l [m], line bulk modulus beta_e [Pa]).
LINE_PRESETS = MappingProxyType({
    "short-rigid": (0.3, 600e6),
    "long-rigid": (1.3, 600e6),
    "short-flexible": (0.3, 75e6),
    "long-flexible": (1.3, 75e6),
})
#: Short names of the presets.
PRESET_ALIASES = MappingProxyType({"sr": "short-rigid", "lr": "long-rigid", "sf": "short-flexible",
                                   "lf": "long-flexible"})


def preset_names() -> list[str]:
    """Every accepted preset name: the four full names, then the aliases."""
    return list(LINE_PRESETS) + list(PRESET_ALIASES)


def canonical_preset(name: str) -> str:
    """The full preset name for ``name`` or an alias (sr, lr, sf, lf).

    Raises:
        ValueError: unknown name (the message lists the accepted ones).
    """
    key = PRESET_ALIASES.get(name, name)
    if key not in LINE_PRESETS:
        raise ValueError(f"preset name: expected one of {preset_names()}, got {name!r}")
    return key


def line_constants(l: float, beta_e: float, rho0: float = NOMINAL["rho0"], nu0: float = NOMINAL["nu0"],
                   r0: float = NOMINAL["r0"]) -> tuple[float, float]:
    """(Rl, w1) of a line: Rl = 8 rho0 nu0 l/(pi r0^4) [Pa s/m^3], w1 = pi c0/(2 l) [rad/s] (docs/model.md 2.5).

    Raises:
        ValueError: a non-positive or non-finite argument, named.
    """
    for name, val in (("l", l), ("beta_e", beta_e), ("rho0", rho0), ("nu0", nu0), ("r0", r0)):
        if not (math.isfinite(val) and val > 0):
            raise ValueError(f"`{name}` must be positive and finite, got {val!r}.")
    rl = 8.0 * rho0 * nu0 * l / (math.pi * r0**4)
    w1 = math.pi * math.sqrt(beta_e / rho0) / (2.0 * l)
    return rl, w1
