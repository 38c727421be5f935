"""The closed loop on the full-order plant: the paper's trends (docs/model.md 8.3) and headline pair."""

import functools

import pytest

from bench.offline import ShiftRequest, benchmark_shift, run_closed_loop
from plant_emulator.config import PlantConfig
from soft_ecu.ecu_logic import ShiftCommand

PIPELINES = ("short-rigid", "long-rigid", "short-flexible", "long-flexible")
PAPER_RMS = 0.55e-3


@functools.lru_cache(maxsize=None)
def shift(pipeline: str, Ts: float, T: float):
    return benchmark_shift(PlantConfig.from_preset(pipeline), Ts, T)


def rms(pipeline, Ts, T):
    return shift(pipeline, Ts, T).shifts[0].rms_error


@pytest.mark.parametrize("pipeline", PIPELINES)
def test_rms_error_falls_as_the_shift_time_grows(pipeline):
    errors = [rms(pipeline, 0.2e-3, T) for T in (0.25, 0.7, 1.3)]
    assert errors[0] > errors[1] > errors[2] > 0


def test_short_rigid_worsens_as_the_sampling_time_grows():
    errors = [rms("short-rigid", Ts, 0.7) for Ts in (0.2e-3, 2e-3, 5e-3, 10e-3)]
    assert errors[0] <= errors[1] * 1.01 and errors[1] < errors[2] < errors[3]
    assert errors[3] > 2 * errors[0]  # mostly above 2 ms (docs/model.md 8.3 item 3)


def test_long_flexible_is_almost_flat_in_ts_and_the_worst_line():
    errors = [rms("long-flexible", Ts, 0.7) for Ts in (0.2e-3, 2e-3, 5e-3, 10e-3)]
    assert max(errors) < 1.15 * min(errors)
    others = [rms(p, 0.2e-3, 0.7) for p in ("long-rigid", "short-flexible", "short-rigid")]
    assert errors[0] > 2 * max(others)  # lf much worse than lr, lr worse than sf and sr (8.3 item 5)
    assert others[0] > others[1] and others[0] > others[2]


@pytest.mark.parametrize("pipeline", PIPELINES)
@pytest.mark.parametrize("T", [0.4, 0.7, 1.3])
def test_nothing_saturates_for_shift_times_of_0_4_s_and_more(pipeline, T):
    result = shift(pipeline, 0.2e-3, T)
    assert result.saturated_fraction[0] == 0.0
    assert result.peaks["i"] < 2.0


@pytest.mark.parametrize("pipeline", PIPELINES)
def test_traction_interruption_at_0_25_s_is_under_0_3_s(pipeline):
    assert shift(pipeline, 0.2e-3, 0.25).shifts[0].traction_interruption < 0.3


def test_headline_pair_within_40_percent_of_the_papers_0_55_mm():
    lf, sr = rms("long-flexible", 0.2e-3, 0.7), rms("short-rigid", 10e-3, 0.7)
    assert abs(lf - PAPER_RMS) < 0.4 * PAPER_RMS
    assert abs(sr - PAPER_RMS) < 0.4 * PAPER_RMS


def test_timings_follow_the_reference():
    s = shift("short-rigid", 0.2e-3, 0.7).shifts[0]
    # x* reaches 7.8 mm at 0.371 T after t0 (docs/model.md 8.1); the plant follows closely at 0.2 ms
    assert s.opening_time == pytest.approx(0.371 * 0.7, abs=0.02)
    assert s.traction_interruption == pytest.approx(0.529 * 0.7, abs=0.02)


def test_computation_delay_degrades_the_slow_sampling_case():
    cfg = PlantConfig.from_preset("short-rigid")
    plain = benchmark_shift(cfg, 10e-3, 0.7).shifts[0].rms_error
    delayed = benchmark_shift(cfg, 10e-3, 0.7, computation_delay=True).shifts[0].rms_error
    assert delayed > plain


def test_open_then_close_requests_are_served_in_order():
    cfg = PlantConfig.from_preset("short-rigid")
    reqs = [ShiftRequest(0.05, ShiftCommand.OPEN, 0.5), ShiftRequest(0.6, ShiftCommand.CLOSE, 0.5)]
    result = run_closed_loop(cfg, 1e-3, reqs, 1.2)
    opened, closed = result.shifts
    assert opened.kind == "open" and opened.opening_time is not None and opened.opening_time < 0.3
    assert closed.kind == "close" and closed.closing_time is not None and closed.closing_time < 0.35
    assert result.trace.x[-1] < 0.2e-3
