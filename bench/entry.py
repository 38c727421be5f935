"""The ``clutch-bench`` console script: a Ctrl-C while the bench's modules are still loading ends
quietly with the signal's status, like one at any later moment (:func:`bench.cli.main`)."""

from __future__ import annotations

import signal
import sys


def main() -> int:
    try:
        from bench.lean_import import prepare

        prepare(sys.argv[1:])
        from bench.cli import main as cli_main
    except KeyboardInterrupt:
        print("clutch-bench: stopped by SIGINT while starting", file=sys.stderr)
        return 128 + signal.SIGINT
    return cli_main()
