"""The plots drawn by a worker process, started when a lockstep run starts (by ``clutch-bench
run`` before its own imports: :mod:`bench.prestart`).

Importing matplotlib and drawing the first figure (fonts, caches) cost about as much CPU as a
demo run's whole tick loop. A worker process started with the run does that on another core
while the run goes, then waits; at the end it gets the plot data (:meth:`PlotData.to_request`,
one JSON line on its stdin: the spill file by name), draws and answers with the paths it wrote
(one JSON line on its stdout, with its own peak memory). It draws with a fork of itself on a
second core (already warm: each draws every other plot), since the run waits for its plots. Realtime runs do not start one (its start-up would compete with
the nodes' deadlines); they, ``clutch-bench report`` and any run whose worker is not there or
fails draw in their own process, with the same :func:`bench.plots.write_plots`.

    python -m bench.plot_worker    # the worker's side: warm up, then serve one request
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
from pathlib import Path

from bench import prestart
from bench.plot_data import PlotData

log = logging.getLogger(__name__)
ANSWER_TIMEOUT_S = 300.0
#: processes that draw one run's plots together (forks of the warmed-up worker): one per core, at most
DRAWING_PROCESSES = 2


class PlotWorker:
    """The run's side of the worker: :meth:`start`, then :meth:`draw` once (or :meth:`stop`)."""

    def __init__(self, process: subprocess.Popen):
        self._process = process
        self._sent = False  #: the request is on its way (:meth:`send`)
        self.peak_mb: float | None = None  #: the worker's own peak RSS (VmHWM), once it has answered

    @classmethod
    def start(cls) -> "PlotWorker | None":
        """A worker process warming up (the one the CLI started ahead, :mod:`bench.prestart`, when there
        is one); None (plots drawn in this process) when it cannot be started."""
        process = prestart.take(prestart.PLOTS)
        if process is None:
            try:
                process = prestart.spawn(prestart.PLOTS)
            except OSError as exc:
                log.warning("no plot worker (%s): the plots are drawn after the run", exc)
                return None
        return cls(process)

    def send(self, run_dir: Path, metrics: dict, data: PlotData) -> None:
        """Have the worker start drawing (:meth:`draw` collects the plots): the request is one line."""
        request = {"run_dir": str(run_dir), "metrics": _plot_metrics(metrics), "data": data.to_request()}
        try:
            self._process.stdin.write(json.dumps(request) + "\n")
            self._process.stdin.flush()
        except OSError as exc:  # the worker is gone: draw() says so and the plots are drawn here
            log.debug("the plot worker did not take the request: %s", exc)
        self._sent = True

    def draw(self, run_dir: Path, metrics: dict, data: PlotData) -> list[Path] | None:
        """The plots of the run, drawn by the worker (asked now unless :meth:`send` did); None when it
        failed (draw them here then)."""
        if not self._sent:
            self.send(run_dir, metrics, data)
        try:
            out, err = self._process.communicate(timeout=ANSWER_TIMEOUT_S)
        except (OSError, subprocess.TimeoutExpired) as exc:
            self.stop()
            log.warning("the plot worker did not answer (%s): drawing the plots here", exc)
            return None
        lines = [line for line in out.splitlines() if line.strip()]
        if self._process.returncode != 0 or not lines:
            log.warning("the plot worker failed (exit %s): %s; drawing the plots here", self._process.returncode,
                        err.strip()[-500:] or "no answer")
            return None
        answer = json.loads(lines[-1])
        self.peak_mb = answer.get("peak_mb")
        return [Path(p) for p in answer["paths"]]

    def stop(self) -> None:
        """End the worker without a request (a run that writes no report)."""
        if self._process.poll() is None:
            self._process.kill()
        self._process.wait()


def _plot_metrics(metrics: dict) -> dict:
    """What of the metrics the plots use (titles, the log's start, absent quantities)."""
    keys = ("index", "kind", "T", "t_request", "rms_error", "not_available")
    return {"t_start": metrics["t_start"], "catalogue": {"absent": metrics.get("catalogue", {}).get("absent", [])},
            "shifts": [{k: s[k] for k in keys if k in s} for s in metrics["shifts"]]}


def serve() -> None:
    """The worker: import and warm up matplotlib, then draw what the one request on stdin asks."""
    import signal

    # Ctrl-C reaches the whole process group: the run handles it (an interrupted run still gets its
    # plots); a run that is killed closes this worker's stdin, which ends it
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from bench.plots import plot_order, warm_up

    warm_up()
    request = sys.stdin.readline()
    if not request.strip():
        return  # the run ended without a report
    request = json.loads(request)
    parts = min(DRAWING_PROCESSES, os.cpu_count() or 1)
    helpers = [_draw_forked(request, (k, parts)) for k in range(1, parts)]
    paths = _draw(request, (0, parts))
    for k, helper in enumerate(helpers, start=1):
        drawn = _collect(helper)
        paths += drawn if drawn is not None else _draw(request, (k, parts))  # a helper that failed: here
    paths.sort(key=plot_order)
    print(json.dumps({"paths": [str(p) for p in paths], "peak_mb": _peak_mb()}), flush=True)


def _draw(request: dict, part: tuple[int, int]) -> list[Path]:
    from bench.plots import write_plots

    data = PlotData.from_request(request["data"])  # its own spill file handle: a forked one shares the offset
    try:
        return write_plots(Path(request["run_dir"]), request["metrics"], data, part)
    finally:
        data.close()


def _draw_forked(request: dict, part: tuple[int, int]) -> tuple[int, int] | None:
    """A forked copy of this (warmed-up) worker drawing ``part``: (pid, the pipe its answer comes on)."""
    try:
        read_end, write_end = os.pipe()
        pid = os.fork()
    except OSError:
        return None
    if pid:
        os.close(write_end)
        return pid, read_end
    code = 1
    try:
        os.close(read_end)
        with os.fdopen(write_end, "w") as answer:
            answer.write(json.dumps([str(p) for p in _draw(request, part)]))
        code = 0
    finally:
        os._exit(code)


def _collect(helper: tuple[int, int] | None) -> list[Path] | None:
    """The paths a forked helper drew; None when it failed."""
    if helper is None:
        return None
    pid, read_end = helper
    with os.fdopen(read_end) as answer:
        text = answer.read()
    _, status = os.waitpid(pid, 0)
    if status != 0 or not text:
        return None
    return [Path(p) for p in json.loads(text)]


def _peak_mb() -> float | None:
    """This process's peak RSS since its exec (``VmHWM``; ``ru_maxrss`` would count the fork's copy of the run)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return None


if __name__ == "__main__":
    from bench.entry import exit_without_teardown

    serve()
    # The plots are written and the answer sent: the interpreter's teardown (0.1-0.3 s with
    # matplotlib loaded), which the run would wait for (it reads this process's pipes to their end), is skipped.
    exit_without_teardown(0)
