"""The demo run's logs as the field's tools take them: asammdf, python-can's readers, asc2log.

asammdf opens ``bus.mf4``, extracts the signals with the project's DBC and gets what the bench's
own decoding (cantools) of the same frames gives; ASC, BLF and MF4 hold the same frames at the
same absolute times, from the run's real start; a pinned epoch makes the files bit-identical.
"""

import logging
import os
import shutil
import subprocess
import sys
from datetime import datetime, timedelta, timezone

import can
import numpy as np
import pytest
from asammdf import MDF

from bench.orchestrator import Orchestrator, RunOptions
from bench.recorder import Recorder, asc_date, read_log
from bench.scenario import from_dict, load
from hil_common import contract
from hil_common.bus import embedded_settings
from hil_common.codec import Codec

CODEC = Codec()


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    before = datetime.now(timezone.utc)
    result = Orchestrator(load("demo"), embedded_settings(), RunOptions(logs_dir=tmp_path_factory.mktemp("logs"))).run()
    assert result.passed, result.error
    return result, before, datetime.now(timezone.utc)


def _bench_decoding(frames, scaling: bool):
    """Per message: times and values as the bench decodes them (cantools, no value tables)."""
    out = {}
    for f in frames:
        m = CODEC.db.get_message_by_frame_id(f.arbitration_id)
        t, values = out.setdefault(m.name, ([], {s.name: [] for s in m.signals}))
        t.append(f.t)
        for name, value in m.decode(f.data, decode_choices=False, scaling=scaling).items():
            values[name].append(value)
    return out


def test_asammdf_extracts_the_demo_signals_with_the_dbc_as_the_bench_decodes_them(demo_run):
    result, _, _ = demo_run
    frames = read_log(result.run_dir / "bus.asc")
    physical, raw = _bench_decoding(frames, scaling=True), _bench_decoding(frames, scaling=False)
    with MDF(result.run_dir / "bus.mf4") as mdf:
        assert mdf.version == "4.10"
        data, name, _ = mdf.extract_attachment(0)
        assert name.name == "clutch.dbc" and data == contract.dbc_path().read_bytes()  # the DBC travels along
        signals = mdf.extract_bus_logging({"CAN": [(str(contract.dbc_path()), 0)]})
    try:
        compared = 0
        for message, (t, values) in physical.items():
            for name, samples in values.items():
                where = f"{message}.{name}"
                got = signals.get(f"CAN1.{where}", raw=True)
                np.testing.assert_allclose(got.timestamps, t, rtol=0, atol=1e-9, err_msg=where)
                np.testing.assert_array_equal(got.samples, raw[message][1][name], err_msg=where)
                if not CODEC.db.get_message_by_name(message).get_signal_by_name(name).choices:
                    converted = signals.get(f"CAN1.{where}").samples  # asammdf's own scaling
                    np.testing.assert_allclose(converted, samples, rtol=1e-12, atol=1e-15, err_msg=where)
                compared += 1
    finally:
        signals.close()
    # every signal of every message the demo sends (it injects no fault and sends no configuration; its
    # nodes are hosted by the bench, which steps them without lockstep frames)
    assert set(physical) == {m.name for m in CODEC.db.messages} - {"PLANT_CONFIG", "PLANT_FAULT", "LOCKSTEP_SYNC",
                                                                    "LOCKSTEP_ACK_PLANT", "LOCKSTEP_ACK_ECU"}
    assert compared == sum(len(CODEC.db.get_message_by_name(m).signals) for m in physical)


def test_asammdf_decodes_the_mf4_with_its_attached_dbc_by_itself(demo_run):
    # asammdf decodes bus logging with an attached database when it opens the file; the signal
    # names are unique across the catalogue, so each is found by its name alone.
    result, _, _ = demo_run
    raw = _bench_decoding(read_log(result.run_dir / "bus.asc"), scaling=False)
    with MDF(result.run_dir / "bus.mf4") as mdf:
        for message, (t, values) in raw.items():
            for name, samples in values.items():
                got = mdf.get(name, raw=True)
                np.testing.assert_allclose(got.timestamps, t, rtol=0, atol=1e-9, err_msg=name)
                np.testing.assert_array_equal(got.samples, samples, err_msg=name)
        assert mdf.get("TruePosition").unit == "m"


def test_asc_blf_and_mf4_hold_the_same_frames_from_the_real_start(demo_run):
    result, before, after = demo_run
    d = result.run_dir
    asc = list(can.ASCReader(str(d / "bus.asc"), relative_timestamp=False))
    blf = list(can.BLFReader(str(d / "bus.blf")))
    mf4 = list(can.MF4Reader(str(d / "bus.mf4")))
    assert len(asc) == len(blf) == len(mf4) > 16_000
    for a, b, m in zip(asc, blf, mf4):
        assert (a.arbitration_id, bytes(a.data), a.is_rx) == (b.arbitration_id, bytes(b.data), b.is_rx) == \
            (m.arbitration_id, bytes(m.data), m.is_rx)
        assert a.timestamp == pytest.approx(b.timestamp, abs=1e-6)
        assert a.timestamp == pytest.approx(m.timestamp, abs=1e-6)
    start = datetime.fromtimestamp(asc[0].timestamp, timezone.utc)  # the lockstep run's first frame is at t = 0
    assert before - timedelta(milliseconds=1) <= start <= after
    with MDF(d / "bus.mf4") as mdf:
        assert mdf.header.start_time == start
    header = (d / "bus.asc").read_text().splitlines()[:4]
    assert header[0] == f"date {asc_date(start)}" and header[3] == f"Begin Triggerblock {asc_date(start)}"
    assert start.year > 2000


def test_unpinned_runs_differ_in_their_dates_only_and_a_pinned_epoch_makes_them_identical(tmp_path):
    scenario = from_dict({"name": "short", "lead_in": 0.01, "shift": [{"command": "open", "T": 0.1, "dwell": 0.01}]})

    def run(**options):
        return Orchestrator(scenario, embedded_settings(), RunOptions(logs_dir=tmp_path, **options)).run().run_dir

    a, b = run(), run()
    lines_a, lines_b = (d.joinpath("bus.asc").read_text().splitlines() for d in (a, b))
    assert lines_a[4:] == lines_b[4:]  # every frame line: lockstep frames are bit-identical
    epoch = datetime(2000, 1, 1, 15, 30, 0, 250000, tzinfo=timezone.utc)
    c, e = run(log_epoch=epoch), run(log_epoch=epoch)
    for name in ("bus.asc", "bus.blf"):
        assert (c / name).read_bytes() == (e / name).read_bytes(), name
    assert (c / "bus.asc").read_text().splitlines()[4:] == lines_a[4:]
    assert list(can.BLFReader(str(c / "bus.blf")))[0].timestamp == epoch.timestamp()
    with MDF(c / "bus.mf4") as one, MDF(e / "bus.mf4") as other:  # MDF's file history keeps its write times
        assert one.header.start_time == other.header.start_time == epoch
        assert np.array_equal(one.get("CAN_DataFrame.DataBytes").samples, other.get("CAN_DataFrame.DataBytes").samples)


def test_without_asammdf_the_run_says_it_wrote_no_mf4(tmp_path, monkeypatch, caplog):
    monkeypatch.setitem(sys.modules, "asammdf", None)  # import asammdf now raises ImportError
    recorder = Recorder(tmp_path, lockstep=True)
    recorder.record(can.Message(arbitration_id=0x120, data=bytes(4), is_extended_id=False), 0.0, False)
    with caplog.at_level(logging.WARNING):
        recorder.close()
    assert not (tmp_path / "bus.mf4").exists() and (tmp_path / "bus.blf").is_file()
    assert "bus.mf4 not written: asammdf is not installed" in caplog.text
    assert [p.name for p in recorder.written] == ["bus.asc", "bus.blf"]


def _en_us_locale(tmp_path):
    """A compiled en_US locale for asc2log (it calls setlocale(LC_TIME, "en_US")); None if none can be made."""
    if shutil.which("localedef") is None:
        return None
    subprocess.run(["localedef", "-i", "en_US", "-f", "UTF-8", str(tmp_path / "en_US")], capture_output=True)
    return tmp_path if (tmp_path / "en_US").is_dir() else None


@pytest.mark.skipif(shutil.which("asc2log") is None,
                    reason="can-utils' asc2log is not installed (apt-get install can-utils)")
def test_asc2log_reads_the_log_date(tmp_path):
    locales = _en_us_locale(tmp_path)
    if locales is None:
        pytest.skip("no en_US locale for asc2log and localedef cannot build one")
    # an afternoon start: can-utils before 2024 (Debian 12's 2020.11) read only "pm" dates
    epoch = datetime(2026, 3, 4, 15, 4, 5, 678000, tzinfo=timezone.utc)
    recorder = Recorder(tmp_path, lockstep=True, log_epoch=epoch)
    for k in range(3):
        recorder.record(can.Message(arbitration_id=0x100 + k, data=bytes([k] * 8), is_extended_id=False), k * 0.25,
                        True)
    recorder.close()
    env = {**os.environ, "LOCPATH": str(locales)}  # the header is local time, as asc2log reads it
    out = subprocess.run(["asc2log", "-I", str(tmp_path / "bus.asc")], capture_output=True, text=True, env=env,
                         timeout=30)
    assert out.returncode == 0 and "Not able to determine" not in out.stderr, out.stderr
    stamps = np.array([float(line.split(")")[0][1:]) for line in out.stdout.splitlines()])
    assert stamps - stamps[0] == pytest.approx([0.0, 0.25, 0.5], abs=1e-6)
    # asc2log's date parser leaves tm_isdst uninitialised before mktime(), so its absolute time
    # can be an hour off; the date itself (day, time to the millisecond) is read.
    assert min(abs(stamps[0] - epoch.timestamp() - shift) for shift in (-3600, 0, 3600)) < 1e-6
