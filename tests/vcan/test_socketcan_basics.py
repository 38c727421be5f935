"""First real-SocketCAN tests: python-can's socketcan interface on a kernel vcan.

They prove the tier end to end (kernel frame exchange, kernel timestamps,
kernel id filters, the broadcast manager, interop with can-utils). They run in
a TCG virtual machine where Python is ~10x slower than on the host, so every
wait is a generous deadline and nothing asserts on wall-clock speed; timing
checks use the kernel's own receive timestamps and wide bounds.
"""

from __future__ import annotations

import shutil
import subprocess
import time
from pathlib import Path

import can
import pytest

pytestmark = pytest.mark.vcan

#: Generous per-frame deadline (s): the VM is slow, a lost frame is still a failure.
RX_TIMEOUT = 10.0


def recv_n(bus: can.BusABC, n: int, deadline_s: float = 30.0) -> list[can.Message]:
    """Receive exactly *n* frames from *bus* or fail after *deadline_s*."""
    got: list[can.Message] = []
    end = time.monotonic() + deadline_s
    while len(got) < n:
        left = end - time.monotonic()
        if left <= 0:
            break
        msg = bus.recv(timeout=min(left, RX_TIMEOUT))
        if msg is not None:
            got.append(msg)
    assert len(got) == n, f"received {len(got)} of {n} frames within {deadline_s} s: {got}"
    return got


def drain(bus: can.BusABC, quiet_s: float = 0.5) -> list[can.Message]:
    """Read until the bus has been quiet for *quiet_s*."""
    out = []
    while (msg := bus.recv(timeout=quiet_s)) is not None:
        out.append(msg)
    return out


def same_frame(a: can.Message, b: can.Message) -> bool:
    return (
        a.arbitration_id == b.arbitration_id
        and a.is_extended_id == b.is_extended_id
        and a.is_remote_frame == b.is_remote_frame
        and a.is_fd == b.is_fd
        and a.dlc == b.dlc
        and bytes(a.data) == bytes(b.data)
    )


# --------------------------------------------------------------------------- exchange


def test_two_buses_exchange_frames_both_ways(make_bus, vcan_channel):
    a, b = make_bus(), make_bus()
    sent_ab = [
        can.Message(arbitration_id=0x123, data=b"\xde\xad\xbe\xef", is_extended_id=False),
        can.Message(arbitration_id=0x1ABCDEF0, data=bytes(range(8)), is_extended_id=True),
        can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False),
        can.Message(arbitration_id=0x321, is_remote_frame=True, dlc=4, is_extended_id=False),
    ]
    for m in sent_ab:
        a.send(m)
    got = recv_n(b, len(sent_ab))
    for s, r in zip(sent_ab, got):
        assert same_frame(s, r), (s, r)
        assert r.channel == vcan_channel
        # No is_rx check: vcan loops frames back locally, the kernel flags every
        # frame sent from this host with MSG_DONTROUTE, so python-can reports
        # is_rx=False even for another socket's frames.

    reply = can.Message(arbitration_id=0x456, data=b"\x01\x02", is_extended_id=False)
    b.send(reply)
    (r,) = recv_n(a, 1)
    assert same_frame(reply, r)
    # Neither bus sees its own frames (receive_own_messages=False is the default).
    assert a.recv(timeout=0.5) is None
    assert b.recv(timeout=0.5) is None


def test_receive_own_messages_is_honoured_by_the_kernel(make_bus):
    own = make_bus(receive_own_messages=True)
    msg = can.Message(arbitration_id=0x42, data=b"\x42", is_extended_id=False)
    own.send(msg)
    (echo,) = recv_n(own, 1)
    assert same_frame(msg, echo)


def test_can_fd_frames_on_vcan(make_bus):
    a, b = make_bus(fd=True), make_bus(fd=True)
    fd = can.Message(
        arbitration_id=0x18DAF110, data=bytes(range(64)), is_fd=True, bitrate_switch=True,
        is_extended_id=True,
    )
    a.send(fd)
    (r,) = recv_n(b, 1)
    assert same_frame(fd, r)
    assert r.bitrate_switch
    assert len(r.data) == 64


# --------------------------------------------------------------------------- timestamps


def test_kernel_receive_timestamps_present_and_monotonic(make_bus):
    tx, rx = make_bus(), make_bus()
    n = 50
    t_before = time.time()
    for i in range(n):
        tx.send(can.Message(arbitration_id=0x200, data=i.to_bytes(2, "big"), is_extended_id=False))
    got = recv_n(rx, n)
    t_after = time.time()

    stamps = [m.timestamp for m in got]
    # The kernel stamps each skb on reception (SO_TIMESTAMPNS): the stamps are
    # wall-clock seconds, taken between our first send and our last recv.
    assert all(ts > 1e9 for ts in stamps), stamps[:3]
    slack = 1.0  # clock granularity only; no speed assumption
    assert t_before - slack <= stamps[0], (t_before, stamps[0])
    assert stamps[-1] <= t_after + slack, (stamps[-1], t_after)
    assert stamps == sorted(stamps), "kernel receive timestamps went backwards"
    assert [int.from_bytes(m.data, "big") for m in got] == list(range(n))


# --------------------------------------------------------------------------- kernel filters


def test_kernel_id_filters_drop_non_matching_frames(make_bus):
    tx = make_bus()
    rx = make_bus(
        can_filters=[
            {"can_id": 0x123, "can_mask": 0x7FF, "extended": False},
            {"can_id": 0x18FF0000, "can_mask": 0x1FFF0000, "extended": True},
        ]
    )
    frames = [
        (0x100, False), (0x123, False), (0x124, False), (0x18FF1234, True),
        (0x18FE1234, True), (0x123, True), (0x7FF, False), (0x18FFABCD, True),
    ]
    for arb, ext in frames:
        tx.send(can.Message(arbitration_id=arb, is_extended_id=ext, data=b"\x00"))

    wanted = [(0x123, False), (0x18FF1234, True), (0x18FFABCD, True)]
    # _recv_internal is python-can's documented backend hook; its second value
    # says "already filtered": True means the kernel applied the filter, so
    # every frame that reaches the socket queue must already match.
    seen = []
    end = time.monotonic() + 30
    while len(seen) < len(wanted) and time.monotonic() < end:
        msg, kernel_filtered = rx._recv_internal(timeout=RX_TIMEOUT)
        if msg is None:
            continue
        assert kernel_filtered is True
        seen.append((msg.arbitration_id, msg.is_extended_id))
    assert seen == wanted
    msg, _ = rx._recv_internal(timeout=1.0)
    assert msg is None, f"non-matching frame reached the socket: {msg}"


def test_set_filters_at_runtime(make_bus):
    tx, rx = make_bus(), make_bus()
    rx.set_filters([{"can_id": 0x300, "can_mask": 0x7F0, "extended": False}])
    for arb in (0x2FF, 0x300, 0x30F, 0x310):
        tx.send(can.Message(arbitration_id=arb, is_extended_id=False))
    got = recv_n(rx, 2)
    assert [m.arbitration_id for m in got] == [0x300, 0x30F]
    assert rx.recv(timeout=1.0) is None


# --------------------------------------------------------------------------- broadcast manager


def test_send_periodic_uses_bcm_and_keeps_the_period(make_bus):
    from can.interfaces.socketcan import CyclicSendTask

    tx, rx = make_bus(), make_bus()
    period = 0.1
    window = 4.0
    msg = can.Message(arbitration_id=0x0C0, data=b"\x11\x22", is_extended_id=False)
    task = tx.send_periodic(msg, period)
    try:
        assert isinstance(task, CyclicSendTask), type(task)  # kernel BCM, not a Python thread
        got = []
        t_end = time.monotonic() + window
        while time.monotonic() < t_end:
            m = rx.recv(timeout=0.5)
            if m is not None:
                got.append(m)

        # Change the payload through the BCM and see it on the bus.
        task.modify_data(can.Message(arbitration_id=0x0C0, data=b"\x33\x44", is_extended_id=False))
        newer = []
        end = time.monotonic() + 30
        while not newer and time.monotonic() < end:
            m = rx.recv(timeout=RX_TIMEOUT)
            if m is not None and bytes(m.data) == b"\x33\x44":
                newer.append(m)
        assert newer, "modify_data() never reached the bus"
    finally:
        task.stop()

    expected = window / period  # 40
    assert all(m.arbitration_id == 0x0C0 and bytes(m.data) == b"\x11\x22" for m in got)
    # Counts over a generous window: the kernel sends, so even a slow VM should
    # be within these bounds; it can never exceed the period's count by much.
    assert 0.3 * expected <= len(got) <= 1.5 * expected + 3, len(got)
    # The mean interval from kernel stamps is close to the requested period.
    ts = [m.timestamp for m in got]
    mean = (ts[-1] - ts[0]) / (len(ts) - 1)
    assert 0.8 * period <= mean <= 3 * period, mean

    # After stop() the kernel sends nothing more.
    drain(rx, quiet_s=3 * period)
    assert rx.recv(timeout=5 * period) is None


def test_send_periodic_with_duration_stops_by_itself(make_bus):
    tx, rx = make_bus(), make_bus()
    period, duration = 0.05, 0.5
    task = tx.send_periodic(
        can.Message(arbitration_id=0x0C1, data=b"\x01", is_extended_id=False), period, duration
    )
    try:
        # Wait well past the duration, then count: the BCM stopped on its own.
        got = []
        end = time.monotonic() + duration + 5.0
        while time.monotonic() < end:
            m = rx.recv(timeout=0.5)
            if m is not None:
                got.append(m)
        assert 1 <= len(got) <= duration / period + 3, len(got)
        assert rx.recv(timeout=1.0) is None
    finally:
        task.stop()


# --------------------------------------------------------------------------- can-utils interop


def _need(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        pytest.fail(f"{tool} not found: install can-utils (apt-get install can-utils)", pytrace=False)
    return path


@pytest.mark.parametrize(
    "spec, arb, ext, data, rtr",
    [
        ("123#DEADBEEF", 0x123, False, b"\xde\xad\xbe\xef", False),
        ("1ABCDEF0#0011223344556677", 0x1ABCDEF0, True, bytes.fromhex("0011223344556677"), False),
        ("7FF#", 0x7FF, False, b"", False),
        ("321#R", 0x321, False, b"", True),
    ],
)
def test_cansend_frame_is_received_by_python_can(make_bus, vcan_channel, spec, arb, ext, data, rtr):
    cansend = _need("cansend")
    rx = make_bus()
    subprocess.run([cansend, vcan_channel, spec], check=True, timeout=60)
    (m,) = recv_n(rx, 1)
    assert m.arbitration_id == arb
    assert m.is_extended_id is ext
    assert m.is_remote_frame is rtr
    assert bytes(m.data) == data


def _rcvlist_entries() -> int | None:
    p = Path("/proc/net/can/rcvlist_all")
    try:
        return sum(1 for line in p.read_text().splitlines() if line.strip().startswith(("vcan", "can")))
    except OSError:
        return None


def _wait_until_listening(proc: subprocess.Popen, before: int | None, deadline_s: float = 60.0):
    """Block until candump has registered its CAN receiver (so no frame is missed)."""
    if before is None:  # no procfs view of the receive lists: fall back to a pause
        time.sleep(5.0)
        return
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        if proc.poll() is not None:
            pytest.fail(f"candump exited early with {proc.returncode}: {proc.stderr.read()}")
        now = _rcvlist_entries()
        if now is not None and now > before:
            return
        time.sleep(0.05)
    pytest.fail("candump never registered a receiver on the CAN interface")


def test_candump_log_of_python_can_frames_parses_with_can_io(make_bus, vcan_channel, tmp_path):
    candump = _need("candump")
    tx = make_bus(fd=True)
    sent = [
        can.Message(arbitration_id=0x123, data=b"\xde\xad\xbe\xef", is_extended_id=False),
        can.Message(arbitration_id=0x1ABCDEF0, data=bytes(range(8)), is_extended_id=True),
        can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False),
        can.Message(arbitration_id=0x321, is_remote_frame=True, dlc=3, is_extended_id=False),
        can.Message(arbitration_id=0x0AB, data=bytes(range(12)), is_fd=True, is_extended_id=False),
    ]

    before = _rcvlist_entries()
    proc = subprocess.Popen(
        [candump, "-L", "-n", str(len(sent)), vcan_channel],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        _wait_until_listening(proc, before)
        for m in sent:
            tx.send(m)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err

    log = tmp_path / "candump.log"
    log.write_text(out)
    lines = out.splitlines()
    assert len(lines) == len(sent), out
    assert all(f" {vcan_channel} " in line for line in lines), out

    parsed = list(can.io.CanutilsLogReader(str(log)))
    assert len(parsed) == len(sent)
    for s, p in zip(sent, parsed):
        assert p.channel == vcan_channel
        assert p.arbitration_id == s.arbitration_id
        assert p.is_extended_id == s.is_extended_id
        assert p.is_remote_frame == s.is_remote_frame
        assert p.is_fd == s.is_fd
        if not s.is_remote_frame:
            assert bytes(p.data) == bytes(s.data)
    stamps = [p.timestamp for p in parsed]
    assert stamps == sorted(stamps) and stamps[0] > 1e9
