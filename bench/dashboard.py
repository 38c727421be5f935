"""Progress display of a run: plain progress lines (the rich live dashboard comes in a later change)."""

from __future__ import annotations

import sys
import time

from rich.console import Console
from rich import box
from rich.table import Table

from bench.report import SUMMARY_HEADER, summary_rows


class PlainProgress:
    """One line per second of progress; the summary table at the end."""

    def __init__(self, scenario, settings, console: Console | None = None):
        self.scenario = scenario
        self.console = console or Console()
        self._last = 0.0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def update(self, orchestrator) -> None:
        now = time.monotonic()
        if now - self._last < 1.0 or orchestrator.bench is None:
            return
        self._last = now
        v = orchestrator.bench.snapshot()
        print(f"t={v.t:7.3f} s  x={v.x * 1e3:6.3f} mm  x*={v.x_ref * 1e3:6.3f} mm  p2={v.p2 * 1e-6:5.2f} MPa  "
              f"{v.phase}", flush=True)

    def final(self, result) -> None:
        print_summary(self.console, result)


def print_summary(console: Console, result) -> None:
    metrics = result.metrics
    table = Table(title=f"{metrics['scenario']}: {'PASS' if result.passed else 'FAIL'}  ({result.run_dir})",
                  box=box.SIMPLE_HEAD, padding=(0, 1), pad_edge=False)
    for col in SUMMARY_HEADER:
        table.add_column(col)
    for row in summary_rows(metrics):
        table.add_row(*row)
    console.print(table)
    for v in metrics["verdicts"]:
        console.print(f"  {'PASS' if v['passed'] else 'FAIL'}  {v['name']}: {v['value']} (limit {v['limit']})")
    if result.error:
        console.print(f"[bold red]{result.status}: {result.error}[/]")


def make_progress(scenario, settings, enabled: bool = True):
    return PlainProgress(scenario, settings)


def node_dashboard(node, runner, stop, duration) -> None:
    try:
        runner.run(stop, duration)
    except KeyboardInterrupt:
        pass
