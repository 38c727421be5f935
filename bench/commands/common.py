"""Options shared by the subcommands, and the exit statuses of every command."""

from __future__ import annotations

import argparse
import signal

from bench import scenario as scenarios
from hil_common.bus import add_bus_arguments, settings_from_namespace
from hil_common.errors import ConfigError, must_be

EXIT_PASSED = 0  #: the run completed and every verdict passed
EXIT_FAILED = 1  #: the ECU failed: a verdict failed, or the ECU crashed, died or fell silent
EXIT_USAGE = 2  #: a bad option, scenario, file or run folder; nothing was written
EXIT_INFRASTRUCTURE = 3  #: the bench could not run or record (bus, node start, plant emulator, output, a bug)
EXIT_INCOMPLETE = 4  #: report: the log is incomplete or the run was interrupted, no verdict; export: incomplete log
EXIT_SIGINT = 128 + signal.SIGINT  #: run: stopped by SIGINT (Ctrl-C); the run folder is written
EXIT_SIGTERM = 128 + signal.SIGTERM  #: run: stopped by SIGTERM; the run folder is written

#: the table of ``clutch-bench --help`` and the README
EXIT_TABLE = f"""exit status:
  {EXIT_PASSED}    run completed, every verdict passed (report: the same, from a complete log)
  {EXIT_FAILED}    the ECU failed: a verdict failed, or the ECU crashed, died or fell silent
  {EXIT_USAGE}    bad input (option, scenario, file, run folder): one line names it; nothing written
  {EXIT_INFRASTRUCTURE}    infrastructure: a bus that cannot be opened, a node that did not start, the plant
       emulator dying, an output that cannot be written (JUnit <error>, not a verdict)
  {EXIT_INCOMPLETE}    report: the log is incomplete (cut short, damaged) or the run was interrupted;
       export: the log is incomplete (exported up to where it is good)
  {EXIT_SIGINT}  run: interrupted by SIGINT (Ctrl-C); the run folder is written (JUnit <error>); any other
       command: stopped by SIGINT (before it started, or after finishing what it was writing)
  {EXIT_SIGTERM}  the same for SIGTERM
plant and ecu exit 0 when stopped by a signal or the bench's STOP, 2 on bad input, 3 when the bus
cannot be opened."""


def exit_status(status: str, passed: bool, signum: int | None = None) -> int:
    """The exit status of a run (or a rebuilt report) that ended in ``status``."""
    if status == "completed":
        return EXIT_PASSED if passed else EXIT_FAILED
    if status == "failed":
        return EXIT_FAILED
    if status == "interrupted" and signum is not None:
        return 128 + signum
    if status in ("interrupted", "incomplete"):
        return EXIT_INCOMPLETE
    return EXIT_INFRASTRUCTURE


def add_scenario_arguments(parser: argparse.ArgumentParser, *, positional: bool) -> None:
    if positional:
        parser.add_argument("scenario", nargs="?", default=None,
                            help=f"built-in scenario name ({', '.join(scenarios.builtin_names())}) or a TOML file; "
                                 "default: demo")
    else:
        parser.add_argument("--scenario", default=None, help="built-in scenario name or TOML file (default: demo)")
        parser.add_argument("--scenario-json", default=None, help=argparse.SUPPRESS)  # the bench's own hand-over
    parser.add_argument("--clock", choices=("realtime", "lockstep"), default=None,
                        help="realtime (wall clock) or lockstep (virtual time driven by the bench); default: the scenario's")
    parser.add_argument("--pipeline", default=None, help="override the scenario's pipeline preset")
    add_catalogue_arguments(parser)
    parser.add_argument("--ts", type=positive_float, default=None, help="override the ECU sampling time Ts [s]")
    add_bus_arguments(parser)


def add_catalogue_arguments(parser: argparse.ArgumentParser) -> None:
    """``--dbc FILE --mapping FILE``: the ECU's communication matrix and its mapping (the scenario's
    ``[catalogue]`` table, overridden)."""
    parser.add_argument("--dbc", default=None, metavar="FILE",
                        help="the ECU's communication matrix (DBC, ARXML or KCD); default: the scenario's [catalogue] "
                             "dbc, else the project's dbc/clutch.dbc")
    parser.add_argument("--mapping", default=None, metavar="FILE",
                        help="the mapping binding the bench's quantities to the catalogue's signals (TOML, see "
                             "dbc/mappings/); without --dbc, the catalogue it names")


def catalogue_overrides(args: argparse.Namespace) -> dict:
    """The scenario's [catalogue] table as the options give it (paths from the working directory).

    Either option replaces the scenario's whole table: a --dbc without --mapping takes the
    packaged mapping of a packaged catalogue, a --mapping without --dbc the catalogue it names.
    """
    from pathlib import Path

    table = {key: str(Path(value).resolve()) for key in ("dbc", "mapping")
             if (value := getattr(args, key, None)) is not None}
    return {"catalogue": table} if table else {}


def add_controller_argument(parser: argparse.ArgumentParser) -> None:
    """``--controller NAME``: override the scenario's ``[ecu] controller`` (a registered control law)."""
    from soft_ecu.ecu_logic import CONTROLLERS

    parser.add_argument("--controller", choices=CONTROLLERS, default=None,
                        help="override the scenario's [ecu] controller: paper (docs/model.md 7.7) or enhanced")


def load_scenario(args: argparse.Namespace) -> scenarios.Scenario:
    overrides = {}
    if getattr(args, "pipeline", None) is not None:
        overrides["plant"] = {"pipeline": args.pipeline}
    if getattr(args, "ts", None) is not None:
        overrides["ecu"] = {"Ts": args.ts}
    if getattr(args, "controller", None) is not None:
        overrides.setdefault("ecu", {})["controller"] = args.controller
    if getattr(args, "clock", None) is not None:
        overrides["clock"] = args.clock
    if getattr(args, "scenario_json", None) is not None:
        return scenarios.load_json(args.scenario_json, "--scenario-json", overrides)
    return scenarios.load(args.scenario, overrides, replace=catalogue_overrides(args))


def bus_settings(args: argparse.Namespace):
    return settings_from_namespace(args)


def add_realtime_arguments(parser: argparse.ArgumentParser) -> None:
    """The bench PC's options for a realtime loop (hil_common.realtime_os); each degrades with a message."""
    g = parser.add_argument_group("bench PC (realtime)", "each option that the system does not permit is left "
                                  "out with a warning saying why; the run goes on")
    g.add_argument("--rt-priority", type=int, default=None, metavar="1..99",
                   help="run the realtime loop with SCHED_FIFO at this priority (root or CAP_SYS_NICE)")
    g.add_argument("--cpu-affinity", default=None, metavar="CPUS",
                   help="keep the realtime loop on these CPUs, e.g. 1 or 2-3 (best with isolcpus= or a cpuset)")
    g.add_argument("--mlockall", action="store_true",
                   help="lock every page of the process in RAM (root or CAP_IPC_LOCK)")
    g.add_argument("--spin-us", type=float, default=0.0, metavar="US",
                   help="finish each wait for a deadline by spinning this many microseconds (0..100000; less "
                        "lateness, more CPU)")


def realtime_options(args: argparse.Namespace):
    """The :class:`hil_common.realtime_os.RealtimeOptions` of the parsed options."""
    from hil_common.realtime_os import RealtimeOptions, parse_cpus

    try:
        cpus = parse_cpus(args.cpu_affinity) if getattr(args, "cpu_affinity", None) else None
        spin = getattr(args, "spin_us", 0.0) or 0.0
        if not 0 <= spin < 100_000:
            raise ValueError(must_be("--spin-us", "microseconds in 0..100000", spin))
        priority = getattr(args, "rt_priority", None)
        if priority is not None and not 1 <= priority <= 99:
            raise ValueError(must_be("--rt-priority", "a SCHED_FIFO priority 1..99", priority))
        return RealtimeOptions(priority=priority, cpus=cpus, lock_memory=bool(getattr(args, "mlockall", False)),
                               spin_s=spin * 1e-6)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not 0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite value > 0, got {text!r}")
    return value


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a whole number > 0, got {text!r}")
    return value


def require_shared_bus(settings, command: str) -> None:
    if settings.is_embedded:
        raise ConfigError(must_be("--interface", f"a shared bus for `{command}` alone (for example --interface "
                                  "socketcan --channel vcan0)", "the embedded bus", literal=True))
