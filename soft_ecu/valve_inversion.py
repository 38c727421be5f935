"""Valve inversion (docs/model.md 7.4): reference flow q* -> current reference i*.

    p1_est given (= p2 + Rl q*, computed by the caller)
    q* > +q_eps:   Delta = max(ps - p1_est, Delta_min), a = q*/(Kq sqrt(Delta))
                   a >= Af_max -> i* = i_max (saturated), else xv* = Af^-1(a) on (xvf, xv_max]
    q* < -q_eps:   Delta = max(p1_est - p0, Delta_min), a = -q*/(Kq sqrt(Delta))
                   a >= Ad_max -> i* = 0 (saturated), else xv* = Ad^-1(a) on [0, xvd)
    |q*| <= q_eps: i* = (id + if)/2 (dead-zone centre)
    i* = (k xv* + F0)/Kf (eq. 9), then clamp(0, i_max) (a clamp also counts as saturation)

Kq = Cd sqrt(2/rho). The inverse of a piecewise-linear table is piecewise linear, found by
walking the table. ``invert_flow`` is the one compiled implementation: the control kernel calls
it every sample and :class:`ValveInverter` wraps it for tests and design checks. Its constants
and tables sit in the controller's packed arrays (``soft_ecu.control_layout``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from clutch_physics.tables import interp_clamped
from soft_ecu import control_layout as L
from soft_ecu.design_model import DesignModel

DELTA_MIN = 5e4  #: minimum pressure drop used in the inversion [Pa]
Q_EPS = 1e-9  #: dead-zone flow threshold [m^3/s]


class TableBuilder:
    """Collects tables into one flat array and hands out their offsets."""

    def __init__(self) -> None:
        self._parts: list[np.ndarray] = []
        self._size = 0

    def add(self, *columns) -> int:
        """Append the columns one after the other; return the offset of the first."""
        off = self._size
        for col in columns:
            arr = np.asarray(col, dtype=np.float64).ravel()
            self._parts.append(arr)
            self._size += arr.size
        return off

    def array(self) -> np.ndarray:
        return np.concatenate(self._parts) if self._parts else np.zeros(0)


def check_inversion_parameters(delta_min: float, q_eps: float, p0: float) -> None:
    """ValueError naming the parameter unless Delta_min, q_eps > 0 and p0 finite."""
    for name, val in (("delta_min", delta_min), ("q_eps", q_eps)):
        if not (math.isfinite(val) and val > 0):
            raise ValueError(f"`{name}` must be positive and finite, got {val!r}.")
    if not math.isfinite(p0):
        raise ValueError(f"`p0` must be finite, got {p0!r}.")


def pack_inversion(design: DesignModel, delta_min: float, q_eps: float, p0: float, p: np.ndarray,
                   tables: TableBuilder) -> None:
    """Write the inversion's constants into ``p`` and its restricted area tables into ``tables``.

    The tables are restricted to the active ranges (xvf, xv_max] and [0, xvd), so that the inverse
    never lands in the dead zone, whatever the table's own breakpoints.

    Raises:
        ValueError: a bad parameter, or no opening on an active range.
    """
    check_inversion_parameters(delta_min, q_eps, p0)
    af_x, af_y = _restrict(design.Af_table, design.xvf, design.xv_max)
    ad_x, ad_y = _restrict(design.Ad_table, 0.0, design.xvd)
    if af_y[-1] <= 0 or ad_y[0] <= 0:
        raise ValueError("`Af_table`/`Ad_table` have no opening on the active range of the valve.")
    p[L.P_KQ], p[L.P_P0], p[L.P_DELTA_MIN], p[L.P_Q_EPS] = design.Kq, float(p0), float(delta_min), float(q_eps)
    p[L.P_I_MAX], p[L.P_I_REST] = design.i_max, design.i_rest
    p[L.P_XV_REST], p[L.P_XV_MAX] = 0.5 * (design.xvd + design.xvf), design.xv_max
    p[L.P_K], p[L.P_F0], p[L.P_KF] = design.k, design.F0, design.Kf
    p[L.P_AF_OFF], p[L.P_AF_N] = tables.add(af_x, af_y), len(af_x)
    p[L.P_AD_OFF], p[L.P_AD_N] = tables.add(ad_x, ad_y), len(ad_x)


@njit(cache=True)
def invert_flow(q_ref, p1_est, ps, p, tab):
    """Return (i*, saturated, xv*) for the flow q_ref at line-inlet pressure p1_est and supply ps."""
    if q_ref > p[L.P_Q_EPS]:
        delta = ps - p1_est
        if delta < p[L.P_DELTA_MIN]:
            delta = p[L.P_DELTA_MIN]
        a = q_ref / (p[L.P_KQ] * math.sqrt(delta))
        off = int(p[L.P_AF_OFF])
        n = int(p[L.P_AF_N])
        if a >= tab[off + 2 * n - 1]:
            return p[L.P_I_MAX], True, p[L.P_XV_MAX]
        if a <= tab[off + n]:  # only if Af(xvf) > 0: open at the edge of the dead zone
            xv = tab[off]
        else:
            j = 0
            while tab[off + n + j + 1] <= a:  # first segment with ys[j] <= a < ys[j+1]
                j += 1
            y0 = tab[off + n + j]
            xv = tab[off + j] + (a - y0) * (tab[off + j + 1] - tab[off + j]) / (tab[off + n + j + 1] - y0)
    elif q_ref < -p[L.P_Q_EPS]:
        delta = p1_est - p[L.P_P0]
        if delta < p[L.P_DELTA_MIN]:
            delta = p[L.P_DELTA_MIN]
        a = -q_ref / (p[L.P_KQ] * math.sqrt(delta))
        off = int(p[L.P_AD_OFF])
        n = int(p[L.P_AD_N])
        if a >= tab[off + n]:
            return 0.0, True, 0.0
        if a <= tab[off + 2 * n - 1]:  # only if Ad(xvd) > 0
            xv = tab[off + n - 1]
        else:
            j = n - 2
            while tab[off + n + j] < a:  # last segment with ys[j] >= a > ys[j+1]
                j -= 1
            y0 = tab[off + n + j]
            xv = tab[off + j] + (y0 - a) * (tab[off + j + 1] - tab[off + j]) / (y0 - tab[off + n + j + 1])
    else:
        return p[L.P_I_REST], False, p[L.P_XV_REST]
    i = (p[L.P_K] * xv + p[L.P_F0]) / p[L.P_KF]
    if i < 0.0:
        return 0.0, True, xv
    if i > p[L.P_I_MAX]:
        return p[L.P_I_MAX], True, xv
    return i, False, xv


class ValveInverter:
    """The inverse of the flow law (10) of a `DesignModel`, on its own packed arrays.

    Args:
        design: the ECU's model.
        delta_min: minimum pressure drop used in the inversion [Pa].
        q_eps: dead-zone flow threshold [m^3/s].
        p0: tank pressure [Pa].
    """

    def __init__(self, design: DesignModel, *, delta_min: float = DELTA_MIN, q_eps: float = Q_EPS,
                 p0: float = 0.0) -> None:
        self.design = design
        self._p = np.zeros(L.N_COMMON)
        tables = TableBuilder()
        pack_inversion(design, delta_min, q_eps, p0, self._p, tables)
        self._tab = tables.array()
        self.Kq = design.Kq
        self.delta_min, self.q_eps, self.p0 = float(delta_min), float(q_eps), float(p0)
        self.i_max, self.i_rest = design.i_max, design.i_rest
        self.af_max = float(self._tab[int(self._p[L.P_AF_OFF]) + 2 * int(self._p[L.P_AF_N]) - 1])
        self.ad_max = float(self._tab[int(self._p[L.P_AD_OFF]) + int(self._p[L.P_AD_N])])
        self.xv = 0.5 * (design.xvd + design.xvf)  #: spool reference of the last call [m]

    def invert(self, q_ref: float, p1_est: float, ps: float) -> tuple[float, bool]:
        """Return (i*, saturated) for the flow `q_ref` at line-inlet pressure `p1_est` and supply `ps`."""
        i, saturated, self.xv = invert_flow(float(q_ref), float(p1_est), float(ps), self._p, self._tab)
        return i, saturated

    def flow(self, i: float, p1: float, ps: float) -> float:
        """Forward reduced flow law (10) at line-inlet pressure p1 (for tests and the reduced model)."""
        d = self.design
        xv = (d.Kf * i - d.F0) / d.k
        if xv > d.xvf:
            dp = ps - p1
            return _sgn(dp) * math.sqrt(abs(dp)) * self.Kq * _area(d.Af_table, xv)
        if xv < d.xvd:
            dp = p1 - self.p0
            return -_sgn(dp) * math.sqrt(abs(dp)) * self.Kq * _area(d.Ad_table, xv)
        return 0.0


def _sgn(u: float) -> float:
    return 1.0 if u > 0.0 else (-1.0 if u < 0.0 else 0.0)


def _area(table, xv: float) -> float:
    return interp_clamped(table[0], table[1], xv)


def _restrict(table, lo: float, hi: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Breakpoints of the clamped table on [lo, hi], including both ends."""
    xs, ys = table
    pts = [lo] + [x for x in xs if lo < x < hi] + [hi]
    vals = [interp_clamped(xs, ys, x) for x in pts]
    return tuple(pts), tuple(vals)
