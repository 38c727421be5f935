"""The MF4 writer's child process, started by the CLI's ``run`` before its own imports.

A lockstep demo run is over about 0.4 s after its nodes are built, and the command then waited
for the child that writes ``bus.mf4`` (:mod:`bench.mf4_process`): started with the run, it was
still importing asammdf and pandas (about a second) when the run ended. Started here, before the
CLI imports its commands (about a second as well), its imports take the other core while this
process's take one. This module imports nothing but the standard library's ``subprocess``, so
the child starts within milliseconds of the command line.

A child nobody takes reads the end of its stdin when this process ends, and writes nothing.
"""

from __future__ import annotations

import logging
import subprocess
import sys

log = logging.getLogger(__name__)

#: the commands whose runs write bus.mf4 through the child (bench.commands.run_cmd: mf4_process=True)
COMMANDS = frozenset({"run"})
_HELP = frozenset({"-h", "--help"})

_waiting: subprocess.Popen | None = None  #: the child started here, until a writer takes it


def for_command_line(argv: list[str]) -> None:
    """Start the child when the command line runs a scenario (not for ``--help``)."""
    command = next((word for word in argv if not word.startswith("-")), None)  # as bench.cli finds it
    if command in COMMANDS and not _HELP.intersection(argv):
        start()


def start() -> None:
    """Start the MF4 child now (once), for :func:`take`."""
    global _waiting
    if _waiting is None:
        try:
            _waiting = spawn()
        except OSError as exc:  # the run starts its own then, and says so if it cannot either
            log.debug("no MF4 process started ahead of the run: %s", exc)


def take() -> subprocess.Popen | None:
    """The child :func:`start` started, still alive; None when there is none (start one then)."""
    global _waiting
    process, _waiting = _waiting, None
    if process is not None and process.poll() is not None:
        log.debug("the MF4 process started ahead of the run ended (exit %s): %s", process.returncode,
                  process.communicate()[1].decode(errors="replace").strip()[-500:])
        return None
    return process


def spawn() -> subprocess.Popen:
    """A new MF4 child (``python -m bench.mf4_process``), its pipes to this process."""
    return subprocess.Popen([sys.executable, "-m", "bench.mf4_process"], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
