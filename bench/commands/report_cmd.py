"""``clutch-bench report RUN_DIR``."""

from __future__ import annotations

from pathlib import Path

from hil_common.errors import ConfigError


def add_subparsers(sub) -> None:
    p = sub.add_parser("report", help="rebuild the report of a finished run from its bus log alone",
                       description="Re-read RUN_DIR/bus.asc and rewrite metrics.json, summary.md, junit.xml, plots.")
    p.add_argument("run_dir", type=Path, help="a run folder (logs/<run id>)")
    p.set_defaults(func=run)


def run(args, argv) -> int:
    from bench.report import rebuild_report

    if not args.run_dir.is_dir():
        raise ConfigError(f"RUN_DIR: {str(args.run_dir)!r} is not a folder")
    try:
        metrics = rebuild_report(args.run_dir)
    except FileNotFoundError as exc:
        raise ConfigError(str(exc)) from exc
    print((args.run_dir / "summary.md").read_text())
    return 0 if metrics["passed"] else 1
