"""The run's helper processes, started by the CLI's ``run`` before its own imports.

A lockstep demo run is over about 0.4 s after its nodes are built, and the command then waited for
its two helpers, each started with the run: the child that writes ``bus.mf4``
(:mod:`bench.mf4_process`), still importing asammdf and pandas (about a second), and the plot
worker (:mod:`bench.plot_worker`), still importing and warming up matplotlib. Started here,
before the CLI imports its commands (about a second as well), their imports take the other core
while this process's take one. This module imports nothing but the standard library's
``subprocess``, so the helpers start within milliseconds of the command line.

:meth:`bench.mf4_process.MF4Process.start` and :meth:`bench.plot_worker.PlotWorker.start` take
the helper waiting here, or start their own. A helper nobody takes reads the end of its stdin when
this process ends, and writes nothing; a realtime run ends the plot worker at once
(:func:`discard`: it draws its plots itself, after the loop).
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys

log = logging.getLogger(__name__)

MF4, PLOTS = "mf4", "plots"
#: each helper: its module (run with ``python -m``), and whether its pipes carry text
HELPERS = {MF4: ("bench.mf4_process", False), PLOTS: ("bench.plot_worker", True)}
#: the commands whose runs use the helpers (bench.commands.run_cmd: mf4_process=True, a plot worker in lockstep)
COMMANDS = frozenset({"run"})
HELP_OPTIONS = frozenset({"-h", "--help"})
#: how much lower the helpers' priority is than the run's (nice). The run's own process is what the
#: command waits for: its imports, set-up and loop on one core, the helpers' imports (as long again)
#: beside it. At the same priority the three share the two cores and the run gets about two thirds
#: of one; below it, the run keeps its core and the helpers take the other and whatever the run
#: leaves (it waits for them only at the end). Demo command, median of 10 alternating: 2.52 -> 2.11 s.
HELPER_NICENESS = 10

_waiting: dict[str, subprocess.Popen] = {}  #: the helpers started here, until a run takes them


def command_of(argv: list[str]) -> str | None:
    """The subcommand of a command line as bench.cli finds it (its global options take no value), before argparse."""
    return next((word for word in argv if not word.startswith("-")), None)


def for_command_line(argv: list[str]) -> None:
    """Start the helpers when the command line runs a scenario (not for ``--help``; no plot worker
    for ``--clock realtime``)."""
    if command_of(argv) not in COMMANDS or HELP_OPTIONS.intersection(argv):
        return
    start(MF4)
    if not _realtime(argv):
        start(PLOTS)


def _realtime(argv: list[str]) -> bool:
    """A hint only, before argparse has run: a realtime run that this misses (an abbreviated option, a
    scenario whose file says ``clock = "realtime"``) ends the plot worker before its loop starts."""
    return "--clock=realtime" in argv or any(a == "--clock" and b == "realtime" for a, b in zip(argv, argv[1:]))


def start(kind: str) -> None:
    """Start helper ``kind`` now (once), for :func:`take`."""
    if kind not in _waiting:
        try:
            _waiting[kind] = spawn(kind)
        except OSError as exc:  # the run starts its own then, and says so if it cannot either
            log.debug("no %s helper started ahead of the run: %s", kind, exc)


def take(kind: str) -> subprocess.Popen | None:
    """The helper :func:`start` started, still alive; None when there is none (start one then)."""
    process = _waiting.pop(kind, None)
    if process is not None and process.poll() is not None:
        err = process.communicate()[1]
        err = err.decode(errors="replace") if isinstance(err, bytes) else err
        log.debug("the %s helper started ahead of the run ended (exit %s): %s", kind, process.returncode,
                  err.strip()[-500:])
        return None
    return process


def discard(kind: str) -> None:
    """End helper ``kind`` if one is waiting (a run that does not use it)."""
    process = _waiting.pop(kind, None)
    if process is not None:
        process.kill()
        process.communicate()


def spawn(kind: str) -> subprocess.Popen:
    """A new helper ``kind`` (``python -m`` its module), its pipes to this process, at a lower
    priority (:data:`HELPER_NICENESS`)."""
    module, text = HELPERS[kind]
    process = subprocess.Popen([sys.executable, "-m", module], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=text)
    try:
        os.setpriority(os.PRIO_PROCESS, process.pid, os.getpriority(os.PRIO_PROCESS, 0) + HELPER_NICENESS)
    except OSError as exc:  # (a platform without it, or a policy that refuses): the helper runs as it is
        log.debug("the %s helper keeps this process's priority: %s", kind, exc)
    return process
