"""``clutch-bench faults [FAULT...]``: the fault matrix, one short judged scenario per fault."""

from __future__ import annotations

import contextlib
import logging
import platform
import sys
import time
from datetime import datetime
from pathlib import Path

from bench.commands.common import (EXIT_FAILED, EXIT_INFRASTRUCTURE, EXIT_PASSED, add_catalogue_arguments,
                                   catalogue_overrides)
from hil_common.errors import ConfigError, must_be


def add_subparsers(sub) -> None:
    from hil_common.bus import add_bus_arguments

    p = sub.add_parser(
        "faults", help="the fault matrix: inject every fault, judge detection, code, deadline and reaction",
        description="Run one short lockstep scenario per fault (plant faults and bus faults) on the embedded bus, "
                    "on all cores, and judge each: detected or not, time to detection against its deadline, the code "
                    "reported against the expected one, the reaction (driver off, the clutch closing), the plant "
                    "within its physical limits, no node crashed, and the deviation from the healthy run while the "
                    "fault is active. Writes faults.md, faults.csv, faults.junit.xml and faults.json.",
        epilog="examples:  clutch-bench faults | clutch-bench faults 'bus.*' plant.supply_step | clutch-bench faults "
               "--matrix my_matrix.toml --jobs 2 | clutch-bench faults --list | clutch-bench faults --real-ecu "
               "--interface socketcan --channel can0 --mapping supplier.toml")
    p.add_argument("faults", nargs="*", metavar="FAULT",
                   help="case names or globs (default: the whole built-in matrix; see --list)")
    p.add_argument("--matrix", default=None, metavar="FILE",
                   help="a TOML matrix file: built-in cases by name or glob, and cases of its own")
    p.add_argument("--list", action="store_true", help="print the cases (name, expected code, description) and exit")
    p.add_argument("--real-ecu", action="store_true",
                   help="a production ECU is on the bus (realtime, one case after the other; needs --interface); its "
                        "expected codes come from the mapping's [fault_codes] table")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: all cores; 1: serial)")
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="run on Dask: tcp://host:port of a scheduler, or 'local'")
    p.add_argument("--out", type=Path, default=None, help="the matrix folder (default: logs/faults-<time>)")
    p.add_argument("--logs", type=Path, default=Path("logs"), help="parent of the default matrix folder")
    add_catalogue_arguments(p)
    add_bus_arguments(p)
    p.set_defaults(func=run)


def choose(args):
    from bench.faults.cases import builtin_cases, load_matrix, select

    if args.matrix is not None:
        cases = load_matrix(args.matrix)
        return select(cases, args.faults) if args.faults else cases
    return select(builtin_cases(), args.faults)


def run(args, argv) -> int:
    from bench.faults.matrix import MatrixOptions, check_cases, run_matrix
    from bench.faults.outputs import counts, write_outputs
    from bench.faults.judge import ERROR, FAIL
    from bench.sweep.executors import make_executor
    from hil_common.bus import settings_from_namespace
    from hil_common.textfile import check_output_folder

    cases = choose(args)
    if args.list:
        for c in cases:
            print(f"{c.name:<40} {c.expect or 'not observable':<16} {c.description}")
        print(f"{len(cases)} cases")
        return EXIT_PASSED
    if args.jobs is not None and args.jobs < 1:
        raise ConfigError(must_be("--jobs", "a whole number >= 1", args.jobs))
    settings = settings_from_namespace(args)
    catalogue = catalogue_overrides(args).get("catalogue")
    options = MatrixOptions(out=Path("."), real_ecu=args.real_ecu, catalogue=catalogue)
    if args.real_ecu:
        if settings.is_embedded:
            raise ConfigError(must_be("--interface", "a shared bus the production ECU is on (for example --interface "
                                      "socketcan --channel can0) with --real-ecu", "the embedded bus", literal=True))
        options.bus = dict(settings.config)
        options.fault_codes = fault_codes_of(cases, catalogue)
    elif not settings.is_embedded:
        raise ConfigError(must_be("--interface", "absent: the matrix runs in lockstep on the embedded bus (a "
                                  "production ECU: --real-ecu)", settings.config.get("interface"), literal=True))
    check_cases(cases, options)
    out = args.out or args.logs / f"faults-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
    check_output_folder(out.parent, "--out")
    out.mkdir(parents=True, exist_ok=True)
    options.out = out
    flag = getattr(args, "stop_flag", None)
    start = time.perf_counter()
    with _quiet_nodes(not getattr(args, "verbose", 0)):
        rows = run_matrix(cases, options, lambda: make_executor(args.dask, args.jobs, announce=_say),
                          progress=_say, stop=flag.event if flag is not None else None)
    meta = {"ecu": "production ECU (--real-ecu)" if args.real_ecu else "soft ECU", "argv": ["clutch-bench", *argv],
            "cases": len(cases), "host": platform.node(), "wall_s": round(time.perf_counter() - start, 1)}
    paths = write_outputs(out, rows, meta)
    n = counts(rows)
    print(f"fault matrix: {len(rows)} cases, {n['pass']} passed, {n[FAIL]} failed, {n['not observable']} not "
          f"observable, {n[ERROR]} errors in {meta['wall_s']:.1f} s")
    print(f"matrix folder: {out}")
    for path in paths:
        print(f"  {path.name}")
    if len(rows) < len(cases):
        return 128 + flag.signum if flag is not None and flag.signum is not None else EXIT_INFRASTRUCTURE
    if n[ERROR]:
        return EXIT_INFRASTRUCTURE
    return EXIT_FAILED if n[FAIL] else EXIT_PASSED


def fault_codes_of(cases, catalogue: dict | None) -> dict[str, int]:
    """The mapping's [fault_codes] (for --real-ecu), every name checked against the cases and fault types."""
    from bench.scenario import FAULT_TYPES
    from hil_common.mapping import load_mapping, project_mapping

    mapping = load_mapping(catalogue.get("mapping"), catalogue.get("dbc")) if catalogue else project_mapping()
    codes = dict(mapping.fault_codes)
    if not codes:
        raise ConfigError(f"--real-ecu: the mapping {mapping.path} has no [fault_codes] table: the bench cannot know "
                          "which code the production ECU reports for each fault")
    known = {c.name for c in cases} | set(FAULT_TYPES)
    from bench.faults.cases import builtin_cases

    known |= {c.name for c in builtin_cases()}
    for name in codes:
        if name not in known:
            raise ConfigError(must_be(f"{mapping.path}: [fault_codes] {name}", "a fault case name or a PLANT_FAULT "
                                      "type (clutch-bench faults --list)", "an unknown fault", literal=True))
    return codes


@contextlib.contextmanager
def _quiet_nodes(quiet: bool):
    """Every case's nodes warn about the fault they meet (the rows say it): their warnings off (not with -v)."""
    loggers = [logging.getLogger(name) for name in ("soft_ecu", "plant_emulator", "bench.bench_node")]
    levels = [lg.level for lg in loggers]
    if quiet:
        for lg in loggers:
            lg.setLevel(logging.ERROR)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


__all__ = ["add_subparsers", "run", "choose", "fault_codes_of"]
