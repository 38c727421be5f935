"""Valve inversion (MODEL.md 7.4): reference flow q* -> current reference i*.

    p1_est given (= p2 + Rl q*, computed by the caller)
    q* > +q_eps:   Delta = max(ps - p1_est, Delta_min), a = q*/(Kq sqrt(Delta))
                   a >= Af_max -> i* = i_max (saturated), else xv* = Af^-1(a) on (xvf, xv_max]
    q* < -q_eps:   Delta = max(p1_est - p0, Delta_min), a = -q*/(Kq sqrt(Delta))
                   a >= Ad_max -> i* = 0 (saturated), else xv* = Ad^-1(a) on [0, xvd)
    |q*| <= q_eps: i* = (id + if)/2 (dead-zone centre)
    i* = (k xv* + F0)/Kf (eq. 9), then clamp(0, i_max) (a clamp also counts as saturation)

Kq = Cd sqrt(2/rho). The inverse of a piecewise-linear table is piecewise
linear, found by walking the table. Only plain float math: this runs every
controller sample.
"""

from __future__ import annotations

import math

from soft_ecu.design_model import DesignModel, interp_clamped

DELTA_MIN = 5e4  #: minimum pressure drop used in the inversion [Pa]
Q_EPS = 1e-9  #: dead-zone flow threshold [m^3/s]


class ValveInverter:
    """Precomputed inverse of the flow law (10) of a `DesignModel`."""

    __slots__ = ("design", "Kq", "delta_min", "q_eps", "p0", "i_max", "i_rest", "_k", "_F0", "_Kf",
                 "_af_x", "_af_y", "_ad_x", "_ad_y", "af_max", "ad_max", "xv")

    def __init__(self, design: DesignModel, *, delta_min: float = DELTA_MIN, q_eps: float = Q_EPS,
                 p0: float = 0.0) -> None:
        for name, val in (("delta_min", delta_min), ("q_eps", q_eps)):
            if not (math.isfinite(val) and val > 0):
                raise ValueError(f"`{name}` must be positive and finite, got {val!r}.")
        if not math.isfinite(p0):
            raise ValueError(f"`p0` must be finite, got {p0!r}.")
        self.design = design
        self.Kq = design.Kq
        self.delta_min = float(delta_min)
        self.q_eps = float(q_eps)
        self.p0 = float(p0)
        self.i_max = design.i_max
        self.i_rest = design.i_rest
        self._k, self._F0, self._Kf = design.k, design.F0, design.Kf
        # Restrict the tables to the active ranges (xvf, xv_max] and [0, xvd) so that the
        # inverse never lands in the dead zone, whatever the table's own breakpoints.
        self._af_x, self._af_y = _restrict(design.Af_table, design.xvf, design.xv_max)
        self._ad_x, self._ad_y = _restrict(design.Ad_table, 0.0, design.xvd)
        self.af_max = self._af_y[-1]
        self.ad_max = self._ad_y[0]
        if self.af_max <= 0 or self.ad_max <= 0:
            raise ValueError("`Af_table`/`Ad_table` have no opening on the active range of the valve.")
        self.xv = 0.5 * (design.xvd + design.xvf)  #: spool reference of the last call [m]

    def invert(self, q_ref: float, p1_est: float, ps: float) -> tuple[float, bool]:
        """Return (i*, saturated) for the flow `q_ref` at line-inlet pressure `p1_est` and supply `ps`."""
        if q_ref > self.q_eps:
            delta = ps - p1_est
            if delta < self.delta_min:
                delta = self.delta_min
            a = q_ref / (self.Kq * math.sqrt(delta))
            if a >= self.af_max:
                self.xv = self.design.xv_max
                return self.i_max, True
            xs, ys = self._af_x, self._af_y
            if a <= ys[0]:  # only if Af(xvf) > 0: open at the edge of the dead zone
                xv = xs[0]
            else:
                j = 0
                while ys[j + 1] <= a:  # first segment with ys[j] <= a < ys[j+1]
                    j += 1
                xv = xs[j] + (a - ys[j]) * (xs[j + 1] - xs[j]) / (ys[j + 1] - ys[j])
        elif q_ref < -self.q_eps:
            delta = p1_est - self.p0
            if delta < self.delta_min:
                delta = self.delta_min
            a = -q_ref / (self.Kq * math.sqrt(delta))
            if a >= self.ad_max:
                self.xv = 0.0
                return 0.0, True
            xs, ys = self._ad_x, self._ad_y
            if a <= ys[-1]:  # only if Ad(xvd) > 0
                xv = xs[-1]
            else:
                j = len(ys) - 2
                while ys[j] < a:  # last segment with ys[j] >= a > ys[j+1]
                    j -= 1
                xv = xs[j] + (ys[j] - a) * (xs[j + 1] - xs[j]) / (ys[j] - ys[j + 1])
        else:
            self.xv = 0.5 * (self.design.xvd + self.design.xvf)
            return self.i_rest, False
        self.xv = xv
        i = (self._k * xv + self._F0) / self._Kf
        if i < 0.0:
            return 0.0, True
        if i > self.i_max:
            return self.i_max, True
        return i, False

    def flow(self, i: float, p1: float, ps: float) -> float:
        """Forward reduced flow law (10) at line-inlet pressure p1 (for tests and the reduced model)."""
        xv = (self._Kf * i - self._F0) / self._k
        d = self.design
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
