"""Bus faults on the wire: what a receiver gets from a faulty transport (hil_common.bus_faults).

Each test sends the project's SENSOR_FRAME (E2E profile 1) every millisecond of virtual time
from one handle of an embedded channel and checks the frames another handle receives, decoded
with the receiver's own E2E check.
"""

from __future__ import annotations

import uuid

import can
import pytest

from hil_common.bus_faults import BABBLE_ID, install, parse_bus_faults
from hil_common.e2e_profiles import E2ECheckStatus
from hil_common.embedded_bus import INTERFACE, channel_of
from hil_common.errors import ConfigError
from hil_common.mapping import project_mapping
from hil_common.wire import WireModel

PERIOD = 1e-3
SENSORS = {"clutch_position": 1e-3, "chamber_pressure": 1e5, "supply_pressure": 4e6, "valve_current": 0.1}


@pytest.fixture
def link():
    """(tx, rx, channel) on a fresh embedded channel; closed after the test."""
    name = f"bus-faults-{uuid.uuid4().hex}"
    tx = can.Bus(interface=INTERFACE, channel=name)
    rx = can.Bus(interface=INTERFACE, channel=name)
    yield tx, rx, channel_of(tx)
    tx.shutdown()
    rx.shutdown()


def faults(*tables):
    return parse_bus_faults(list(tables), project_mapping(), ("SENSOR_TIMEOUT", "SENSOR_E2E"))


def run(link, n=40, tables=(), message="SENSOR_FRAME", values=SENSORS, wire=None):
    """Send n frames, one per ms of virtual time; returns every frame the receiver got, in order."""
    tx, rx, chan = link
    if wire is not None:
        chan.use_wire(wire)
    layer = install(chan, faults(*tables), tick_s=PERIOD)
    encoder = project_mapping().encoder(message)
    got = []
    for k in range(n + 20):  # 20 more ticks of silence let delayed frames out
        t = k * PERIOD
        chan.set_time(t)
        chan.advance_to(t)
        if k < n:
            tx.send(encoder.message(values))
        while (m := rx.recv(0)) is not None:
            got.append(m)
    return got, layer


def sensor_frames(got):
    sid = project_mapping().messages["SENSOR_FRAME"].frame_id
    return [m for m in got if m.arbitration_id == sid]


def statuses(frames):
    decoder = project_mapping().decoder("SENSOR_FRAME")
    return [decoder.check(bytes(m.data)) for m in frames]


def counters(frames):
    return [m.data[1] & 0x0F for m in frames]


def test_healthy_link_delivers_every_frame_in_order(link):
    got, layer = run(link, tables=())
    assert layer is None
    assert len(got) == 40 and counters(got) == [k % 15 for k in range(40)]
    assert all(s.accepted for s in statuses(got))


def test_drop_with_rate_one_is_a_burst_as_long_as_the_fault(link):
    got, layer = run(link, tables=[{"kind": "drop", "message": "SENSOR_FRAME", "at": 0.010, "duration": 0.005}])
    times = [round(m.timestamp * 1e3) for m in got]
    assert times == [k for k in range(40) if not 10 <= k < 15]
    assert layer.summary()[0]["dropped"] == 5


def test_drop_rate_is_seeded_and_deterministic(link):
    table = {"kind": "drop", "message": "SENSOR_FRAME", "at": 0.0, "magnitude": 0.5, "seed": 7}
    got, _ = run(link, n=400, tables=[table])
    kept = [round(m.timestamp * 1e3) for m in got]
    assert 140 < len(kept) < 260  # about half of 400
    name = f"bus-faults-{uuid.uuid4().hex}"
    tx, rx = can.Bus(interface=INTERFACE, channel=name), can.Bus(interface=INTERFACE, channel=name)
    try:
        again, _ = run((tx, rx, channel_of(tx)), n=400, tables=[table])
    finally:
        tx.shutdown()
        rx.shutdown()
    assert [round(m.timestamp * 1e3) for m in again] == kept


def test_drop_burst_loses_exactly_n_consecutive_frames(link):
    got, _ = run(link, tables=[{"kind": "drop_burst", "message": "SENSOR_FRAME", "at": 0.020, "magnitude": 3}])
    assert [round(m.timestamp * 1e3) for m in got] == [k for k in range(40) if k not in (20, 21, 22)]


def test_delay_delivers_each_frame_later_by_the_delay(link):
    got, layer = run(link, tables=[{"kind": "delay", "message": "SENSOR_FRAME", "at": 0.010, "duration": 0.010,
                                    "magnitude": 0.005}])
    sent = list(range(10)) + list(range(20, 40))  # on time
    late = list(range(10, 20))  # sent during the fault: 5 ms late
    assert sorted(round(m.timestamp * 1e3) for m in got) == sorted(sent + [k + 5 for k in late])
    at_20 = [m.data[1] & 0x0F for m in got if round(m.timestamp * 1e3) == 20]
    assert at_20 == [15 % 15, 20 % 15]  # the one sent at 15 ms comes first, then the one sent at 20 ms
    assert layer.summary()[0]["delayed"] == 10


def test_bad_crc_is_an_e2e_crc_error_at_the_receiver(link):
    got, layer = run(link, tables=[{"kind": "bad_crc", "message": "SENSOR_FRAME", "at": 0.010, "duration": 0.004}])
    st = statuses(got)
    assert len(got) == 40
    assert [k for k, s in enumerate(st) if not s.accepted] == [10, 11, 12, 13]
    assert st[10] == E2ECheckStatus.ERROR  # profile 1: a CRC mismatch
    assert layer.summary()[0]["corrupted"] == 4


def test_frozen_counter_repeats_with_a_valid_crc(link):
    got, _ = run(link, tables=[{"kind": "counter_freeze", "message": "SENSOR_FRAME", "at": 0.010, "duration": 0.005}])
    c = counters(got)
    assert c[9:15] == [9, 9, 9, 9, 9, 9] and c[15] == 0  # frozen at the last counter before the fault
    st = statuses(got)
    assert all(s == E2ECheckStatus.REPEATED for s in st[10:15])


def test_jumping_counter_skips_values_with_a_valid_crc(link):
    got, _ = run(link, tables=[{"kind": "counter_jump", "message": "SENSOR_FRAME", "at": 0.010, "duration": 0.003,
                                "magnitude": 2}])
    c = counters(got)
    assert c[9:13] == [9, 12, 0, 3]  # +3 per frame instead of +1 (mod 15)
    st = statuses(got)
    assert st[10] == E2ECheckStatus.OKSOMELOST and st[10].accepted  # a jump within max delta: frames lost, CRC ok


def test_wrong_length_truncates_the_payload(link):
    got, _ = run(link, tables=[{"kind": "wrong_length", "message": "SENSOR_FRAME", "at": 0.010, "duration": 0.002,
                                "magnitude": 5}])
    lengths = [len(m.data) for m in got]
    assert lengths[10:12] == [5, 5] and lengths[9] == lengths[12] == 8 and got[10].dlc == 5


def test_reorder_swaps_consecutive_frames(link):
    got, _ = run(link, tables=[{"kind": "reorder", "message": "SENSOR_FRAME", "at": 0.010, "duration": 0.004}])
    assert counters(got)[8:16] == [8, 9, 11, 10, 13, 12, 14, 0]
    ts = [m.timestamp for m in got]
    assert ts == sorted(ts)  # a queue never steps back in time: the earlier frame comes at the later one's time


def test_silent_node_sends_nothing_on_the_ecus_bus_but_its_truth_goes_on(link):
    tx, rx, chan = link
    layer = install(chan, faults({"kind": "silent", "node": "PLANT", "at": 0.0}), tick_s=PERIOD)
    sensors = project_mapping().encoder("SENSOR_FRAME")
    truth_id = project_mapping().messages["PLANT_TRUTH_1"].frame_id
    tx.send(sensors.message(SENSORS))
    tx.send(can.Message(arbitration_id=truth_id, data=bytes(8), is_extended_id=False))
    got = [m.arbitration_id for m in iter(lambda: rx.recv(0), None)]
    assert got == [truth_id]
    assert layer.summary()[0]["dropped"] == 1


def test_babbler_starves_the_bus_in_the_wire_model(link):
    wire = WireModel(500_000)
    got, layer = run(link, n=40, wire=wire, tables=[{"kind": "babble", "at": 0.010, "duration": 0.010}])
    sensors = sensor_frames(got)
    babble = [m for m in got if m.arbitration_id == BABBLE_ID]
    sent_times = [round(m.timestamp * 1e3, 1) for m in sensors]
    assert babble and layer.summary()[0]["injected"] >= 10
    # no sensor frame gets the wire while the babbler holds it; the mailbox keeps only the newest one
    assert not any(10.5 < t < 20.0 for t in sent_times)
    assert wire.timing[project_mapping().messages["SENSOR_FRAME"].frame_id].missed >= 8


def test_babble_without_a_wire_model_is_refused(link):
    tx, rx, chan = link
    with pytest.raises(ConfigError, match="bus-timing"):
        install(chan, faults({"kind": "babble", "at": 0.0}))


@pytest.mark.parametrize("table, key", [
    ({"kind": "drop", "message": "NOPE", "at": 0.0}, "bus_fault[0].message"),
    ({"kind": "bad_crc", "message": "ECU_STATUS", "at": 0.0}, "bus_fault[0].message"),
    ({"kind": "drop", "message": "SENSOR_FRAME", "at": 0.0, "magnitude": 1.5}, "bus_fault[0].magnitude"),
    ({"kind": "wrong_length", "message": "SENSOR_FRAME", "at": 0.0, "magnitude": 8}, "bus_fault[0].magnitude"),
    ({"kind": "silent", "node": "BENCH", "at": 0.0}, "bus_fault[0].node"),
    ({"kind": "delay", "message": "SENSOR_FRAME", "at": 0.0}, "bus_fault[0].magnitude"),
    ({"kind": "teleport", "message": "SENSOR_FRAME", "at": 0.0}, "bus_fault[0].kind"),
    ({"kind": "reorder", "message": "SENSOR_FRAME", "at": 0.0, "seed": 3}, "bus_fault[0].seed"),
    ({"kind": "drop", "message": "PLANT_TRUTH_1", "at": 0.0}, "bus_fault[0].message"),
])
def test_bad_steps_name_their_key(table, key):
    with pytest.raises(ConfigError, match=key.replace("[", r"\[").replace("]", r"\]")):
        faults(table)


def _scenario(**bus_fault):
    from bench.scenario import from_dict

    return from_dict({"name": "bus-fault", "lead_in": 0.02, "shift": [{"command": "full", "T": 0.25, "dwell": 0.05}],
                      "bus_fault": [{"at": 0.1, "duration": 0.05, **bus_fault}]})


def test_a_scenario_step_runs_in_a_lockstep_run_and_its_metrics_count_it(tmp_path):
    from bench.orchestrator import Orchestrator, RunOptions
    from hil_common.bus import embedded_settings

    scenario = _scenario(kind="drop", message="SENSOR_FRAME", expect_fault="SENSOR_TIMEOUT")
    assert scenario.bus_faults[0].expect_fault == "SENSOR_TIMEOUT"
    result = Orchestrator(scenario, embedded_settings(), RunOptions(logs_dir=tmp_path)).run()
    assert result.status == "completed"
    (counted,) = result.metrics["bus_faults"]
    assert counted["kind"] == "drop" and counted["frames"] == counted["dropped"] == 50  # 1 ms frames for 50 ms
    sensor = result.metrics["messages"]["SENSOR_FRAME"]
    assert sensor["timeouts"] == 1  # the bench's own monitor saw the silence on the same wire
    faults = next(v for v in result.metrics["verdicts"] if v["name"] == "ecu faults as expected")
    assert faults["passed"] and faults["value"] == ["SENSOR_TIMEOUT"]


def test_bus_faults_are_refused_where_the_transport_is_not_modelled(tmp_path):
    from bench.orchestrator import Orchestrator, RunOptions
    from hil_common.bus import embedded_settings

    scenario = _scenario(kind="drop", message="SENSOR_FRAME")
    with pytest.raises(ConfigError, match="lockstep"):
        Orchestrator(scenario, embedded_settings(), RunOptions(clock="realtime", logs_dir=tmp_path))
    with pytest.raises(ConfigError, match="bus-timing"):
        Orchestrator(_scenario(kind="babble"), embedded_settings(), RunOptions(logs_dir=tmp_path))
    assert not any(tmp_path.iterdir())  # refused before anything is written
