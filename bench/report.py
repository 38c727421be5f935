"""The run folder's reports: metrics.json, summary.md, junit.xml and PNG plots.

Everything here is computed from the metrics dictionary and the plots' series the run's
accumulator kept (:mod:`bench.metric_stream`, :mod:`bench.plots`), so
``clutch-bench report`` rebuilds the same files from a log alone: the run folder's own
(``bus.asc``, else ``bus.blf``, else ``bus.mf4``) or any BLF, ASC, MF4, candump or TRC log,
the bench's or another tool's (a capture of a run against a production ECU), given the
scenario that was run. :mod:`bench.logs` reads the log and says what of it cannot be used.

A report never calls an incomplete log complete: the log is checked (line by line for text
logs), the figures are computed over the good part, the run is marked ``incomplete`` with the
time up to which the log is good, and the previous outputs (plots of frames that are no longer
there) are removed before new ones are written. The frames that could not be used (error and
remote frames, other channels, unknown ids, wrong lengths) are counted in metrics.json and
summary.md, and so are the catalogue's messages the log does not hold at all.
"""

from __future__ import annotations

import json
import math
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from bench.logs import BusLog, on_ticks, read_log, read_run_log
from bench.metrics import accumulator, results
from bench.plot_data import PlotData
from bench.plots import write_plots
from bench.runtime_report import runtime_markdown
from bench.scenario import Scenario, load, load_json
from hil_common.errors import ConfigError, OutputError, must_be
from hil_common.textfile import check_output_folder, read_text

MM, MPA = 1e3, 1e-6
OUTPUTS = ("metrics.json", "summary.md", "junit.xml")
PLOTS = "plots"
#: statuses that are no verdict on the ECU (a JUnit <error>, not a <failure>)
NOT_A_VERDICT = ("error", "interrupted", "incomplete")


def write_report(run_dir: Path, metrics: dict, plot_data: PlotData | None, plotter=None) -> list[Path]:
    """Write every report file of a run; returns their paths.

    Args:
        plot_data: the plots' series, as the run's accumulator kept them (None: no plots).
        plotter: the run's plot worker (:class:`bench.plot_worker.PlotWorker`); None (or a
            worker that fails): the plots are drawn in this process.

    Raises:
        OutputError: a file cannot be written.
    """
    run_dir = Path(run_dir)
    paths = [run_dir / name for name in OUTPUTS]
    try:
        paths[0].write_text(json.dumps(metrics, indent=2, default=_json_default))
        paths[1].write_text(summary_markdown(metrics))
        paths[2].write_bytes(junit_xml(metrics))
        plots = plotter.draw(run_dir, metrics, plot_data) if plotter is not None and plot_data is not None else None
        paths += plots if plots is not None else write_plots(run_dir, metrics, plot_data)
    except OSError as exc:
        raise OutputError(f"{run_dir}: cannot write the report: {exc.strerror or exc}") from exc
    return paths


def remove_outputs(run_dir: Path) -> None:
    """Remove what a previous report wrote (so no stale plot outlives the frames it showed)."""
    run_dir = Path(run_dir)
    try:
        for name in OUTPUTS:
            (run_dir / name).unlink(missing_ok=True)
        if (run_dir / PLOTS).is_dir():
            shutil.rmtree(run_dir / PLOTS)
    except OSError as exc:
        raise OutputError(f"{run_dir}: cannot remove the previous report: {exc.strerror or exc}") from exc


def rebuild_report(run_dir: Path | None = None, *, log: Path | None = None, scenario: str | None = None,
                   out: Path | None = None, log_channel: str | None = None, time_base: str = "auto",
                   catalogue: dict | None = None) -> dict:
    """Recompute metrics and reports from a bus log alone.

    Args:
        run_dir: a run folder: its log (unless ``log``), its ``scenario.json`` (unless
            ``scenario``), ``run.json`` for how the run ended, and where the report goes (unless
            ``out``).
        log: a bus log of any format :func:`bench.logs.read_log` reads, recorded by any tool.
        scenario: the scenario that was run (a built-in name, a TOML file or a run folder's
            ``scenario.json``); needed with ``log`` alone.
        out: where the report goes; default the run folder, or ``<log>-report`` beside the log.
        log_channel: the log's channel that is the bench's bus (a log with several channels).
        time_base: "auto" (virtual time from a lockstep log's sync frames) or "log".
        catalogue: ``{"dbc": ..., "mapping": ...}`` to decode the log with instead of the catalogue
            the scenario names (``report --dbc/--mapping``).

    Raises:
        ConfigError: the folder, the scenario or the log cannot be used at all (missing,
            unreadable, not what it should be), or ``out`` cannot be written in; nothing is
            written then.
        OutputError: the new report cannot be written.
    """
    if run_dir is None and log is None:
        raise ValueError("rebuild_report needs a run folder or a log")
    if run_dir is not None:
        run_dir = Path(run_dir)
        if not run_dir.is_dir():
            raise ConfigError(must_be("RUN_DIR", "a run folder", str(run_dir)))
    the_scenario = report_scenario(run_dir, scenario, catalogue)
    info = _lenient_json(run_dir / "run.json") if run_dir is not None else {}
    source = read_source(run_dir, log, log_channel=log_channel, time_base=time_base, scenario=the_scenario,
                         run_info=info)
    out = check_output_folder(Path(out) if out is not None else run_dir if run_dir is not None
                              else default_out(Path(log), "report"), "--out")
    bus = info.get("bus")
    acc = accumulator(the_scenario)
    for frame in source.frames:  # one by one, as the live run fed its own
        acc.add(frame)
    metrics = results(acc, bus=bus if isinstance(bus, dict) else None)
    metrics["log"] = {**source.as_dict(), "absent_messages": absent_messages(metrics)}
    metrics["run"] = _run_status(run_dir, info, source) if run_dir is not None else _log_status(source)
    if metrics["run"]["status"] != "completed":
        metrics["passed"] = False
    remove_outputs(out)
    try:
        write_report(out, metrics, acc.plot_data)
    finally:
        acc.plot_data.close()
    return metrics


def read_source(run_dir: Path | None, log: Path | None, *, log_channel: str | None = None,
                time_base: str = "auto", scenario: Scenario | None = None, messages=None,
                run_info: dict | None = None) -> BusLog:
    """The frames a report (or an export) is made from: ``log`` if given, else the run folder's log.

    29-bit frames of a foreign log are used when the scenario's catalogue (default: the
    project's) has 29-bit messages; otherwise they are counted as not used. ``run_info``: the
    run folder's ``run.json`` when the caller has read it already.
    """
    if log is None:
        info = run_info if run_info is not None else _lenient_json(Path(run_dir) / "run.json")
        return read_run_log(run_dir, time_base=time_base, tick_s=_lockstep_tick(info, scenario))
    if messages is None and scenario is not None:
        messages = scenario.mapping.catalogue.messages
    if messages is None:
        from hil_common.codec import Codec

        messages = Codec().db.messages
    extended = any(m.is_extended_frame for m in messages)
    reading = read_log(Path(log), channel=log_channel, extended_ids=extended, time_base=time_base)
    tick_s = scenario.lockstep_tick_s if scenario is not None and scenario.clock == "lockstep" else None
    return on_ticks(reading, time_base, tick_s)


def _lockstep_tick(info: dict, scenario: Scenario | None) -> float | None:
    """The tick of a lockstep run (run.json's clock, the scenario's tick); None otherwise."""
    if scenario is None or info.get("clock", "lockstep") != "lockstep":
        return None
    return scenario.lockstep_tick_s


def default_out(log: Path, kind: str) -> Path:
    """Where a report or export of a foreign log goes by default: ``<log name>-<kind>`` beside it."""
    return log.with_name(f"{log.stem}-{kind}")


def report_scenario(run_dir: Path | None, scenario: str | None, catalogue: dict | None = None) -> Scenario:
    """The scenario given (name, TOML or ``.json``), else the run folder's ``scenario.json``;
    with ``catalogue`` (``--dbc/--mapping``) as its [catalogue] table."""
    replace = {"catalogue": catalogue} if catalogue else None
    if scenario is None:
        if run_dir is None:
            raise ConfigError("`--scenario` is needed with --log: the scenario that was run (a built-in name, a TOML "
                              "file or a run folder's scenario.json)")
        return load_run_scenario(run_dir, catalogue)
    if str(scenario).lower().endswith(".json"):
        return load_json(scenario, "--scenario", replace=replace)
    return load(scenario, replace=replace)


def absent_messages(metrics: dict) -> list[str]:
    """The periodic messages the scenario expects that the log holds no frame of (their figures are not available)."""
    return sorted(name for name, m in metrics.get("messages", {}).items() if m.get("frames") == 0)


def _run_status(run_dir: Path, info: dict, reading: BusLog) -> dict:
    """How the run was made (``info``: its run.json) and how it ended; ``incomplete`` whenever the log is."""
    notes = []
    previous = _lenient_json(run_dir / "metrics.json").get("run", {})
    ended = info.get("ended") if isinstance(info.get("ended"), dict) else {}
    run = {k: previous[k] for k in ("clock", "bus", "processes", "real_ecu", "tick_s") if k in previous}
    run.update({k: info[k] for k in ("clock", "bus") if k in info})
    if not reading.complete:
        status, error = "incomplete", f"{reading.path.name} is {reading.describe()}"  # "... is incomplete: line 9 ..."
    elif ended.get("status"):
        status, error = ended["status"], ended.get("error")
    elif previous.get("status"):
        status, error = previous["status"], previous.get("error")
    else:
        status, error = "completed", None
        notes.append("run.json does not say how the run ended; the log is complete")
    return {**run, "status": status, "error": error, "notes": notes}


def _log_status(reading: BusLog) -> dict:
    """The run of a log recorded outside a run folder: all that is known is the log itself."""
    notes = [f"made from {reading.path} ({reading.format}) alone: no run.json, so how the run ended is not known"]
    if reading.time_base == "lockstep":
        notes.append("frame times are the lockstep ticks (of its LOCKSTEP_SYNC frames, or the scenario's tick grid)")
    status, error = ("completed", None) if reading.complete else \
        ("incomplete", f"{reading.path.name} is {reading.describe()}")
    return {"clock": "lockstep" if reading.time_base == "lockstep" else "realtime", "source": "log",
            "status": status, "error": error, "notes": notes}


def _lenient_json(path: Path) -> dict:
    """A JSON object the report only borrows from (``run.json``, the old ``metrics.json``); {} if unusable."""
    try:
        data = json.loads(read_text(path, path.name))
    except (ConfigError, json.JSONDecodeError):
        return {}
    return data if isinstance(data, dict) else {}


def load_run_scenario(run_dir: Path, catalogue: dict | None = None) -> Scenario:
    """The resolved scenario a run folder holds (with ``catalogue`` as its [catalogue] table when
    given); ConfigError naming ``scenario.json`` when it is bad. The catalogue and mapping are
    validated before anything is written."""
    return load_json(Path(run_dir) / "scenario.json", "scenario.json", replace={"catalogue": catalogue}
                     if catalogue else None)


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, tuple):
        return list(value)
    raise TypeError(f"not JSON serialisable: {value!r}")


# -- summary ---------------------------------------------------------------------------
def _fmt(value, scale=1.0, digits=3, unit=""):
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return f"{value * scale:.{digits}f}{unit}"


NOT_AVAILABLE = "n/a"


def _figure(shift: dict, key: str, scale: float = 1.0, digits: int = 3) -> str:
    """A shift's figure, or n/a when the ECU's catalogue does not carry what it needs."""
    if key in shift.get("not_available", {}):
        return NOT_AVAILABLE
    return _fmt(shift.get(key), scale, digits)


def summary_rows(metrics: dict) -> list[list[str]]:
    """One row per shift: the table a person reads (also used by the terminal summary)."""
    rows = []
    for s in metrics["shifts"]:
        rows.append([str(s["index"] + 1), s["kind"], _fmt(s["T"], 1, 2), _figure(s, "rms_error", MM),
                     _figure(s, "max_error", MM), _figure(s, "rms_error_vs_expected", MM),
                     _figure(s, "rms_pressure_error", MPA, 2), _fmt(s.get("opening_time")),
                     _fmt(s.get("closing_time")), _fmt(s.get("traction_interruption")),
                     "PASS" if s["passed"] else "FAIL"])
    return rows


def _result(verdict: dict) -> str:
    if verdict["passed"] is None:
        return f"{NOT_AVAILABLE} ({verdict.get('reason', 'not judged')})"
    return "PASS" if verdict["passed"] else "FAIL"


SUMMARY_HEADER = ["#", "kind", "T s", "rms mm", "max mm", "vs exp", "p2 MPa", "open s", "close s", "TI s",
                  "verdict"]
#: What the short headers mean (written under the table in summary.md).
SUMMARY_LEGEND = ("rms/max: x - x* (ECU reference) over the shift window; vs exp: rms of x against the bench's "
                  "expected trajectory; p2: rms of p2 - p2*; open/close: opening and closing time; TI: traction "
                  "interruption (x > 4.25 mm).")


def summary_markdown(metrics: dict) -> str:
    run = metrics.get("run", {})
    lines = [f"# Run {metrics['scenario']}: {'PASS' if metrics['passed'] else 'FAIL'}", ""]
    lines.append(f"- status: {run.get('status', 'unknown')}" + (f" ({run['error']})" if run.get("error") else ""))
    log = metrics.get("log", {})
    if log.get("path"):
        lines.append(f"- log: {log['path']} ({log.get('format')}" + (f", channel {log['channel']}" if log.get("channel")
                                                                    else "") + ")" + _log_times(log))
    if log and not log.get("complete", True):
        until = log.get("good_until")
        lines.append(f"- log: incomplete ({log.get('problem')}); the figures are over the frames up to "
                     + ("the start" if until is None else f"t = {until:.6f} s"))
    lines.append(f"- clock: {run.get('clock', 'unknown')}" + (f"; bus: {run['bus']}" if run.get("bus") else ""))
    catalogue = metrics.get("catalogue")
    if catalogue:
        lines.append(f"- catalogue: {catalogue['catalogue']} (mapping {catalogue['mapping']})")
        for quantity, reason in catalogue.get("not_available", {}).items():
            lines.append(f"- not available: {reason}; the figures and verdicts that need {quantity} are n/a")
    lines.append(f"- frames: {metrics['frames']}; time {metrics['t_start']:.3f} .. {metrics['t_end']:.3f} s")
    lines.append(f"- frames not used: {not_used_text(metrics)}")
    if log.get("events"):
        lines.append("- records that are not frames: " + ", ".join(f"{k} {v}" for k, v in log["events"].items()))
    if log.get("absent_messages"):
        lines.append(f"- not in the log: {', '.join(log['absent_messages'])} (what needs them is not available)")
    lines += [f"- note: {n}" for n in run.get("notes", [])]
    lines += ["", "## Shifts", "", "| " + " | ".join(SUMMARY_HEADER) + " |", "|" + "---|" * len(SUMMARY_HEADER)]
    lines += ["| " + " | ".join(r) + " |" for r in summary_rows(metrics)]
    lines += ["", SUMMARY_LEGEND]
    lines += ["", "## Verdicts", "", "| verdict | value | limit | result |", "|---|---|---|---|"]
    for s in metrics["shifts"]:
        for v in s["verdicts"]:
            lines.append(f"| shift {s['index'] + 1} {v['name']} | {_fmt_any(v['value'])} | {_fmt_any(v['limit'])} | "
                         f"{_result(v)} |")
    for v in metrics["verdicts"]:
        lines.append(f"| run {v['name']} | {_fmt_any(v['value'])} | {_fmt_any(v['limit'])} | {_result(v)} |")
    lines += ["", "## Messages", "", "| message | frames | rate [Hz] | cycle mean [ms] | jitter std [ms] | "
              "max [ms] | timeouts | E2E errors (crc/rep/jump) |", "|---|---|---|---|---|---|---|---|"]
    for name, m in metrics["messages"].items():
        e2e = m.get("e2e")
        e2e_text = f"{e2e['errors']} ({e2e['crc_errors']}/{e2e['repeated']}/{e2e['jumps']})" if e2e else "-"
        lines.append(f"| {name} | {m['frames']} | {m['rate_hz']:.1f} | {_fmt(m['cycle_mean_s'], 1e3)} | "
                     f"{_fmt(m['cycle_std_s'], 1e3)} | {_fmt(m['cycle_max_s'], 1e3)} | {m['timeouts']} | {e2e_text} |")
    lines += bus_load_lines(metrics.get("bus_load"))
    lines += runtime_markdown(metrics)
    if metrics["ecu_events"]:
        lines += ["", "## ECU state changes", ""]
        lines += [f"- {e['t']:.4f} s: {e['state']} (fault {e['fault']})" for e in metrics["ecu_events"]]
    return "\n".join(lines) + "\n"


def _log_times(log: dict) -> str:
    if log.get("time_base") == "lockstep":
        return "; times: the lockstep ticks (its LOCKSTEP_SYNC frames, or the scenario's tick grid)"
    return f"; times from its start{' (' + log['start'] + ')' if log.get('start') else ''}"


#: How summary.md names the reasons a frame is not used.
NOT_USED_NAMES = {"error_frames": "error frames", "remote_frames": "remote frames",
                  "other_channels": "on other channels", "extended_ids": "with 29-bit ids",
                  "unknown_ids": "with ids not in the catalogue", "wrong_length": "of the wrong length"}


def not_used_counts(metrics: dict) -> dict[str, int]:
    """Frames the report could not use, by reason (the log reader's and the decoder's), with a count > 0."""
    counts: dict[str, int] = {}
    reasons = {**metrics.get("log", {}).get("not_used", {}), **metrics.get("bad_frames", {})}
    for reason, value in reasons.items():
        n = sum(value.values()) if isinstance(value, dict) else int(value)
        if n:
            counts[reason] = n
    return counts


def not_used_text(metrics: dict) -> str:
    """``none``, or each reason with its count and, for ids, channels and messages, which."""
    reasons = {**metrics.get("log", {}).get("not_used", {}), **metrics.get("bad_frames", {})}
    parts = []
    for reason, n in not_used_counts(metrics).items():
        detail = reasons[reason]
        which = f" ({', '.join(f'{k}: {v}' for k, v in detail.items())})" if isinstance(detail, dict) else ""
        parts.append(f"{n} {NOT_USED_NAMES.get(reason, reason.replace('_', ' '))}{which}")
    return "; ".join(parts) or "none"


def bus_load_lines(load: dict | None) -> list[str]:
    """The bus-load section of summary.md: total and per message, and whether it was checked."""
    if not load:
        return []
    data = f", data phase {load['data_bitrate'] / 1e6:g} Mbit/s" if load.get("data_bitrate") else ""
    lines = ["", "## Bus load", "", f"{load['total']:.1%} of the bus{data}: {load['note']}.", "",
             "| message | period [ms] | bits (worst case) | frame | load |", "|---|---|---|---|---|"]
    for name, m in sorted(load["messages"].items(), key=lambda kv: -kv[1]["load"]):
        frame = ("FD" + (" BRS" if m.get("data_bits") else "")) if m.get("fd") else "classic"
        lines.append(f"| {name} | {m['period_s'] * 1e3:g} | {m['bits']} | {frame} | {m['load']:.2%} |")
    return lines


def _fmt_any(value):
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


# -- junit -----------------------------------------------------------------------------
def junit_xml(metrics: dict) -> bytes:
    """One test case per shift verdict and per run verdict; a run that did not complete adds a case.

    A run the ECU failed (``failed``) is a ``<failure>``; one the bench could not judge (``error``:
    infrastructure; ``interrupted``; ``incomplete``: the log is cut short) is an ``<error>``.
    """
    run = metrics.get("run", {})
    status = run.get("status", "completed")
    verdict = "skipped" if status in NOT_A_VERDICT else "failure"  # no verdict on a run the bench could not judge
    cases = []
    for s in metrics["shifts"]:
        for v in s["verdicts"]:
            cases.append((f"shift {s['index'] + 1} ({s['kind']} T={s['T']:g} s)", v, verdict))
    cases += [("run", v, verdict) for v in metrics["verdicts"]]
    if status != "completed":
        kind = "error" if status in NOT_A_VERDICT else "failure"
        cases.append(("run", {"name": "completed", "passed": False, "value": status, "limit": "completed",
                              "message": f"{status}: {run.get('error')}"}, kind))
    cases = [(c, v, "skipped" if v["passed"] is None else kind) for c, v, kind in cases]
    failed = [kind for _, v, kind in cases if not v["passed"]]
    suite = ET.Element("testsuite", name=f"clutch-bench.{metrics['scenario']}", tests=str(len(cases)),
                       failures=str(failed.count("failure")), errors=str(failed.count("error")),
                       skipped=str(failed.count("skipped")))
    for classname, v, kind in cases:
        case = ET.SubElement(suite, "testcase", classname=classname, name=v["name"])
        if not v["passed"]:
            text = v.get("message") or f"value {_fmt_any(v['value'])} exceeds limit {_fmt_any(v['limit'])}"
            if v["passed"] is None:
                text = f"not available: {v.get('reason', 'not judged')}"
            elif kind == "skipped":
                text = f"not judged (run {status}): {text}"
            ET.SubElement(case, kind, message=text).text = text
    return ET.tostring(ET.ElementTree(suite).getroot(), encoding="utf-8", xml_declaration=True)
