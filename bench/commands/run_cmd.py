"""``clutch-bench run [SCENARIO]``."""

from __future__ import annotations

import argparse
import json
import math
import sys
from datetime import datetime, timezone
from pathlib import Path

from bench.commands.common import (add_controller_argument, add_realtime_arguments, add_scenario_arguments,
                                   bus_settings, exit_status, load_scenario, positive_float, realtime_options)
from bench.orchestrator import Orchestrator, RunOptions


def add_subparsers(sub) -> None:
    p = sub.add_parser("run", help="run a scenario against the ECU on the bus",
                       description="Run a scenario: start the plant emulator and (unless --real-ecu) the soft "
                                   "ECU, send the shift requests, record the bus, compute metrics and verdicts.")
    add_scenario_arguments(p, positional=True)
    add_controller_argument(p)
    p.add_argument("--logs", type=Path, default=Path("logs"), help="folder for run folders (default: ./logs)")
    p.add_argument("--real-ecu", action="store_true", help="a production ECU is on the bus: do not start the soft ECU "
                   "(realtime; the same as --attach ecu)")
    p.add_argument("--attach", default=None, metavar="NODES",
                   help="nodes started by someone else on the bus (plant, ecu or plant,ecu), e.g. `clutch-bench plant "
                        "--clock lockstep` on a bridged bus: the bench drives their virtual time in lockstep and does "
                        "not start them")
    p.add_argument("--bus-timing", nargs="?", const="ecu", default=None, choices=("ecu", "all"),
                   help="lockstep on the embedded bus: each frame takes its wire time at --bitrate (and "
                        "--data-bitrate for CAN FD), frames compete by identifier; delays, late and missed frames "
                        "go to metrics.json. ecu (the default): the ECU's traffic, the bench's own truth and status "
                        "frames as if on a channel of their own; all: every frame")
    p.add_argument("--no-dashboard", action="store_true", help="plain progress lines even on a terminal")
    p.add_argument("--pace", type=positive_float, default=None, metavar="FACTOR",
                   help="lockstep: run no faster than FACTOR x real time, to watch the dashboard "
                        "(the results do not change)")
    p.add_argument("--ack-timeout", type=positive_float, default=None, metavar="SECONDS",
                   help="lockstep with node processes: the longest a node that is alive may take to answer one "
                        "phase (default: CLUTCH_BENCH_ACK_TIMEOUT or 600 s; a node that exited fails at once)")
    p.add_argument("--log-epoch", type=iso_datetime, default=None, metavar="ISO8601",
                   help="write this start time into the logs instead of the real one (for bit-identical logs; "
                        "e.g. 2000-01-01T12:00:00Z; without a zone: UTC)")
    p.add_argument("--bus-load-limit", type=percentage, default=None, metavar="PERCENT",
                   help="on a bus with a real bitrate (a hardware interface, or the bus-timing model) refuse a run "
                        "whose periodic messages would load it beyond this (default 70)")
    p.add_argument("--force-bus-load", action="store_true",
                   help="run even when the bus load exceeds --bus-load-limit (the report still gives the figure)")
    add_realtime_arguments(p)
    p.add_argument("--json", action="store_true",
                   help="print the run's summary (verdicts, per-shift figures, run folder) as one JSON document on "
                        "stdout; the progress goes to stderr")
    p.set_defaults(func=run)


def percentage(text: str) -> float:
    """A percentage in (0, 100] as a fraction."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a percentage, got {text!r}") from None
    if not 0 < value <= 100:
        raise argparse.ArgumentTypeError(f"expected a percentage in (0, 100], got {text!r}")
    return value / 100.0


def iso_datetime(text: str) -> datetime:
    """An ISO 8601 date and time (UTC when no zone is given)."""
    try:
        moment = datetime.fromisoformat(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an ISO 8601 date and time such as 2000-01-01T12:00:00Z, "
                                         f"got {text!r}") from None
    return moment if moment.tzinfo is not None else moment.replace(tzinfo=timezone.utc)


def run(args, argv) -> int:
    from rich.console import Console

    from bench.dashboard import make_progress

    scenario = load_scenario(args)
    settings = bus_settings(args)
    flag = getattr(args, "stop_flag", None)
    from bench.node_host import parse_roles

    options = RunOptions(clock=args.clock, logs_dir=args.logs, real_ecu=args.real_ecu, argv=["clutch-bench", *argv],
                         pace=args.pace, stop=flag.event if flag is not None else None, log_epoch=args.log_epoch,
                         attach=parse_roles(args.attach), bus_timing=args.bus_timing,
                         realtime=realtime_options(args), mf4_process=True)
    if args.ack_timeout is not None:
        options.ack_timeout_s = args.ack_timeout
    if args.bus_load_limit is not None:
        options.bus_load_limit = args.bus_load_limit
    options.force_bus_load = args.force_bus_load
    orchestrator = Orchestrator(scenario, settings, options)  # checks everything, writes nothing
    progress = make_progress(scenario, settings, enabled=not args.no_dashboard,
                             console=Console(stderr=True) if args.json else None)
    options.on_progress = progress.update
    with progress:  # (a live dashboard knows once entered whether it has a renderer process)
        if getattr(progress, "in_pieces", False):
            options.progress_pieces = progress
        result = orchestrator.run()
    progress.final(result)
    if args.json:
        print(json.dumps(run_summary(result), indent=2, allow_nan=False))
    if result.status == "error":
        print(f"clutch-bench run: infrastructure error: {result.error} (run folder {result.run_dir})", file=sys.stderr)
    elif result.status == "interrupted":
        by = flag.name if flag is not None and flag.signum is not None else "the stop event"
        print(f"clutch-bench run: interrupted by {by}, {result.error} (run folder {result.run_dir})", file=sys.stderr)
    return exit_status(result.status, result.passed, flag.signum if flag is not None else None)


def run_summary(result) -> dict:
    """The run's summary for machines: verdicts, per-shift figures (SI units), the run folder and logs."""
    from bench.recorder import BLF_NAME, LOG_NAME
    from bench.mf4 import MF4_NAME

    metrics = result.metrics
    logs = {kind: str(result.run_dir / name) if (result.run_dir / name).is_file() else None
            for kind, name in (("asc", LOG_NAME), ("blf", BLF_NAME), ("mf4", MF4_NAME))}
    return _finite({"scenario": metrics.get("scenario"), "status": result.status, "passed": result.passed,
                    "error": result.error, "clock": metrics.get("run", {}).get("clock"),
                    "run_dir": str(result.run_dir), "logs": logs, "verdicts": metrics.get("verdicts", []),
                    "shifts": metrics.get("shifts", [])})


def _finite(value):
    """``value`` with NaN and infinities as None (JSON has neither)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value
