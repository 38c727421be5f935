"""The compiled per-sample step of the soft ECU's diagnostics (soft_ecu.diagnostics).

One call per control sample, no allocation: the filters and counters live in a state vector
(``S_*``), the sample-time constants, the thresholds of :mod:`soft_ecu.diagnostics` and the
fault codes in a parameter vector (``PARAMS``), so that the compiled code is cached once.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: the demands of this many samples before the present one are kept: a coil current reading may be
#: that many samples older than the demand in force (a sensor frame that crossed the bus after the
#: sample instant, a sample without a fresh frame, a plant or bus that fell behind for a moment)
DEMANDS_KEPT = 3
# state vector: S_DEMAND_PREV.. holds the kept demands, the latest first
S_X_PREV, S_V, S_DI, S_N_X, S_N_P2, S_N_PS, S_N_I, S_N_SPRING, S_N_TRACK, S_N_CURRENT, S_DEMAND_PREV = range(11)
N_STATE = S_DEMAND_PREV + DEMANDS_KEPT
# parameter vector: the sample-time constants, the thresholds and the codes (soft_ecu.diagnostics)
PARAMS = ("TS", "A", "B", "AV", "AI", "N_PLAUS", "N_TRACK", "N_CURRENT", "JUMP", "X_TOP",
          "POSITION_MIN_M", "POSITION_MAX_M", "P2_MIN_PA", "P2_ABOVE_PS_PA", "SUPPLY_HIGH_PA", "CURRENT_MIN_A",
          "CURRENT_MAX_A", "RANGE_SAMPLES", "SPRING_MARGIN_N", "STOP_ZONE_M", "TRACKING_PA", "CURRENT_ERROR_A",
          "POSITION_RANGE", "CHAMBER_PRESSURE_RANGE", "POSITION_RATE", "POSITION_PRESSURE_IMPLAUSIBLE",
          "PRESSURE_TRACKING", "CURRENT_MISMATCH", "SUPPLY_HIGH", "CURRENT_RANGE")
(P_TS, P_A, P_B, P_AV, P_AI, P_N_PLAUS, P_N_TRACK, P_N_CURRENT, P_JUMP, P_X_TOP, P_X_MIN, P_X_MAX, P_P2_MIN,
 P_P2_ABOVE, P_PS_HIGH, P_I_MIN, P_I_MAX, P_N_RANGE, P_MARGIN, P_STOP, P_TRACKING, P_I_ERR, K_X, K_P2, K_RATE,
 K_SPRING, K_TRACK, K_CURRENT, K_PS_HIGH, K_I_RANGE) = range(len(PARAMS))
N_PARAMS = len(PARAMS)


def new_state() -> np.ndarray:
    """A state vector at rest (no previous sample)."""
    st = np.zeros(N_STATE)
    st[S_X_PREV] = np.nan
    st[S_DEMAND_PREV:] = np.nan
    return st


@njit(cache=True, nogil=True)
def step(st, prm, tab, x, p2, ps, i, i_demand, p2_ref, controlling):
    """One sample's checks (``tab``: the spring table's rows x, f0, fc); returns the code of a
    DRIVER_OFF diagnostic that holds plus 256 times that of a non-latched one (0: none holds)."""
    xs, f0s, fcs = tab[0], tab[1], tab[2]
    fault = 0
    n_range = prm[P_N_RANGE]
    st[S_N_X] = st[S_N_X] + 1.0 if not prm[P_X_MIN] <= x <= prm[P_X_MAX] else 0.0
    st[S_N_P2] = st[S_N_P2] + 1.0 if not prm[P_P2_MIN] <= p2 <= ps + prm[P_P2_ABOVE] else 0.0
    st[S_N_PS] = st[S_N_PS] + 1.0 if ps > prm[P_PS_HIGH] else 0.0
    i_bad = i == i and not prm[P_I_MIN] <= i <= prm[P_I_MAX]
    st[S_N_I] = st[S_N_I] + 1.0 if i_bad else 0.0
    if st[S_N_X] >= n_range:
        fault = int(prm[K_X])
    elif st[S_N_P2] >= n_range:
        fault = int(prm[K_P2])
    x_prev = st[S_X_PREV]
    st[S_X_PREV] = x
    if x_prev == x_prev:
        dx = x - x_prev
        if fault == 0 and abs(dx) > prm[P_JUMP]:
            fault = int(prm[K_RATE])
        st[S_V] += prm[P_AV] * (dx / prm[P_TS] - st[S_V])
    if controlling:
        # the piston's force balance A p2 = f(x, v) + b v, f within [fc(x), f0(x)] (docs/model.md 2.7)
        n = xs.size
        j = np.searchsorted(xs, x, side="right") - 1
        j = min(max(j, 0), n - 2)
        u = min(max((x - xs[j]) / (xs[j + 1] - xs[j]), 0.0), 1.0)
        f0 = f0s[j] + u * (f0s[j + 1] - f0s[j])
        fc = fcs[j] + u * (fcs[j + 1] - fcs[j])
        net = prm[P_A] * p2 - prm[P_B] * st[S_V]
        margin, stop = prm[P_MARGIN], prm[P_STOP]
        out = (net > f0 + margin and x < prm[P_X_TOP] - stop) or (net < fc - margin and x > stop)
        st[S_N_SPRING] = st[S_N_SPRING] + 1.0 if out else 0.0
        if fault == 0 and st[S_N_SPRING] >= prm[P_N_PLAUS]:
            fault = int(prm[K_SPRING])
        st[S_N_TRACK] = st[S_N_TRACK] + 1.0 if abs(p2 - p2_ref) > prm[P_TRACKING] else 0.0
        if fault == 0 and st[S_N_TRACK] >= prm[P_N_TRACK]:
            fault = int(prm[K_TRACK])
        if i == i and st[S_N_I] == 0.0:  # a reading out of range is CURRENT_RANGE's, not the coil's
            # the reading may be older than the demand in force (DEMANDS_KEPT): the nearest of the
            # demands of the present and the kept samples counts
            error = i - i_demand
            for k in range(S_DEMAND_PREV, S_DEMAND_PREV + DEMANDS_KEPT):
                previous = st[k]
                if previous == previous and abs(i - previous) < abs(error):
                    error = i - previous
            st[S_DI] += prm[P_AI] * (error - st[S_DI])
            st[S_N_CURRENT] = st[S_N_CURRENT] + 1.0 if abs(st[S_DI]) > prm[P_I_ERR] else 0.0
            if fault == 0 and st[S_N_CURRENT] >= prm[P_N_CURRENT]:
                fault = int(prm[K_CURRENT])
    else:
        st[S_N_SPRING] = st[S_N_TRACK] = st[S_N_CURRENT] = 0.0
        st[S_DI] = 0.0
    # a demand sent with the driver off drove no current: a reading older than the re-enable (the
    # plant's frame left before the command came) is compared with 0 A, not with that demand
    for k in range(S_DEMAND_PREV + DEMANDS_KEPT - 1, S_DEMAND_PREV, -1):
        st[k] = st[k - 1]
    st[S_DEMAND_PREV] = i_demand if controlling else 0.0
    if st[S_N_PS] >= n_range:
        return fault + 256 * int(prm[K_PS_HIGH])
    if st[S_N_I] >= n_range:
        return fault + 256 * int(prm[K_I_RANGE])
    return fault
