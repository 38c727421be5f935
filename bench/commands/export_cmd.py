"""``clutch-bench export RUN_DIR --format csv|parquet`` (or ``--log FILE``): the decoded signals."""

from __future__ import annotations

import sys
from pathlib import Path

from bench.commands.common import EXIT_INCOMPLETE, EXIT_PASSED, add_catalogue_arguments, catalogue_overrides
from bench.commands.report_cmd import FORMATS_HELP, add_log_arguments, check_source


def add_subparsers(sub) -> None:
    p = sub.add_parser("export", help="write the decoded signals of a bus log as CSV or Parquet",
                       description="Decode every frame of a bus log with the project's DBC (or the catalogue given with --dbc/--mapping) and write one file per "
                                   "message (a row per frame at its own time, a column per signal MESSAGE.Signal, "
                                   "physical units in the CSV header or the Parquet field metadata) and "
                                   "signals.json, which lists the files, their columns and units, and the frames "
                                   "that could not be used. The log is RUN_DIR's own or any log given with --log ("
                                   + FORMATS_HELP + "). An incomplete log is exported up to where it is good "
                                   "(exit status 4).")
    p.add_argument("run_dir", type=Path, nargs="?", help="a run folder (logs/<run id>)")
    add_log_arguments(p)
    p.add_argument("--format", choices=("csv", "parquet"), default="csv", dest="fmt",
                   help="csv (default) or parquet (needs pyarrow: the parquet extra)")
    p.add_argument("--choices", choices=("names", "numbers"), default="names",
                   help="signals with a value table (EcuState, FaultCode...) as their names (default) or numbers")
    p.add_argument("--out", type=Path, default=None,
                   help="the folder to write (default: RUN_DIR/signals, or <log name>-signals beside the log)")
    add_catalogue_arguments(p)
    p.set_defaults(func=run)


def run(args, argv) -> int:
    from bench.export import check_format, export_signals
    from bench.report import default_out, read_source
    from hil_common.textfile import check_output_folder

    check_source(args, "export")
    check_format(args.fmt)
    if args.run_dir is not None and not args.run_dir.is_dir():
        from hil_common.errors import ConfigError, must_be

        raise ConfigError(must_be("RUN_DIR", "a run folder", str(args.run_dir)))
    scenario, mapping = export_catalogue(args)
    source = read_source(args.run_dir, args.log, log_channel=args.log_channel, time_base=args.time_base,
                         scenario=scenario, messages=mapping.catalogue.messages if mapping is not None else None)
    out = args.out if args.out is not None else (args.run_dir / "signals" if args.log is None
                                                 else default_out(args.log, "signals"))
    out = check_output_folder(out, "--out")
    manifest = export_signals(source, out, args.fmt, choices=args.choices,
                              db=mapping.catalogue.database() if mapping is not None else None)
    from bench.report import not_used_text

    for name, entry in manifest["messages"].items():
        print(f"{out / entry['file']}: {entry['rows']} rows, {len(entry['columns'])} columns")
    print(f"{out / 'signals.json'}: what was exported; frames not used: "
          f"{not_used_text({'log': {'not_used': manifest['not_used']}})}")
    if not source.complete:
        print(f"clutch-bench export: {source.path.name} is {source.describe()}; exported up to there", file=sys.stderr)
        return EXIT_INCOMPLETE
    return EXIT_PASSED


def export_catalogue(args):
    """(the run folder's scenario or None, the catalogue's mapping or None: the project's).

    The catalogue is the one --dbc/--mapping name, else the run folder's scenario's; both are
    validated before anything is written.
    """
    scenario = None
    if args.run_dir is not None and (args.run_dir / "scenario.json").is_file():
        from bench.report import load_run_scenario

        scenario = load_run_scenario(args.run_dir)
    table = catalogue_overrides(args).get("catalogue")
    if not table:
        return scenario, scenario.mapping if scenario is not None else None
    from hil_common.mapping import load_mapping

    return scenario, load_mapping(table.get("mapping"), table.get("dbc"))
