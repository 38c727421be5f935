"""Sensor models: ideal by default, each effect does what it says."""

import numpy as np
import pytest

from plant_emulator.config import PlantConfig
from plant_emulator.plant import Plant
from plant_emulator.sensors import ChannelConfig, SensorBank, SensorConfig


def _run(sensors, n=400, dt=1e-3, current=1.4):
    plant = Plant(PlantConfig(), sensors)
    meas, truth = [], []
    for _ in range(n):
        s = plant.advance(current, dt)
        meas.append(s.sensors)
        truth.append((s.truth.x, s.truth.p2, plant.config.ps, s.truth.i))
    return np.array(meas), np.array(truth)


def test_default_sensors_are_exact():
    meas, truth = _run(None)
    assert np.array_equal(meas, truth)
    meas2, _ = _run(SensorConfig())
    assert np.array_equal(meas2, truth)


def test_noise_has_requested_std_and_is_reproducible():
    cfg = SensorConfig(p2=ChannelConfig(noise_std=5e3), seed=7)
    meas, truth = _run(cfg)
    err = meas[:, 1] - truth[:, 1]
    assert np.std(err) == pytest.approx(5e3, rel=0.15)
    assert abs(np.mean(err)) < 5e3 * 4 / np.sqrt(len(err))
    assert np.array_equal(meas[:, [0, 2, 3]], truth[:, [0, 2, 3]])  # other channels untouched
    again, _ = _run(cfg)
    assert np.array_equal(again, meas)
    other, _ = _run(SensorConfig(p2=ChannelConfig(noise_std=5e3), seed=8))
    assert not np.array_equal(other, meas)


def test_quantisation_rounds_to_step():
    q = 0.01e-3
    meas, truth = _run(SensorConfig(position=ChannelConfig(quant=q)))
    np.testing.assert_allclose(meas[:, 0] / q, np.round(meas[:, 0] / q), atol=1e-9)
    assert np.max(np.abs(meas[:, 0] - truth[:, 0])) <= q / 2 + 1e-15
    assert np.any(meas[:, 0] != truth[:, 0])


def test_first_order_lag_on_a_step():
    bank = SensorBank(SensorConfig(current=ChannelConfig(tau=2e-3)))
    bank.reset((0.0, 0.0, 0.0, 0.0))
    out = [bank.measure((0.0, 0.0, 0.0, 1.0), 0.5e-3).i for _ in range(8)]
    t = 0.5e-3 * np.arange(1, 9)
    np.testing.assert_allclose(out, 1.0 - np.exp(-t / 2e-3), rtol=1e-12)


def test_lag_delays_measured_position():
    meas, truth = _run(SensorConfig(position=ChannelConfig(tau=5e-3)), n=200)
    rising = truth[:, 0] > 1e-4
    assert np.all(meas[rising, 0] < truth[rising, 0])


def test_invalid_channel_rejected():
    with pytest.raises(ValueError, match=r"ChannelConfig.noise_std: expected"):
        ChannelConfig(noise_std=-1.0)
    with pytest.raises(ValueError, match=r"ChannelConfig.tau: expected"):
        ChannelConfig(tau=float("nan"))
