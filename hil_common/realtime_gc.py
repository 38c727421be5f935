"""Keep the garbage collector's full collections out of a realtime loop.

A generation-2 collection of this interpreter's heap (numpy, scipy, numba, cantools loaded)
pauses every thread for 15-70 ms, longer than the ECU's sensor timeout. During a realtime run
the collector is frozen and disabled (reference counting still frees everything without
cycles, which is all a run allocates per frame) and re-enabled afterwards.
"""

from __future__ import annotations

import contextlib
import gc


@contextlib.contextmanager
def no_gc_pauses():
    was_enabled = gc.isenabled()
    gc.collect()
    gc.freeze()  # what exists now is never scanned again
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()
        gc.unfreeze()
