"""Figures computed frame by frame in bounded memory: the same as over the whole record at once."""

from __future__ import annotations

import numpy as np
import pytest

import bench.shift_window as shift_window
from bench.indexes import shift_indexes, tracking_error
from bench.metrics import evaluate
from bench.plot_data import Envelope
from bench.shift_window import ShiftRecord, ShiftWindow

import synthetic_logs as syn


def _trajectory(tail_s: float):
    """The synthetic shift's x and x* (1 ms samples), then ``tail_s`` of idling closed."""
    t = np.arange(0.0, 1.4 + tail_s, syn.DT)
    x_ref = np.array([syn.x_ref(v) for v in t])
    x = x_ref + np.where((t >= syn.T0) & (t <= syn.T0 + syn.T), syn.OFFSET, 0.0)
    return t, x, x_ref


def test_a_shift_followed_by_a_long_idle_keeps_a_bounded_buffer_and_the_same_figures(monkeypatch):
    monkeypatch.setattr(shift_window, "CHUNK", 500)
    t, x, x_ref = _trajectory(tail_s=30.0)
    record = ShiftRecord(0, 1, "full", syn.T, syn.T0)
    window = ShiftWindow(record)
    first, longest = 0, 0  #: the buffer up to the tracking window's end (it needs them all), and after
    for tk, xk, rk in zip(t, x, x_ref):
        window.add_position(float(tk), float(xk), float(rk))
        if tk <= record.window_end + 1e-9:
            first = max(first, len(window.t))
        else:
            longest = max(longest, len(window.t))
    window.close()
    assert first == int(round((record.window_end - syn.T0) / syn.DT)) + 1
    assert longest < 500 and window.reduced  # 30 s of idling went through the buffer, 500 samples at a time
    assert len(window.t) == 0
    whole = shift_indexes(t, x, x_ref, kind="full", T=syn.T, t0=syn.T0)
    figures = window.figures()
    assert (figures["rms_error"], figures["max_error"], figures["samples"]) == \
        (whole.rms_error, whole.max_error, whole.samples)
    assert figures["opening_time"] == whole.opening_time and figures["closing_time"] == whole.closing_time
    assert figures["traction_interruption"] == pytest.approx(whole.traction_interruption, rel=1e-12)
    assert figures["rms_error"] == pytest.approx(syn.RMS, abs=2.5e-7)
    assert figures["traction_interruption"] == pytest.approx(syn.TRACTION, abs=1e-5)


def test_a_shift_takes_samples_from_its_request_to_the_next():
    t, x, x_ref = _trajectory(tail_s=0.0)
    record = ShiftRecord(0, 1, "full", syn.T, syn.T0, t_until=0.9)
    window = ShiftWindow(record)
    for tk, xk, rk in zip(t, x, x_ref):
        window.add_position(float(tk), float(xk), float(rk))
    window.close()
    inside = t <= 0.9
    whole = shift_indexes(t[inside], x[inside], x_ref[inside], kind="full", T=syn.T, t0=syn.T0, t_until=0.9)
    assert window.figures()["samples"] == whole.samples == int(np.sum((t >= syn.T0 - 1e-12) & inside))
    assert window.figures()["rms_error"] == whole.rms_error
    rms, _, _ = tracking_error(t[inside], x[inside], x_ref[inside], syn.T0, syn.T0 + 0.85 * syn.T)
    assert whole.rms_error == rms


def test_figures_do_not_depend_on_how_the_shift_was_reduced(monkeypatch):
    whole = evaluate(syn.frames(), syn.scenario())
    monkeypatch.setattr(shift_window, "CHUNK", 64)
    chunked = evaluate(syn.frames(), syn.scenario())
    a, b = whole["shifts"][0], chunked["shifts"][0]
    for key in ("rms_error", "max_error", "opening_time", "closing_time", "samples", "rms_error_vs_expected"):
        assert a[key] == b[key], key
    assert a["traction_interruption"] == pytest.approx(b["traction_interruption"], rel=1e-12)
    assert whole["messages"] == chunked["messages"] and whole["ecu_events"] == chunked["ecu_events"]


def test_the_envelope_keeps_every_extreme_in_a_bounded_number_of_buckets():
    rng = np.random.default_rng(7)
    t = np.arange(200_000) * 1e-3
    y = rng.normal(size=t.size)
    y[123_456] = 25.0  # one spike: the envelope must show it
    env = Envelope(buckets=256)
    for tk, yk in zip(t, y):
        env.add(float(tk), float(yk))
    assert len(env.index) <= 256
    assert max(env.hi) == 25.0 and min(env.lo) == y.min()
    k = np.floor((t - t[0]) / env.width).astype(int)  # each sample inside its bucket's band
    lo, hi = dict(zip(env.index, env.lo)), dict(zip(env.index, env.hi))
    assert all(lo[b] <= v <= hi[b] for b, v in zip(k[::997], y[::997]))
    ts, ys = env.series()
    assert ts.size == ys.size == 2 * len(env.index)


def _eventful_frames() -> list:
    """The synthetic shift, plus what a run can bring: a second request, state and fault changes (some
    without a bench name), unknown identifiers, a wrong length, frames a hair apart within an instant."""
    from bench.recorder import Frame

    status = syn.CODEC["ECU_STATUS"]
    out = list(syn.frames())
    out.append(syn._frame(0.9, "SHIFT_REQUEST", {"ShiftCommand": 1, "ShiftRequestId": 2, "ShiftTime": 0.3}))
    for k, (t, state, fault) in enumerate([(0.05, 1, 0), (0.3005, 3, 5), (0.4005, 9, 5), (0.5005, 3, 200),
                                           (0.6005, 2, 0), (0.6015, 2, 0)]):
        out.append(syn._frame(t, "ECU_STATUS", {"EcuState": state, "FaultCode": fault, "StatusRequestId": 1,
                                                "StatusCounter": k, "PositionRef": 1e-3, "PressureRef": 1e6,
                                                "ValveSaturated": 0, "EcuFramesRejected": 0, "EcuValuesClipped": 0}))
    out += [Frame(0.2, 0x7FF, b"\1\2", True), Frame(0.25, 0x1234567, bytes(12), True, True, True),
            Frame(0.7, 0x7FF, b"", True), Frame(0.8, status.frame_id, bytes(7), True)]
    hair = [Frame(f.t + 5e-13, f.arbitration_id, f.data, f.is_rx) for f in out if 0.5 < f.t < 0.52]
    apart = [Frame(f.t + 3e-12, f.arbitration_id, f.data, f.is_rx) for f in out if 0.53 < f.t < 0.54]
    return sorted(out + hair + apart, key=lambda f: f.t)


def _everything(acc) -> str:
    import json

    from bench.metrics import results

    figures = results(acc, bus_load={})
    plots = acc.plot_data
    curves = [(record.index, {q: (t.tolist(), y.tolist()) for q, (t, y) in c.items()}) for record, c in plots.shifts()]
    env = plots.tracking
    return json.dumps([figures, curves, env.origin, env.width, env.index, env.lo, env.hi], default=str)


@pytest.mark.parametrize("size", [1, 3, 64, 4096])
@pytest.mark.parametrize("steps_back", [False, True])
@pytest.mark.parametrize("compiled", [False, True])
def test_chunks_give_the_figures_and_plots_frame_by_frame_feeding_gives(monkeypatch, size, steps_back, compiled):
    from bench.metrics import accumulator
    from bench.recorder import FrameChunk

    monkeypatch.setattr(shift_window, "CHUNK", 50)  # the windows reduced part-way, as in a long run
    frames = _eventful_frames()
    if steps_back:  # a clock stepped back (realtime): such a chunk is taken frame by frame
        frames[700], frames[900] = frames[900], frames[700]
    scenario = syn.scenario()
    one = accumulator(scenario)
    for f in frames:
        one.add(f)
    chunked = accumulator(scenario, compiled=compiled)
    for k in range(0, len(frames), size):
        chunked.add_chunk(FrameChunk.from_frames(frames[k:k + size]))
    expected, got = _everything(one), _everything(chunked)
    assert '"unmapped_values": {"ecu_state=9": 1, "fault_code=200": 2}' in expected
    assert '"unknown_ids": {"0x7ff": 2, "0x1234567x": 1}' in expected and '"wrong_length": {"ECU_STATUS": 1}' in expected
    assert got == expected


def test_the_expected_trajectories_are_computed_when_the_accumulator_is_made():
    """Not in a realtime run's loop when a shift's window closes (about 50 ms each)."""
    from bench import shift_window
    from bench.metric_stream import RunAccumulator
    from bench.scenario import load

    scenario = load("demo")
    shift_window._expected.cache_clear()
    RunAccumulator(scenario, timeout_factor=3.0)
    cached = shift_window._expected.cache_info().currsize
    assert cached == len({(s.command, s.T) for s in scenario.shifts}) > 0


@pytest.mark.parametrize("size", [1, 5, 4096])
@pytest.mark.parametrize("compiled", [False, True])
def test_chunks_count_every_e2e_status_as_frame_by_frame_feeding_does(size, compiled):
    """CRC errors, repeated and lost frames: the compiled chunk check (hil_common.frame_kernel.check_e2e_many)
    counts what the receiver's own check counts (a jump beyond the maximum delta cannot happen with
    these catalogues' 14 of 15: tests/test_frame_kernel.py counts those)."""
    from bench.metrics import accumulator, results
    from bench.recorder import FrameChunk, Frame

    protected = {syn.CODEC["SENSOR_FRAME"].frame_id, syn.CODEC["VALVE_COMMAND"].frame_id}
    frames, k = [], 0
    for f in syn.frames():
        if f.arbitration_id not in protected:
            frames.append(f)
            continue
        k += 1
        if k % 97 == 0:  # lost
            continue
        data = bytearray(f.data)
        if k % 89 == 0:
            data[0] ^= 0x04  # the CRC byte
        frames.append(Frame(f.t, f.arbitration_id, bytes(data), f.is_rx))
        if k % 101 == 0:  # repeated
            frames.append(Frame(f.t + 1e-4, f.arbitration_id, bytes(data), f.is_rx))
    frames.sort(key=lambda f: f.t)
    scenario = syn.scenario()
    one, chunked = accumulator(scenario), accumulator(scenario, compiled=compiled)
    for f in frames:
        one.add(f)
    for i in range(0, len(frames), size):
        chunked.add_chunk(FrameChunk.from_frames(frames[i:i + size]))
    expected = results(one, bus_load={})["messages"]
    e2e = {name: m["e2e"] for name, m in expected.items() if "e2e" in m}
    assert set(e2e) == {"SENSOR_FRAME", "VALVE_COMMAND"}
    for counts in e2e.values():
        assert counts["crc_errors"] > 1 and counts["repeated"] > 0 and counts["lost_frames"] > 1
    assert results(chunked, bus_load={})["messages"] == expected
