"""The matrix's files: ``faults.csv`` (every column), ``faults.md`` (the table a person reads) and
``faults.junit.xml`` (one test case per fault: a failed verdict is a ``<failure>``, a run the bench
could not make an ``<error>``, a fault the ECU cannot observe ``<skipped>`` with the reason)."""

from __future__ import annotations

import csv
import io
import json
import xml.etree.ElementTree as ET
from pathlib import Path

from bench.faults.judge import ERROR, FAIL, NOT_OBSERVABLE, PASS
from hil_common.errors import OutputError

CSV_NAME, MD_NAME, JUNIT_NAME, JSON_NAME = "faults.csv", "faults.md", "faults.junit.xml", "faults.json"
COLUMNS = ("fault", "group", "description", "at_s", "duration_s", "expected", "detected", "t_detect_ms",
           "deadline_ms", "reaction", "limits", "degradation_rms_mm", "degradation_max_mm", "run_status", "verdict",
           "reasons", "expectation_source", "run_dir", "wall_s")
MD_COLUMNS = (("fault", "fault"), ("expected", "expected code"), ("detected", "detected code"),
              ("t_detect_ms", "detection [ms]"), ("deadline_ms", "deadline [ms]"), ("reaction", "reaction"),
              ("limits", "plant limits"), ("degradation_rms_mm", "deviation rms [mm]"), ("verdict", "verdict"))


def counts(rows: list[dict]) -> dict[str, int]:
    out = {PASS: 0, FAIL: 0, NOT_OBSERVABLE: 0, ERROR: 0}
    for r in rows:
        out[r["verdict"]] += 1
    return out


def write_outputs(folder: Path, rows: list[dict], meta: dict) -> list[Path]:
    """Write the matrix's files into ``folder``; returns their paths.

    Raises:
        OutputError: a file cannot be written.
    """
    paths = [folder / CSV_NAME, folder / MD_NAME, folder / JUNIT_NAME, folder / JSON_NAME]
    try:
        paths[0].write_text(csv_text(rows), encoding="utf-8")
        paths[1].write_text(markdown(rows, meta), encoding="utf-8")
        paths[2].write_bytes(junit_xml(rows, meta))
        paths[3].write_text(json.dumps({**meta, "counts": counts(rows), "rows": rows}, indent=2), encoding="utf-8")
    except OSError as exc:
        raise OutputError(f"{folder}: cannot write the fault matrix: {exc.strerror or exc}") from exc
    return paths


def csv_text(rows: list[dict]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: r.get(k, "") for k in COLUMNS})
    return buf.getvalue()


def _cell(value) -> str:
    return str(value).replace("|", "\\|").replace("\n", " ") if value not in (None, "") else "-"


def markdown(rows: list[dict], meta: dict) -> str:
    n = counts(rows)
    lines = [f"# Fault matrix ({meta.get('ecu', 'soft ECU')})", "",
             f"{len(rows)} cases: {n[PASS]} passed, {n[FAIL]} failed, {n[NOT_OBSERVABLE]} not observable, "
             f"{n[ERROR]} errors. Lockstep runs on the embedded bus unless stated; times from the injection.", "",
             "| " + " | ".join(title for _, title in MD_COLUMNS) + " |",
             "|" + "---|" * len(MD_COLUMNS)]
    for r in rows:
        lines.append("| " + " | ".join(_cell(r.get(key)) for key, _ in MD_COLUMNS) + " |")
    failed = [r for r in rows if r["verdict"] in (FAIL, ERROR)]
    if failed:
        lines += ["", "## Failures", ""] + [f"- **{r['fault']}**: {r['reasons']}" for r in failed]
    unobservable = [r for r in rows if r["verdict"] == NOT_OBSERVABLE]
    if unobservable:
        lines += ["", "## Not observable by the ECU", ""]
        lines += [f"- **{r['fault']}** ({r['description']}): {r['expectation_source']}" for r in unobservable]
    lines += ["", "## Cases", ""]
    lines += [f"- **{r['fault']}**: {r['description']} (at {r['at_s']} s for {r['duration_s']} s; run "
              f"`{Path(r['run_dir']).name if r['run_dir'] else '-'}`)" for r in rows]
    return "\n".join(lines) + "\n"


def junit_xml(rows: list[dict], meta: dict) -> bytes:
    n = counts(rows)
    suite = ET.Element("testsuite", name="clutch-bench.faults", tests=str(len(rows)), failures=str(n[FAIL]),
                       errors=str(n[ERROR]), skipped=str(n[NOT_OBSERVABLE]))
    for r in rows:
        case = ET.SubElement(suite, "testcase", classname=f"faults.{r['group']}", name=r["fault"],
                             time=str(r.get("wall_s") or 0))
        summary = (f"expected {r['expected'] or '-'}, detected {r['detected'] or '-'} after "
                   f"{r['t_detect_ms'] or '-'} ms (deadline {r['deadline_ms'] or '-'} ms); reaction {r['reaction']}; "
                   f"{r['limits']}")
        if r["verdict"] == FAIL:
            ET.SubElement(case, "failure", message=r["reasons"]).text = summary
        elif r["verdict"] == ERROR:
            ET.SubElement(case, "error", message=r["reasons"]).text = summary
        elif r["verdict"] == NOT_OBSERVABLE:
            ET.SubElement(case, "skipped", message=f"not observable: {r['expectation_source']}")
        ET.SubElement(case, "system-out").text = summary
    return ET.tostring(suite, encoding="utf-8", xml_declaration=True)
