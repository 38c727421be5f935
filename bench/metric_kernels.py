"""Compiled loops of the run's figures (:mod:`bench.metric_stream`): the per-frame recurrences a
chunk of frames runs through, with the arithmetic of the frame-by-frame Python, step for step, so
the figures are the same bit for bit whichever way a run is fed (``tests/bench/test_metric_stream.py``).

Imported by an accumulator made ``compiled`` (a lockstep run's with its nodes in-process), and by no other.
"""

from __future__ import annotations

from numba import njit

#: the layout of a message's cycle figures as :func:`cycle_stats_many` takes them
(N, FIRST, LAST, TIMEOUTS, MEAN, M2, DT_MIN, DT_MAX) = range(8)


@njit(cache=True, nogil=True)
def cycle_stats_many(ts, acc, limit):  # pragma: no cover - compiled
    """:meth:`bench.metric_stream.MessageStats.add` on each time of ``ts`` in turn: the count, first and
    last time, the intervals longer than ``limit`` and Welford's mean and sum of squares of the
    intervals, their min and max, in ``acc`` (indices above)."""
    n, first, last, timeouts = acc[N], acc[FIRST], acc[LAST], acc[TIMEOUTS]
    mean, m2, dt_min, dt_max = acc[MEAN], acc[M2], acc[DT_MIN], acc[DT_MAX]
    for t in ts:
        if n:
            dt = t - last
            if dt > limit:
                timeouts += 1.0
            delta = dt - mean
            mean += delta / n
            m2 += delta * (dt - mean)
            if dt < dt_min:
                dt_min = dt
            if dt > dt_max:
                dt_max = dt
        else:
            first = t
        last = t
        n += 1.0
    acc[N], acc[FIRST], acc[LAST], acc[TIMEOUTS] = n, first, last, timeouts
    acc[MEAN], acc[M2], acc[DT_MIN], acc[DT_MAX] = mean, m2, dt_min, dt_max


def warm_up() -> None:
    """Compile :func:`cycle_stats_many`, or load it from numba's cache (a few milliseconds), now
    rather than at a run's first chunk, inside its tick loop."""
    import numpy as np

    cycle_stats_many(np.zeros(1), np.zeros(8), 1.0)
