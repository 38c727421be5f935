"""The orifice law (docs/model.md 2.4, eq. 3) and its closed form in series with a resistance (2.6).

    q = K sgn(delta) sqrt|delta|,          K = Cd A sqrt(2/rho)
    q = K sqrt(delta - R q)   ->   g(K, R, delta) = sgn(delta) 2 K^2 |delta| / (K^2 R + sqrt(K^4 R^2 + 4 K^2 |delta|))

Compiled with numba and inlined where they are called: the plant kernel's implicit valve flow
and the ECU's reduced model use the very same function.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


def flow_coefficient(Cd: float, rho: float) -> float:
    """Cd sqrt(2/rho): flow per unit area per sqrt(Pa) [m^3/s / (m^2 sqrt(Pa))]."""
    return Cd * math.sqrt(2.0 / rho)


@njit(cache=True, inline="always", error_model="numpy")
def orifice_flow(K, delta):
    """Turbulent orifice flow K sgn(delta) sqrt|delta| (eq. 3)."""
    if delta > 0.0:
        return K * np.sqrt(delta)
    if delta < 0.0:
        return -K * np.sqrt(-delta)
    return 0.0


@njit(cache=True, inline="always", error_model="numpy")
def orifice_series(K, R, delta):
    """Flow through an orifice K in series with resistance R under drop delta (docs/model.md 2.6).

    Cancellation-free; tends to delta/R for small |delta| and to eq. (3) for R = 0.
    """
    if K == 0.0 or delta == 0.0:
        return 0.0
    k2 = K * K
    ad = abs(delta)
    q = 2.0 * k2 * ad / (k2 * R + np.sqrt(k2 * k2 * R * R + 4.0 * k2 * ad))
    return q if delta > 0.0 else -q
