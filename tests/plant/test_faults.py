"""The plant's fault API (docs/faults.md): validation, injection and clearing, bounded physics."""

import math

import numpy as np
import pytest

from plant_emulator import kernel as K
from plant_emulator.config import PlantConfig
from plant_emulator.faults import PARAMETERS, Channel, FaultKind, FaultSpec
from plant_emulator.plant import Plant

PRESETS = ("sr", "lr", "sf", "lf")

#: one admissible spec of every kind (sensor kinds on the position channel)
EXAMPLES = {
    FaultKind.SENSOR_STUCK: FaultSpec(FaultKind.SENSOR_STUCK, Channel.POSITION, magnitude=3e-3),
    FaultKind.SENSOR_STUCK_LAST: FaultSpec(FaultKind.SENSOR_STUCK_LAST, Channel.POSITION),
    FaultKind.SENSOR_OFFSET: FaultSpec(FaultKind.SENSOR_OFFSET, Channel.POSITION, magnitude=1e-3),
    FaultKind.SENSOR_GAIN: FaultSpec(FaultKind.SENSOR_GAIN, Channel.POSITION, magnitude=0.1),
    FaultKind.SENSOR_NOISE: FaultSpec(FaultKind.SENSOR_NOISE, Channel.POSITION, magnitude=5e-5, seed=2),
    FaultKind.SENSOR_DRIFT: FaultSpec(FaultKind.SENSOR_DRIFT, Channel.POSITION, rate=2e-3),
    FaultKind.SENSOR_INVALID: FaultSpec(FaultKind.SENSOR_INVALID, Channel.POSITION),
    FaultKind.SENSOR_FRAME_MISSING: FaultSpec(FaultKind.SENSOR_FRAME_MISSING, Channel.POSITION),
    FaultKind.SUPPLY_STEP: FaultSpec(FaultKind.SUPPLY_STEP, magnitude=2.5e6),
    FaultKind.SUPPLY_RAMP: FaultSpec(FaultKind.SUPPLY_RAMP, magnitude=2.0e6, rate=10e6),
    FaultKind.AIR_IN_LINE: FaultSpec(FaultKind.AIR_IN_LINE, magnitude=20e6),
    FaultKind.CHAMBER_LEAK: FaultSpec(FaultKind.CHAMBER_LEAK, magnitude=0.5e-6),
    FaultKind.SPOOL_STUCK: FaultSpec(FaultKind.SPOOL_STUCK, magnitude=1.6e-3),
    FaultKind.SPOOL_STUCK_HERE: FaultSpec(FaultKind.SPOOL_STUCK_HERE),
    FaultKind.COIL_OPEN: FaultSpec(FaultKind.COIL_OPEN),
    FaultKind.COIL_SHORT: FaultSpec(FaultKind.COIL_SHORT, magnitude=1.3),
    FaultKind.COIL_TURN_SHORT: FaultSpec(FaultKind.COIL_TURN_SHORT, magnitude=0.8),
    FaultKind.LINE_BLOCKED: FaultSpec(FaultKind.LINE_BLOCKED, magnitude=1e-6),
}


def _bang_bang(period: float):
    return lambda t: 2.0 if int(t / period + 1e-9) % 2 == 0 else 0.0


def _assert_inside_limits(cfg: PlantConfig, truth: np.ndarray) -> None:
    """Finite, travels on their stops at most, pressures inside what the model can reach.

    The model has no cavitation (docs/model.md 2.4, 2.5): line ringing may take a gauge pressure below
    -1 bar; the bound here is -0.1 ps, and 1.2 ps for the water hammer above the supply.
    """
    assert np.all(np.isfinite(truth))
    x, xv, p = truth[:, K.O_X], truth[:, K.O_XV], truth[:, [K.O_P1, K.O_P2]]
    assert x.min() >= 0.0 and x.max() <= cfg.x_max
    assert xv.min() >= 0.0 and xv.max() <= cfg.xv_max
    assert p.min() > -0.1 * cfg.ps and p.max() < 1.2 * cfg.ps
    assert np.abs(truth[:, K.O_I]).max() < 2.5


def test_every_kind_has_an_example_and_a_parameter_row():
    assert set(EXAMPLES) == set(FaultKind) == set(PARAMETERS)


# ----------------------------------------------------------------------------------- validation
@pytest.mark.parametrize("kwargs,field,expected", [
    (dict(kind="NO_SUCH_FAULT"), "kind", "one of"),
    (dict(kind=99), "kind", "one of"),
    (dict(kind=FaultKind.SENSOR_OFFSET, magnitude=1.0), "channel", "one of .* for SENSOR_OFFSET, got None"),
    (dict(kind=FaultKind.SENSOR_OFFSET, channel=7), "channel", "one of"),
    (dict(kind=FaultKind.COIL_OPEN, channel=Channel.POSITION), "channel", "None for COIL_OPEN"),
    (dict(kind=FaultKind.CHAMBER_LEAK, magnitude=float("nan")), "magnitude", "a finite number"),
    (dict(kind=FaultKind.CHAMBER_LEAK, magnitude="big"), "magnitude", "a finite number"),
    (dict(kind=FaultKind.CHAMBER_LEAK, magnitude=-1e-6), "magnitude", r"leak orifice area in m\^2, > 0"),
    (dict(kind=FaultKind.COIL_OPEN, magnitude=1.0), "magnitude", "0 .COIL_OPEN does not use a magnitude"),
    (dict(kind=FaultKind.SENSOR_DRIFT, channel=0, magnitude=1.0), "magnitude", "does not use a magnitude"),
    (dict(kind=FaultKind.SENSOR_OFFSET, channel=0, rate=1.0), "rate", "does not use a rate"),
    (dict(kind=FaultKind.SENSOR_OFFSET, channel=0, seed=3), "seed", "does not use a seed"),
    (dict(kind=FaultKind.SENSOR_NOISE, channel=1, magnitude=0.0), "magnitude", "standard deviation > 0 in Pa"),
    (dict(kind=FaultKind.SENSOR_NOISE, channel=1, magnitude=1.0, seed=-1), "seed", "integer >= 0"),
    (dict(kind=FaultKind.SENSOR_GAIN, channel=3, magnitude=-1.0), "magnitude", "relative gain error > -1"),
    (dict(kind=FaultKind.SUPPLY_RAMP, magnitude=3e6, rate=0.0), "rate", r"rate of fall in Pa/s, > 0"),
    (dict(kind=FaultKind.SPOOL_STUCK, magnitude=-1e-4), "magnitude", "0 <= xv <= xv_max"),
    (dict(kind=FaultKind.COIL_SHORT, magnitude=0.0), "magnitude", "current limit in A, > 0"),
    (dict(kind=FaultKind.COIL_TURN_SHORT, magnitude=0.9), "magnitude", "0 < s <= 0.8"),
    (dict(kind=FaultKind.LINE_BLOCKED), "magnitude", r"trapped volume .* m\^3, > 0"),
])
def test_bad_specs_are_refused_naming_the_field(kwargs, field, expected):
    with pytest.raises(ValueError, match=rf"FaultSpec\.{field}: expected .*{expected}"):
        FaultSpec(**kwargs)


@pytest.mark.parametrize("spec,expected", [
    (FaultSpec(FaultKind.SUPPLY_STEP, magnitude=-1e5), r"new supply pressure in Pa, > p0 .*p0 = 0.0 Pa"),
    (FaultSpec(FaultKind.SUPPLY_RAMP, magnitude=6e6, rate=1e6), r"below ps now .*ps now = 5000000.0 Pa"),
    (FaultSpec(FaultKind.AIR_IN_LINE, magnitude=700e6), r"below the configured beta_e .*600000000.0 Pa"),
    (FaultSpec(FaultKind.SPOOL_STUCK, magnitude=2e-3), r"xv_max = 0.0016 m"),
    (FaultSpec(FaultKind.LINE_BLOCKED, magnitude=1e-9), r"at least 1.2\de-07 m\^3 keeps the step"),
])
def test_specs_out_of_the_plants_range_are_refused_at_injection(spec, expected):
    plant = Plant(PlantConfig.from_preset("sr"))
    with pytest.raises(ValueError, match=rf"FaultSpec\.magnitude: expected .*{expected}"):
        plant.inject(spec)
    assert plant.active_faults == ()
    with pytest.raises(ValueError, match="spec: expected a FaultSpec"):
        plant.inject("COIL_OPEN")


def test_kinds_and_channels_by_value_or_name():
    a = FaultSpec("SENSOR_OFFSET", "CHAMBER_PRESSURE", magnitude=1e4)
    b = FaultSpec(3, 1, magnitude=1e4)
    assert a == b and a.kind is FaultKind.SENSOR_OFFSET and a.channel is Channel.CHAMBER_PRESSURE
    assert FaultSpec(FaultKind.CHAMBER_LEAK, magnitude=1).magnitude == 1.0


# ----------------------------------------------------------------------------------- inject / clear
@pytest.mark.parametrize("kind", list(FaultKind))
def test_injecting_and_clearing_never_jumps_the_state(kind):
    """The state carries on: a fault acts from the next step on (only a blockage's clearing
    moves p2, by merging the trapped oil into the chamber)."""
    plant = Plant(PlantConfig())
    for _ in range(40):
        plant.advance(1.5, 1e-3)
    before, truth = plant.state.copy(), plant.truth()
    fault = plant.inject(EXAMPLES[kind])
    assert fault.start == plant.t and plant.active_faults == (fault,)
    np.testing.assert_array_equal(plant.state, before)
    assert plant.truth() == truth
    for _ in range(5):
        plant.advance(1.5, 1e-3)
    before = plant.state.copy()
    assert plant.clear(kind) == (fault,)
    changed = np.nonzero(plant.state != before)[0].tolist()
    assert changed == ([K.S_P2] if kind is FaultKind.LINE_BLOCKED else [])
    assert plant.active_faults == () and plant.clear(kind) == ()


def test_a_fault_cleared_before_it_acted_leaves_the_plant_bit_identical():
    cfg = PlantConfig.from_preset("lr")
    plain, touched = Plant(cfg), Plant(cfg)
    for spec in EXAMPLES.values():
        touched.inject(spec)
    touched.clear()
    drive = _bang_bang(4e-3)
    a, b = plain.simulate(drive, 0.2, 0.2e-3), touched.simulate(drive, 0.2, 0.2e-3)
    np.testing.assert_array_equal(a.truth, b.truth)
    np.testing.assert_array_equal(a.sensors, b.sensors)


def test_slots_replace_and_clear_selects_by_kind_and_channel():
    plant = Plant(PlantConfig())
    step = plant.inject(FaultSpec(FaultKind.SUPPLY_STEP, magnitude=4e6))
    ramp = plant.inject(FaultSpec(FaultKind.SUPPLY_RAMP, magnitude=3e6, rate=1e6))  # replaces the step
    assert plant.active_faults == (ramp,) and step not in plant.active_faults
    plant.advance(1.0, 0.1)
    assert plant.supply_pressure == pytest.approx(3.9e6)  # the ramp began at the step's 4 MPa
    for ch in (Channel.POSITION, Channel.VALVE_CURRENT):
        plant.inject(FaultSpec(FaultKind.SENSOR_OFFSET, ch, magnitude=0.1))
        plant.inject(FaultSpec(FaultKind.SENSOR_GAIN, ch, magnitude=0.1))
    plant.inject(FaultSpec(FaultKind.SENSOR_OFFSET, Channel.POSITION, magnitude=0.2))  # replaces 0.1
    assert len(plant.active_faults) == 5
    offsets = [f for f in plant.active_faults if f.spec.kind is FaultKind.SENSOR_OFFSET]
    assert sorted(f.spec.magnitude for f in offsets) == [0.1, 0.2]
    gone = plant.clear(channel="VALVE_CURRENT")
    assert {f.spec.kind for f in gone} == {FaultKind.SENSOR_OFFSET, FaultKind.SENSOR_GAIN}
    gone = plant.clear(FaultKind.SENSOR_GAIN)
    assert [f.spec.channel for f in gone] == [Channel.POSITION]
    with pytest.raises(ValueError, match="FaultSpec.kind: expected one of"):
        plant.clear("NOT_A_FAULT")
    plant.reset()
    assert plant.active_faults == () and plant.supply_pressure == plant.config.ps
    np.testing.assert_array_equal(plant._p, K.pack(plant.config).p)


def test_same_fault_schedule_gives_the_same_run():
    def run():
        plant = Plant(PlantConfig.from_preset("sf"))
        out = []
        for k in range(300):
            if k == 50:
                plant.inject(FaultSpec(FaultKind.SENSOR_NOISE, Channel.CHAMBER_PRESSURE, magnitude=3e4, seed=5))
                plant.inject(FaultSpec(FaultKind.CHAMBER_LEAK, magnitude=0.1e-6))
            if k == 150:
                plant.inject(FaultSpec(FaultKind.AIR_IN_LINE, magnitude=30e6))
            if k == 200:
                plant.clear(FaultKind.CHAMBER_LEAK)
            s = plant.advance(1.5 if k < 120 else 0.7, 1e-3)
            out.append((*s.truth[:9], *s.sensors))
        return np.array(out)
    np.testing.assert_array_equal(run(), run())


# ----------------------------------------------------------------------------------- bounded physics
@pytest.mark.parametrize("name", PRESETS)
@pytest.mark.parametrize("kind", [k for k in FaultKind if not k.is_sensor])
def test_each_fault_stays_bounded_over_bang_bang_drives(name, kind):
    cfg = PlantConfig.from_preset(name)
    for period in (4e-3, 60e-3):  # valve edges, and full strokes
        plant = Plant(cfg)
        plant.inject(EXAMPLES[kind])
        _assert_inside_limits(cfg, plant.simulate(_bang_bang(period), 0.5, 0.5e-3).truth)


@pytest.mark.parametrize("name", PRESETS)
def test_every_fault_on_at_once_stays_bounded(name):
    cfg = PlantConfig.from_preset(name)
    plant = Plant(cfg)
    for ch in Channel:
        for kind in (k for k in FaultKind if k.is_sensor):
            spec = EXAMPLES[kind]
            plant.inject(FaultSpec(kind, ch, spec.magnitude, spec.rate, spec.seed))
    for kind in (FaultKind.SUPPLY_RAMP, FaultKind.AIR_IN_LINE, FaultKind.CHAMBER_LEAK, FaultKind.SPOOL_STUCK,
                 FaultKind.COIL_OPEN, FaultKind.COIL_SHORT, FaultKind.COIL_TURN_SHORT, FaultKind.LINE_BLOCKED):
        plant.inject(EXAMPLES[kind])
    assert len(plant.active_faults) == 4 * 8 + 8
    r = plant.simulate(_bang_bang(4e-3), 0.5, 0.5e-3)
    _assert_inside_limits(cfg, r.truth)
    assert np.all(np.isnan(r.sensors[1:]))  # SENSOR_INVALID wins on every channel
    assert plant.frames_missing == set(Channel)


@pytest.mark.parametrize("name", PRESETS)
def test_faults_switched_on_and_off_at_random_instants_stay_bounded(name):
    cfg = PlantConfig.from_preset(name)
    plant = Plant(cfg)
    rng = np.random.default_rng(17)
    kinds = list(FaultKind)
    drive = _bang_bang(30e-3)
    rows = []
    for _ in range(600):
        if rng.random() < 0.1:
            kind = kinds[rng.integers(len(kinds))]
            if any(f.spec.kind is kind for f in plant.active_faults):
                plant.clear(kind)
            elif kind is not FaultKind.SUPPLY_RAMP or plant.supply_pressure > 2.5e6:
                plant.inject(EXAMPLES[kind])
        s = plant.advance(drive(plant.t), 1e-3)
        rows.append(s.truth[:9])
        assert not any(math.isinf(v) for v in s.sensors)  # a reading is a number or NaN (invalid)
    _assert_inside_limits(cfg, np.array(rows))
