"""Two nodes exchange frames over the virtual bus in lockstep; repeated runs are identical."""

import threading
import uuid

import can
import pytest

from hil_common.bus import embedded_settings, open_bus
from hil_common.clock import LockstepRunner, RealtimeRunner
from hil_common.errors import ConfigError, NodeFailure
from hil_common.codec import Codec
from hil_common.embedded_bus import channel_of
from hil_common.lockstep import LockstepMaster, LockstepScheduler, node_taker
from hil_common.node import NodeABC, Phase
from hil_common.phases import PhaseSchedule

CODEC = Codec()


class ToyPlant(NodeABC):
    """Integrates the commanded current into a 'position' (a pure integrator plant)."""

    NAME = "PLANT"
    PHASE = Phase.SENSE

    def __init__(self, bus, **kw):
        super().__init__(bus, tx_periods={"PLANT_TRUTH_1": None, "PLANT_TRUTH_2": None, "PLANT_STATUS": None}, **kw)
        self.x = 0.0
        self.demand = 0.0
        self.last_ns = 0
        self.received = []

    def _tick(self, now_ns):
        self.x += (self.demand - 1.0) * 1e-3 * (now_ns - self.last_ns) * 1e-9 * 100
        self.last_ns = now_ns

    def _compose(self, name, now_ns):  # the sensor quantities, in whatever message the mapping puts them
        return {"clutch_position": round(self.x, 6), "chamber_pressure": 4e5, "supply_pressure": 5e6,
                "valve_current": self.demand}

    def _on_message(self, name, values, now_ns):
        self.received.append((now_ns, name, round(values["current_demand"], 4)))
        self.demand = values["current_demand"]


class ToyEcu(NodeABC):
    """Proportional control of the toy plant towards 5 mm."""

    NAME = "ECU"
    PHASE = Phase.ACT

    def __init__(self, bus, **kw):
        super().__init__(bus, tx_periods={"ECU_STATUS": None, "VALVE_COMMAND": 1e-3}, **kw)  # Ts = 1 ms
        self.x = None
        self.received = []

    def _tick(self, now_ns):
        pass

    def _compose(self, name, now_ns):
        x = self.x or 0.0
        return {"current_demand": min(2.0, max(0.0, 1.0 + 200 * (5e-3 - x))), "driver_enable": 1}

    def _on_message(self, name, values, now_ns):
        if name == "SENSOR_FRAME":
            self.x = values["clutch_position"]
            self.received.append((now_ns, name, values["clutch_position"]))


def _taker(log):
    return lambda m, arrival_ns: log.append((m.arbitration_id, bytes(m.data)))


class _Threads:
    """Nodes elsewhere: each under its own LockstepRunner on a thread, as a node process runs it."""

    def __init__(self, nodes):
        self.stop = threading.Event()
        self.runners = [LockstepRunner(n) for n in nodes]
        self.threads = [threading.Thread(target=r.run, args=(self.stop,), daemon=True) for r in self.runners]
        for t in self.threads:
            t.start()

    def close(self):
        for t in self.threads:
            t.join(10)
        self.stop.set()


def _run_lockstep(mode="hosted", ticks=300):
    """The toy loop with both nodes hosted (stepped directly) or remote (LOCKSTEP_SYNC to runner threads)."""
    settings = embedded_settings(f"test-{uuid.uuid4().hex}")
    buses = [open_bus(settings) for _ in range(3)]
    try:
        plant, ecu = ToyPlant(buses[1]), ToyEcu(buses[2])
        log = []
        schedule = PhaseSchedule.of_nodes([plant, ecu])
        if mode == "hosted":
            sched = LockstepScheduler(1e-3, schedule, [plant, ecu], channel=channel_of(buses[0]),
                                      receivers=[(buses[0], _taker(log), "LOG"), (plant.bus, node_taker(plant), "PLANT"),
                                                 (ecu.bus, node_taker(ecu), "ECU")])
            threads = None
        else:
            threads = _Threads([plant, ecu])
            master = LockstepMaster(buses[0], 1e-3, {"PLANT": Phase.SENSE, "ECU": Phase.ACT},
                                    on_frame=lambda m: _taker(log)(m, 0))
            sched = LockstepScheduler(1e-3, schedule, [], master=master, receivers=[(buses[0], _taker(log), "LOG")])
        for tick in range(ticks):
            sched.tick(tick)
        sched.stop()
        if threads is not None:
            threads.close()
            assert all(r.stopped and r.bad_syncs == 0 for r in threads.runners)
        lockstep = {CODEC[n].frame_id for n in ("LOCKSTEP_SYNC", "LOCKSTEP_ACK_PLANT", "LOCKSTEP_ACK_ECU")}
        frames = [f for f in log if f[0] not in lockstep]
        return frames, plant.received, ecu.received, plant, ecu, len(log) - len(frames)
    finally:
        for b in buses:
            b.shutdown()


def test_nodes_exchange_frames_in_lockstep_and_repeat_identically():
    log1, p1, e1, plant, ecu, syncs = _run_lockstep()
    log2, p2, e2, _, _, _ = _run_lockstep()
    assert log1 == log2 and p1 == p2 and e1 == e2
    assert syncs == 0  # hosted nodes get their time as an argument: no lockstep frame on the bus
    assert len(e1) == 300 and len(p1) == 300
    # causality of the two phases: the command of tick k answers the sensor frame of tick k
    assert [t for t, *_ in e1] == [k * 1_000_000 for k in range(300)]
    assert abs(plant.x - 5e-3) < 1e-4  # the loop closed and converged
    assert plant.monitors["VALVE_COMMAND"].e2e.counters.errors == 0
    assert ecu.monitors["SENSOR_FRAME"].e2e.counters.ok == 300
    snap = ecu.monitor_snapshots()["SENSOR_FRAME"]
    assert snap.cycle_mean_s == pytest.approx(1e-3) and snap.cycle_std_s == pytest.approx(0, abs=1e-12)


def test_hosted_and_remote_nodes_see_the_same_loop():
    """Where a node lives (stepped by the bench, or a process following LOCKSTEP_SYNC) changes nothing it sees."""
    hosted = _run_lockstep("hosted", 120)
    remote = _run_lockstep("remote", 120)
    assert hosted[:3] == remote[:3]
    assert remote[5] == 2 * 120  # an acknowledgement per node and tick (the master does not hear its own syncs)


def test_a_phase_schedule_comes_from_each_nodes_phase():
    schedule = PhaseSchedule.of_nodes([ToyEcu, ToyPlant])  # whatever the order given
    assert schedule.phases == ((Phase.SENSE, ("PLANT",)), (Phase.ACT, ("ECU",)))
    schedule.require_before("PLANT", "ECU")
    with pytest.raises(ValueError, match="PLANT must act in an earlier phase"):
        PhaseSchedule.of([("PLANT", Phase.ACT), ("ECU", Phase.ACT)]).require_before("PLANT", "ECU")
    with pytest.raises(ValueError, match="PHASE"):
        PhaseSchedule.of([("PLANT", Phase.STOP)])
    assert schedule.without(["ECU"]).phases == ((Phase.SENSE, ("PLANT",)),)  # a real ECU: one node fewer


def test_missing_participant_fails_with_the_node_named():
    settings = embedded_settings(f"test-{uuid.uuid4().hex}")
    buses = [open_bus(settings) for _ in range(2)]
    threads = _Threads([ToyPlant(buses[1])])
    try:
        master = LockstepMaster(buses[0], 1e-3, {"PLANT": Phase.SENSE, "ECU": Phase.ACT}, on_frame=lambda m: None,
                                ack_timeout_s=0.2)
        with pytest.raises(NodeFailure, match="ECU"):
            master.advance(0)
    finally:
        threads.stop.set()
        threads.close()
        for b in buses:
            b.shutdown()


def test_tick_must_be_whole_microseconds():
    with pytest.raises(ValueError, match="tick_s") as err:  # a bad argument: ValueError (hil_common.errors)
        LockstepMaster(None, 1.5e-7, {}, on_frame=print)
    assert not isinstance(err.value, ConfigError)


def test_unknown_message_frames_are_counted_not_raised():
    settings = embedded_settings(f"test-{uuid.uuid4().hex}")
    bus = open_bus(settings)
    try:
        ecu = ToyEcu(bus)
        ecu.handle_frame(can.Message(arbitration_id=0x7AB, data=b"12", is_extended_id=False), 0, 0)
        ecu.handle_frame(can.Message(arbitration_id=0x100, data=b"12", is_extended_id=False), 0, 0)
        assert ecu.rx_stats.unknown_ids["0x7ab"] == 1
        assert ecu.rx_stats.decode_errors["SENSOR_FRAME"] == 1  # a wrong length cannot be decoded
    finally:
        bus.shutdown()


def test_realtime_runners_exchange_frames_on_threads():
    settings = embedded_settings(f"test-{uuid.uuid4().hex}")
    buses = [open_bus(settings) for _ in range(2)]
    stop = threading.Event()
    try:
        plant, ecu = ToyPlant(buses[0]), ToyEcu(buses[1])
        runners = [RealtimeRunner(plant, 1e-3), RealtimeRunner(ecu, 1e-3)]
        threads = [threading.Thread(target=r.run, args=(stop, 0.3)) for r in runners]
        for t in threads:
            t.start()
        for t in threads:
            t.join(5)
        assert plant.received and ecu.received  # frames flowed both ways (no timing asserted)
        assert all(r.stats.steps > 0 for r in runners)
    finally:
        stop.set()
        for b in buses:
            b.shutdown()


class _RemoteNode:
    """A node in another process, as the master sees it: answers each of its syncs after ``delay_s``."""

    def __init__(self, bus, name: str, phase: int, delay_s: float):
        from hil_common.clock import SYNC_MESSAGE, ack_message
        from hil_common.codec import Codec

        self.name = name

        codec = Codec()
        self.bus, self.phase, self.delay_s = bus, phase, delay_s
        self.sync, self.ack = codec[SYNC_MESSAGE], codec[ack_message(name)]
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self.stop.is_set():
            msg = self.bus.recv(0.05)
            if msg is None or msg.arbitration_id != self.sync.frame_id:
                continue
            sync = self.sync.decode(bytes(msg.data))
            if sync["SyncPhase"] == self.phase:
                self.stop.wait(self.delay_s)  # compiling, loaded machine...
                from hil_common.clock import ack_signals

                tick_name, phase_name = ack_signals(self.name)
                data = self.ack.encode({tick_name: sync["SyncTick"], phase_name: sync["SyncPhase"]})
                self.bus.send(can.Message(arbitration_id=self.ack.frame_id, data=data, is_extended_id=False))


def _teardown(node: _RemoteNode, *buses) -> None:
    node.stop.set()
    node.thread.join(5)
    for bus in buses:
        bus.shutdown()


def _remote_setup(delay_s: float):
    settings = embedded_settings(f"test-{uuid.uuid4().hex}")
    master_bus, node_bus = open_bus(settings), open_bus(settings)
    return master_bus, node_bus, _RemoteNode(node_bus, "PLANT", Phase.SENSE, delay_s)


def test_a_slow_node_that_is_alive_is_waited_for():
    master_bus, node_bus, node = _remote_setup(delay_s=0.4)
    try:
        master = LockstepMaster(master_bus, 1e-3, {"PLANT": Phase.SENSE}, on_frame=lambda m: None,
                                liveness=lambda name, since: None, ack_timeout_s=60)
        for tick in range(3):
            master.advance(tick)  # no failure: slow is not dead
    finally:
        _teardown(node, master_bus, node_bus)


def test_a_dead_node_fails_at_once_naming_it():
    from hil_common.errors import NodeFailure

    master_bus, node_bus, node = _remote_setup(delay_s=3600)  # it never answers
    outcome = {}

    def run():
        master = LockstepMaster(master_bus, 1e-3, {"PLANT": Phase.SENSE}, on_frame=lambda m: None,
                                liveness=lambda name, since: "process exited with status 1", ack_timeout_s=600)
        try:
            master.advance(0)
        except NodeFailure as exc:
            outcome["error"] = exc

    try:
        thread = threading.Thread(target=run, daemon=True)
        thread.start()
        thread.join(60)  # far less than the 600 s ack bound: dead is told at once
        assert not thread.is_alive() and outcome["error"].node == "PLANT"
        assert "exited with status 1" in str(outcome["error"])
    finally:
        _teardown(node, master_bus, node_bus)


def test_a_stop_event_ends_a_wait_at_once():
    from hil_common.errors import RunInterrupted

    master_bus, node_bus, node = _remote_setup(delay_s=3600)
    stop = threading.Event()
    try:
        master = LockstepMaster(master_bus, 1e-3, {"PLANT": Phase.SENSE}, on_frame=lambda m: None, stop=stop,
                                ack_timeout_s=600)
        threading.Timer(0.2, stop.set).start()
        with pytest.raises(RunInterrupted):
            master.advance(0)
    finally:
        _teardown(node, master_bus, node_bus)


def test_stop_carries_the_last_tick_so_nodes_accept_it():
    from hil_common.clock import SYNC_MESSAGE
    from hil_common.codec import Codec

    settings = embedded_settings(f"test-{uuid.uuid4().hex}")
    buses = [open_bus(settings) for _ in range(3)]
    threads = _Threads([ToyPlant(buses[1]), ToyEcu(buses[2])])
    try:
        sent = []
        master = LockstepMaster(buses[0], 1e-3, {"PLANT": Phase.SENSE, "ECU": Phase.ACT}, on_frame=lambda m: None,
                                on_sent=sent.append)
        for tick in range(7):
            master.advance(tick)
        master.stop()
        threads.close()
        stop = Codec()[SYNC_MESSAGE].decode(bytes(sent[-1].data))
        assert (stop["SyncTick"], stop["SyncPhase"]) == (6, Phase.STOP)
        assert all(r.stopped and r.bad_syncs == 0 for r in threads.runners)
    finally:
        threads.stop.set()
        for b in buses:
            b.shutdown()


def test_one_realtime_loop_steps_every_node_in_phase_order():
    """Hosted nodes in realtime: one thread, the ECU steps after the plant's frame of the same deadline."""
    settings = embedded_settings(f"test-{uuid.uuid4().hex}")
    buses = [open_bus(settings) for _ in range(2)]
    try:
        plant, ecu = ToyPlant(buses[0]), ToyEcu(buses[1])
        plant.tx["SENSOR_FRAME"].period_ns = 1_000_000
        seen = []
        runner = RealtimeRunner([ecu, plant], periods={"PLANT": 1e-3, "ECU": 1e-3},
                                idle=lambda now, slack: seen.append(threading.get_ident()))
        runner.run(threading.Event(), 0.2)
        stats = runner.all_stats()
        assert stats["PLANT"].steps > 0 and stats["ECU"].steps > 0 and set(seen) == {threading.get_ident()}
        # the ECU's sensor frames arrived before its steps, at the deadline the plant sent them
        assert ecu.received and plant.received
        for s in stats.values():
            assert s.lateness.n == s.steps == s.compute.n and s.lateness.max_ns >= s.lateness.quantile_ns(0.99)
    finally:
        for b in buses:
            b.shutdown()


# -- delivery to hosted nodes ------------------------------------------------------------------
def _frame(name: str, data: bytes | None = None, **flags) -> can.Message:
    message = CODEC[name]
    return can.Message(arbitration_id=message.frame_id, data=bytes(message.length) if data is None else data,
                       is_extended_id=False, **flags)


def test_a_hosted_node_passes_over_only_frames_its_handle_frame_does_nothing_with():
    from bench import scenario as scenarios
    from bench.node_host import build_ecu_node, build_plant_node
    from hil_common.lockstep import passed_over

    scenario = scenarios.load("demo")
    for node in (build_plant_node(None, scenario, scenario.lockstep_tick_s), build_ecu_node(None, scenario)):
        skip = passed_over(node)
        consumed = {fid for fid, _ in node.rx_keys()}
        assert skip and not skip & consumed, node.NAME
        node.start(0)
        before = (node.rx_stats.as_dict(), {n: m.snapshot() for n, m in node.monitors.items()})
        for fid in skip:  # exactly what handle_frame would do with them: nothing at all
            node.handle_frame(can.Message(arbitration_id=fid, data=bytes(8), is_extended_id=False), 0, 0)
        assert (node.rx_stats.as_dict(), {n: m.snapshot() for n, m in node.monitors.items()}) == before, node.NAME


def test_batch_delivery_counts_what_frame_by_frame_delivery_counts():
    """Unknown identifiers, error and remote frames of a passed-over message, wrong lengths: all still counted."""
    settings = embedded_settings(f"test-{uuid.uuid4().hex}")
    bus = open_bus(settings)
    try:
        ecu = ToyEcu(bus)
        take = node_taker(ecu)
        frames = [can.Message(arbitration_id=0x7AB, data=b"12", is_extended_id=False),
                  can.Message(arbitration_id=0x7AB, data=b"12", is_extended_id=True),
                  _frame("PLANT_TRUTH_1", is_error_frame=True), _frame("PLANT_TRUTH_1", is_remote_frame=True),
                  _frame("PLANT_TRUTH_1"), _frame("SENSOR_FRAME", b"12")]
        take.take_all(frames, 0.0, 0)
        assert dict(ecu.rx_stats.unknown_ids) == {"0x7ab": 1, "0x7abx": 1, hex(CODEC["PLANT_TRUTH_1"].frame_id): 2}
        assert ecu.rx_stats.decode_errors["SENSOR_FRAME"] == 1
    finally:
        bus.shutdown()


class _Echo(NodeABC):
    """Answers every PLANT_TRUTH_1 it is handed with a PLANT_STATUS, from handle_frame (its own)."""

    NAME = "PLANT"
    PHASE = Phase.SENSE

    def __init__(self, bus):
        super().__init__(bus)
        self.seen = []

    def handle_frame(self, msg, arrival_ns, frame_ts_ns):
        self.seen.append((msg.arbitration_id, arrival_ns))
        if msg.arbitration_id == CODEC["PLANT_TRUTH_1"].frame_id:
            self.bus.send(_frame("PLANT_STATUS"))

    def _tick(self, now_ns):
        pass

    def _compose(self, name, now_ns):
        return None

    def _on_message(self, name, values, now_ns):
        pass


def test_frames_sent_between_ticks_and_replies_sent_while_delivering_are_delivered():
    settings = embedded_settings(f"test-{uuid.uuid4().hex}")
    outside, logged = open_bus(settings), open_bus(settings)
    echo = _Echo(open_bus(settings))
    log = []
    try:
        sched = LockstepScheduler(1e-3, PhaseSchedule.of_nodes([echo]), [echo], channel=channel_of(outside),
                                  receivers=[(logged, _taker(log), "LOG"), (echo.bus, node_taker(echo), "PLANT")])
        sched.tick(0)
        assert log == [] and echo.seen == []  # nothing was sent: nothing to deliver
        outside.send(_frame("PLANT_TRUTH_1"))  # between ticks, from this thread
        sched.tick(1)
        truth, status = CODEC["PLANT_TRUTH_1"].frame_id, CODEC["PLANT_STATUS"].frame_id
        assert echo.seen == [(truth, 0)]  # its own handle_frame, handed every frame; stamped before tick 1's time
        assert [fid for fid, _ in log] == [truth, status]  # the reply reached the log in the same tick
        sched.tick(2)
        assert len(log) == 2 and len(echo.seen) == 1
    finally:
        for b in (outside, logged, echo.bus):
            b.shutdown()
