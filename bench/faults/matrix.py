"""Running the matrix: the healthy baseline first, then every case on the sweep's executors.

Each case is one lockstep run on the embedded bus (:func:`run_case`, a picklable function of
plain data, so the process pool and Dask take it like a sweep point); its run folder goes to the
matrix folder's ``runs/`` and its frames are judged in the worker (:func:`bench.faults.judge.judge`).
The healthy case runs first in this process: its trace is every other case's baseline, and it
loads the compiled kernels before the pool's workers are forked.

With ``--real-ecu`` the cases run one after the other in realtime on the given bus (one ECU), with
the production ECU attached; bus faults need the embedded bus and are reported as errors there.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from bench.faults import expect as expectations
from bench.faults.cases import BITRATE, HEALTHY, FaultCase, builtin_cases
from bench.faults.judge import ERROR, CaseResult, Trace, judge
from hil_common.errors import BenchError, ConfigError

import numpy as np

LOG_EPOCH = datetime(2000, 1, 1, tzinfo=timezone.utc)  #: every case's logs start here (reproducible files)


@dataclass
class MatrixOptions:
    """How the matrix runs."""

    out: Path
    real_ecu: bool = False
    bus: dict | None = None  #: --real-ecu: the bus settings' config (a shared bus)
    fault_codes: dict[str, int] = field(default_factory=dict)  #: --real-ecu: the mapping's [fault_codes]
    catalogue: dict | None = None  #: the scenario's [catalogue] table (--dbc/--mapping)


def healthy_case(cases: list[FaultCase]) -> FaultCase:
    for case in cases:
        if case.name == HEALTHY:
            return case
    return builtin_cases()[0]


def run_case(arg: dict) -> dict:
    """One case, run and judged (in a worker): its row, and its trace for the baseline."""
    from bench import scenario as scenarios
    from bench.orchestrator import Orchestrator, RunOptions
    from hil_common.bus import BusSettings, embedded_settings

    case = FaultCase.from_dict(arg["case"])
    data = case.scenario()
    if arg.get("catalogue"):
        data["catalogue"] = dict(arg["catalogue"])
    start = time.perf_counter()
    scenario = scenarios.from_dict(data, f"<fault case {case.name}>")
    frames: list = []  #: every logged frame of the run, in order (the recorder's sink)
    if arg.get("real_ecu"):
        settings = BusSettings(dict(arg["bus"]), source="command line")
        options = RunOptions(clock="realtime", logs_dir=Path(arg["runs"]), real_ecu=True, frame_sinks=(frames.append,))
        expect = expectations.real_ecu(case, scenario, arg.get("fault_codes") or {})
    else:
        settings = embedded_settings()
        if case.bus_timing:
            settings.config["bitrate"] = BITRATE
        options = RunOptions(clock="lockstep", logs_dir=Path(arg["runs"]), log_epoch=LOG_EPOCH,
                             bus_timing="ecu" if case.bus_timing else None, frame_sinks=(frames.append,))
        expect = expectations.soft_ecu(case, scenario)
    baseline = Trace(np.asarray(arg["baseline"][0]), np.asarray(arg["baseline"][1])) if arg.get("baseline") else None
    try:
        orchestrator = Orchestrator(scenario, settings, options)
        result = orchestrator.run()
    except BenchError as exc:
        row = _error_row(case, f"{type(exc).__name__}: {exc}")
        return {"row": row, "trace": None, "wall_s": time.perf_counter() - start}
    verdict = judge(case, expect, frames, scenario, result.status, result.error, str(result.run_dir), baseline,
                    raw_codes=bool(arg.get("real_ecu")))
    trace = None
    if case.name == HEALTHY:
        from bench.faults.judge import trace as truth_of
        from bench.metrics import decode_frames

        t = truth_of(decode_frames(frames, mapping=scenario.mapping))
        trace = (t.t.tolist(), t.x.tolist())
    wall = time.perf_counter() - start
    return {"row": {**verdict.row(), "wall_s": f"{wall:.1f}"}, "trace": trace, "wall_s": wall}


def _error_row(case: FaultCase, error: str) -> dict:
    return CaseResult(case, ERROR, case.expect, None, None, None, "-", "-", None, None, "error", "",
                      [error]).row()


def run_matrix(cases: list[FaultCase], options: MatrixOptions, executor_factory, *, progress=print,
               stop=None) -> list[dict]:
    """Every case's row, in matrix order (the healthy baseline first, always run).

    Args:
        cases: the cases chosen (the healthy case is added when missing, as the baseline).
        options: the matrix's options.
        executor_factory: ``() -> executor`` (bench.sweep.executors), made after the baseline ran.
        progress: called with one line per finished case.
        stop: an event that ends the matrix after the cases under way.
    """
    runs = options.out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    common = {"runs": str(runs), "real_ecu": options.real_ecu, "bus": options.bus,
              "fault_codes": options.fault_codes, "catalogue": options.catalogue}
    healthy = healthy_case(cases)
    first = run_case({**common, "case": healthy.as_dict()})
    progress(_line(first))
    rows = {healthy.name: first["row"]}
    baseline = first["trace"]
    others = [c for c in cases if c.name != healthy.name]
    if options.real_ecu:
        for case in others:
            if stop is not None and stop.is_set():
                break
            out = run_case({**common, "case": case.as_dict(), "baseline": baseline})
            rows[case.name] = out["row"]
            progress(_line(out))
    else:
        executor = executor_factory()
        try:
            futures = {executor.submit(run_case, {**common, "case": c.as_dict(), "baseline": baseline}): c
                       for c in others}
            for future in executor.as_completed(list(futures)):
                out = future.result()
                rows[futures[future].name] = out["row"]
                progress(_line(out))
                if stop is not None and stop.is_set():
                    executor.cancel(list(futures))
                    break
        finally:
            executor.close()
    order = [healthy] + others
    return [rows[c.name] for c in order if c.name in rows]


def _line(out: dict) -> str:
    row = out["row"]
    detail = row["reasons"] if row["verdict"] != "pass" else row["detected"] or "no code"
    return f"{row['fault']:<40} {row['verdict']:<15} {detail} ({out['wall_s']:.1f} s)"


def check_cases(cases: list[FaultCase], options: MatrixOptions) -> None:
    """Every case's scenario is valid (before anything runs or is written)."""
    from bench import scenario as scenarios

    for case in cases:
        data = case.scenario()
        if options.catalogue:
            data["catalogue"] = dict(options.catalogue)
        try:
            scenarios.from_dict(data, f"<fault case {case.name}>")
        except ConfigError as exc:
            raise ConfigError(f"fault case {case.name}: {exc}") from None
