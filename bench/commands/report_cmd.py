"""``clutch-bench report RUN_DIR`` and ``clutch-bench report --log FILE --scenario SCENARIO``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from bench.commands.common import add_catalogue_arguments, catalogue_overrides, exit_status
from hil_common.errors import ConfigError, must_be

FORMATS_HELP = ".asc (Vector ASC: CANoe, CANalyzer, python-can, the bench), .blf (Vector BLF), .mf4 (ASAM MDF 4 " \
               "bus logging), .log (candump -L), .trc (PEAK TRC)"


def add_subparsers(sub) -> None:
    p = sub.add_parser("report", help="rebuild the report of a run from a bus log alone (the bench's or another tool's)",
                       description="Rebuild metrics.json, summary.md, junit.xml and plots from a bus log: RUN_DIR's own "
                                   "(bus.asc, else bus.blf, else bus.mf4), or any log given with --log (" + FORMATS_HELP +
                                   ") with the scenario that was run. A log cut short or damaged is reported as "
                                   "incomplete, with the time up to which it is good; the figures are computed over "
                                   "what is there; the frames that cannot be used are counted in the report.")
    p.add_argument("run_dir", type=Path, nargs="?", help="a run folder (logs/<run id>)")
    add_log_arguments(p)
    p.add_argument("--scenario", default=None,
                   help="the scenario that was run: a built-in name, a TOML file or a run folder's scenario.json "
                        "(default: RUN_DIR's scenario.json; needed with --log alone)")
    p.add_argument("--out", type=Path, default=None,
                   help="where the report goes (default: RUN_DIR, or <log name>-report beside the log)")
    add_catalogue_arguments(p)
    p.set_defaults(func=run)


def add_log_arguments(p: argparse.ArgumentParser) -> None:
    """``--log``, ``--log-channel``, ``--time``: which log, which of its channels, which times (report and export)."""
    p.add_argument("--log", type=Path, default=None,
                   help=f"a bus log recorded by any tool, instead of RUN_DIR's own: {FORMATS_HELP}")
    p.add_argument("--log-channel", default=None,
                   help="the log's channel that is the bench's bus, as the file names it (1 in ASC, BLF, MF4, TRC; "
                        "vcan0 in candump); needed when the log has frames on several channels")
    p.add_argument("--time", choices=("auto", "log"), default="auto", dest="time_base",
                   help="auto: a lockstep run's log (it holds LOCKSTEP_SYNC frames) is timed by its ticks, as the "
                        "bench logs it; log: the log's own times")


def check_source(args, command: str) -> None:
    """RUN_DIR or --log (or both); ConfigError naming what is missing."""
    if args.run_dir is None and args.log is None:
        raise ConfigError(must_be("RUN_DIR", f"given, or --log FILE (`clutch-bench {command} --help`)", "neither",
                                  literal=True))


def run(args, argv) -> int:
    from bench.report import rebuild_report

    check_source(args, "report")
    metrics = rebuild_report(args.run_dir, log=args.log, scenario=args.scenario, out=args.out,
                             log_channel=args.log_channel, time_base=args.time_base,
                             catalogue=catalogue_overrides(args).get("catalogue"))
    out = _out(args)
    print((out / "summary.md").read_text())
    run = metrics["run"]
    if run["status"] == "incomplete":
        print(f"clutch-bench report: {run['error']}", file=sys.stderr)
    if args.run_dir is None or args.out is not None:
        print(f"report written to {out}", file=sys.stderr)
    return exit_status(run["status"], bool(metrics["passed"]))


def _out(args) -> Path:
    from bench.report import default_out

    if args.out is not None:
        return args.out
    return args.run_dir if args.run_dir is not None else default_out(args.log, "report")
