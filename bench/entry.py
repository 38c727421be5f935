"""The ``clutch-bench`` console script: a Ctrl-C or SIGTERM while the bench's modules are still
loading sets the same flag as one at any later moment (:mod:`bench.interrupts`), and the command
ends quietly with the signal's status before it starts (:func:`bench.cli.main`); python-can
is imported without its MDF classes where the command does not need them (:mod:`bench.lean_import`),
after a ``run`` has started its MF4 writer's child (:mod:`bench.prestart`);
and the process ends without tearing the interpreter down (:func:`console`)."""

from __future__ import annotations

import atexit
import os
import signal
import sys


def main() -> int:
    try:
        from bench.interrupts import signals_as_flag  # the standard library only
    except KeyboardInterrupt:
        print("clutch-bench: stopped by SIGINT while starting", file=sys.stderr)
        return 128 + signal.SIGINT
    # From here a signal sets the flag the command reads once its modules are loaded (bench.cli.main
    # shares it); it never raises inside an import, where Python can only print it as "Exception
    # ignored" (a KeyboardInterrupt in importlib's module-lock callback) and the import goes on.
    with signals_as_flag():
        from bench import prestart

        prestart.for_command_line(sys.argv[1:])  # first: the child's imports overlap this process's
        from bench.lean_import import prepare

        prepare(sys.argv[1:])
        from bench.cli import main as cli_main

        return cli_main()


def console() -> None:
    """The console script: :func:`main`, then the exit handlers, the standard streams flushed and
    the process ended with main's status.

    Everything a command writes is closed before it returns; what Python's own exit adds after the
    exit handlers is freeing every module and object one by one, 0.3 s after a run (numba's and
    LLVM's objects among them), for nothing. An exception (``--debug``) ends the normal way.
    """
    try:
        code = main()
    except SystemExit as exc:  # argparse's --help, --version and usage errors
        code = exc.code
    if code is None:
        code = 0
    elif not isinstance(code, int):
        print(code, file=sys.stderr)
        code = 1
    exit_without_teardown(code)


def exit_without_teardown(code: int) -> None:
    """End this process with ``code`` once everything it wrote is closed: the exit handlers run and
    the standard streams are flushed, and the interpreter's teardown is skipped (the console script,
    and the helper processes whose end a run waits for: :mod:`bench.mf4_process`, :mod:`bench.plot_worker`)."""
    atexit._run_exitfuncs()  # logging's shutdown, temporary folders, multiprocessing's own
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more can reach it
            pass
    os._exit(code)


if __name__ == "__main__":  # ``python -m bench.entry``: the console script's way, for the node processes a run starts
    console()
