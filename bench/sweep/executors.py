"""Where the points run: in this process, on a local process pool, or on a Dask cluster.

Every executor has ``submit(fn, arg) -> future`` (``concurrent.futures`` or Dask futures),
``as_completed(futures)``, ``cancel(futures)``, ``close()``, a ``description`` for the log, and
``workers`` and ``max_chunk`` (points per task) for the runner.

* ``SerialExecutor``: the points in this process, one after the other (tests, --workers 1).
* ``PoolExecutor``: a ``ProcessPoolExecutor`` over the local cores. Its workers are forked from
  this process after the compiled kernels have been loaded (``warm_up``), so none compiles or
  loads anything again; they ignore SIGINT, so Ctrl-C reaches only the sweep, which cancels.
* ``DaskExecutor``: ``dask.distributed``. ``--dask tcp://host:port`` (or tls://) connects a
  ``Client`` to a running scheduler with the security settings of Dask's own configuration
  (``distributed.comm.tls.*``: certificates, ``require-encryption``); nothing is opened here.
  ``--dask local`` starts a ``LocalCluster`` whose scheduler and workers listen on 127.0.0.1
  only, with no dashboard, and says so. Dask is an optional extra (``pip install .[dask]``).
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import multiprocessing
import os
import signal
from typing import Any, Callable, Iterable

from hil_common.errors import ConfigError


_BLAS_LIMIT = None


def one_blas_thread() -> None:
    """Keep BLAS (numpy's OpenBLAS, under the line's discretisation) to one thread in this process.

    A point's own matrices are tiny (each mode's 2x2 block): BLAS threads only spin,
    and in forked workers or beside other busy processes they made each point 5-20x slower.
    The parallelism of a sweep is its points.
    """
    global _BLAS_LIMIT
    if _BLAS_LIMIT is None:
        from threadpoolctl import threadpool_limits

        _BLAS_LIMIT = threadpool_limits(limits=1, user_api="blas")


def warm_up() -> None:
    """Load every compiled kernel a point needs (from numba's cache) by running one short point."""
    from bench.sweep.point import run_point

    one_blas_thread()
    run_point({"pipeline": "short-rigid", "Ts": 1e-3, "T": 0.05, "quantise": True})


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class _Deferred:
    """A point that runs in this process when the sweep asks for its result."""

    def __init__(self, fn: Callable, arg: Any):
        self.fn, self.arg, self.cancelled = fn, arg, False

    def result(self):
        return self.fn(self.arg)


class SerialExecutor:
    description = "serial (this process)"
    workers = 1
    max_chunk = 1  #: points per task (an interrupted task loses its points)

    def submit(self, fn: Callable, arg: Any) -> _Deferred:
        return _Deferred(fn, arg)

    def as_completed(self, futures: Iterable[_Deferred]):
        return (f for f in list(futures) if not f.cancelled)

    def cancel(self, futures) -> None:
        for f in futures:
            f.cancelled = True

    def close(self) -> None:
        pass


class PoolExecutor:
    """Local worker processes, forked after the kernels are loaded."""

    max_chunk = 4

    def __init__(self, workers: int | None = None):
        self.workers = workers or os.cpu_count() or 1
        warm_up()
        context = multiprocessing.get_context("fork")
        self._pool = cf.ProcessPoolExecutor(self.workers, mp_context=context, initializer=_ignore_sigint)
        self.description = f"local process pool, {self.workers} worker processes (forked after warm-up)"

    def submit(self, fn: Callable, arg: Any) -> cf.Future:
        return self._pool.submit(fn, arg)

    def as_completed(self, futures):
        return cf.as_completed(futures)

    def cancel(self, futures) -> None:
        for f in futures:
            f.cancel()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor:
    """A dask.distributed Client: to a given scheduler, or to a LocalCluster on loopback."""

    max_chunk = 16  #: a Dask task costs about a millisecond of scheduling: send points in chunks

    def __init__(self, address: str, workers: int | None = None, announce: Callable[[str], None] = print):
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError as exc:
            raise ConfigError("--dask: dask.distributed is not installed; install the extra: "
                              "pip install 'clutch-hil-bench[dask]'") from exc
        import dask

        self._cluster = None
        if logging.getLogger().getEffectiveLevel() > logging.INFO:  # -v shows Dask's own INFO lines
            logging.getLogger("distributed").setLevel(logging.WARNING)
            dask.config.set({"logging.distributed": "warning"})
            os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "warning")  # the processes a LocalCluster spawns
        if address == "local":
            n = workers or os.cpu_count() or 1
            # scheduler, nannies, workers and the scheduler's HTTP endpoint (health, metrics; no dashboard)
            # all listen on 127.0.0.1, on ports the system picks
            self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                         scheduler_port=0, dashboard_address=None, worker_dashboard_address=None,
                                         silence_logs=logging.WARNING,
                                         scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"})
            self._client = Client(self._cluster)
            self.workers = n
            self.description = (f"Dask LocalCluster on loopback only (scheduler {self._cluster.scheduler_address}, "
                                f"{n} worker processes, every port on 127.0.0.1, no dashboard)")
            announce(f"started a {self.description}")
        else:
            if "://" not in address:
                raise ConfigError(f"--dask: expected 'local' or a scheduler address such as tcp://host:8786, "
                                  f"got {address!r}")
            try:
                self._client = Client(address, timeout="10s")  # security: Dask's own configuration
                self.workers = len(self._client.scheduler_info().get("workers", {})) or 1
            except (OSError, TimeoutError, ValueError, RuntimeError) as exc:  # unreachable, refused, not a scheduler
                raise ConfigError(f"--dask: cannot reach the scheduler at {address}: {exc!r}") from exc
            self.description = f"Dask scheduler {address}, {self.workers} workers"
        self._client.run(warm_up)

    def submit(self, fn: Callable, arg: Any):
        return self._client.submit(fn, arg, pure=False)

    def as_completed(self, futures):
        from dask.distributed import as_completed

        return as_completed(futures)

    def cancel(self, futures) -> None:
        self._client.cancel(list(futures))

    def close(self) -> None:
        self._client.close()  # first: a cluster closed under a connected client makes its nannies log errors
        if self._cluster is not None:
            self._cluster.close()


def make_executor(dask: str | None, workers: int | None, announce: Callable[[str], None] = print):
    """The executor the command line asks for."""
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers: expected an integer >= 1, got {workers}")
    if dask:
        return DaskExecutor(dask, workers, announce)
    if workers == 1:
        warm_up()
        return SerialExecutor()
    return PoolExecutor(workers)
