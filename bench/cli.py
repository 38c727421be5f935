"""``clutch-bench``: the command line of the bench.

Subcommands: ``run`` a scenario, run only the ``plant`` emulator or only the soft ``ecu`` on a
bus, rebuild the ``report`` of a finished run, list the ``dbc`` with its bus load, ``sweep`` a
design space, run the ``faults`` matrix.

Errors are one line naming the bad input and what was expected, with the exit statuses of
:data:`bench.commands.common.EXIT_TABLE` (also in ``--help``); ``--debug`` shows tracebacks.
SIGINT and SIGTERM never raise: they set a flag the run checks at safe points
(:mod:`bench.interrupts`), and the run ends cleanly with its folder written.
"""

from __future__ import annotations

import argparse
import logging
import sys
import traceback

from bench.commands.common import EXIT_INFRASTRUCTURE, EXIT_TABLE, EXIT_USAGE
from bench.interrupts import signals_as_flag
from hil_common.errors import BenchError, ConfigError, InfrastructureError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's own errors: exit 2 with the option named
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


#: the module (in ``bench.commands``) that defines each subcommand: a command line naming one
#: imports that module only (the others cost start-up time a run does not need)
COMMAND_MODULES = {"run": "run_cmd", "plant": "node_cmds", "ecu": "node_cmds", "report": "report_cmd",
                   "export": "export_cmd", "dbc": "dbc_cmd", "sweep": "sweep_cmd", "faults": "faults_cmd"}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser of every subcommand, or of ``command`` alone (one of :data:`COMMAND_MODULES`)."""
    import importlib

    parser = _Parser(prog="clutch-bench", description="CAN-bus HIL bench for hydraulic clutch ECUs.",
                     epilog=EXIT_TABLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=version_text())
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    names = [COMMAND_MODULES[command]] if command in COMMAND_MODULES else list(dict.fromkeys(COMMAND_MODULES.values()))
    for name in names:
        importlib.import_module(f"bench.commands.{name}").add_subparsers(sub)
    return parser


def _command_of(argv: list[str]) -> str | None:
    """The subcommand a command line names (the first word that is not an option), if any."""
    return next((word for word in argv if not word.startswith("-")), None)


def version_text() -> str:
    """``clutch-bench X (python-can Y, cantools Z, asammdf W)``: the versions a bug report needs."""
    from importlib.metadata import PackageNotFoundError, version

    def of(name: str) -> str:
        try:
            return version(name)
        except PackageNotFoundError:
            return "not installed"

    return (f"clutch-bench {of('clutch-hil-bench')} (python-can {of('python-can')}, cantools {of('cantools')}, "
            f"asammdf {of('asammdf')})")


def parse_args(argv: list[str]) -> argparse.Namespace:
    return build_parser(_command_of(argv)).parse_args(argv)


#: commands that check the stop flag themselves and end with their own status; the others finish
#: what they are writing (nothing is left half-written) and then end with the signal's status
SELF_STOPPING = ("run", "plant", "ecu", "sweep", "faults")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    with signals_as_flag() as flag:  # before the (slow) imports of the commands: Ctrl-C never tears anything
        args = parse_args(argv)
        if flag.event.is_set():
            return _interrupted(flag, args.command, "before it started")
        logging.basicConfig(level=[logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)],
                            format="%(levelname)s %(name)s: %(message)s")
        args.stop_flag = flag
        code = _dispatch(args, argv)
        if flag.event.is_set() and args.command not in SELF_STOPPING:
            return _interrupted(flag, args.command, "after finishing what it was writing")
        return code


def _interrupted(flag, command: str, when: str) -> int:
    print(f"clutch-bench {command}: stopped by {flag.name} {when}", file=sys.stderr)
    return 128 + flag.signum


def _dispatch(args: argparse.Namespace, argv: list[str]) -> int:
    try:
        return int(args.func(args, argv) or 0)
    except ConfigError as exc:
        if args.debug:
            raise
        print(f"clutch-bench {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except InfrastructureError as exc:
        if args.debug:
            raise
        print(f"clutch-bench {args.command}: infrastructure error: {exc}", file=sys.stderr)
        return EXIT_INFRASTRUCTURE
    except BenchError as exc:
        if args.debug:
            raise
        print(f"clutch-bench {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_INFRASTRUCTURE
    except Exception:  # a bug in the bench: say so, show where, and do not pass it off as a verdict
        traceback.print_exc()
        print(f"clutch-bench {args.command}: internal error (a bug in clutch-bench; the traceback is above)",
              file=sys.stderr)
        return EXIT_INFRASTRUCTURE


if __name__ == "__main__":
    sys.exit(main())
