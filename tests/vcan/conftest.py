"""Fixtures for the real-SocketCAN ("vcan") tier.

These tests are only ever run by ``tools/vcan_tier.sh``, which provides a
kernel with the ``vcan`` module and an up ``vcan0`` interface (on the host
when its kernel has CAN support, otherwise inside a throwaway virtme-ng VM).
The host tier deselects them through ``addopts = "-m 'not vcan'"``.

When they do run and SocketCAN is missing, that is a broken tier, never a
reason to skip: the ``vcan_channel`` fixture FAILS with a message saying what
is missing and how to get it.

Environment:
  VCAN_CHANNEL  interface name to use (default: vcan0)
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest

DEFAULT_CHANNEL = "vcan0"

_HOW_TO = (
    "Run this tier with tools/vcan_tier.sh: it uses the host's vcan when the "
    "kernel has it, and otherwise boots a throwaway virtme-ng VM with a kernel "
    "that does (see the README, 'Real SocketCAN tier')."
)


def _socketcan_problem(channel: str) -> str | None:
    """Return why SocketCAN on *channel* is unusable, or None when it works."""
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no socket.AF_CAN (not Linux?)"
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        return f"the kernel has no SocketCAN (socket(AF_CAN) failed: {exc})"
    try:
        s.bind((channel,))
    except OSError as exc:
        return (
            f"cannot bind a CAN_RAW socket to {channel!r} ({exc}); "
            f"create it with: modprobe vcan && ip link add dev {channel} type vcan "
            f"&& ip link set up {channel}"
        )
    finally:
        s.close()
    operstate = Path(f"/sys/class/net/{channel}/operstate")
    flags = Path(f"/sys/class/net/{channel}/flags")
    try:
        up = int(flags.read_text().strip(), 16) & 0x1  # IFF_UP
    except OSError:
        up = 1  # sysfs not mounted: the bind above already proved it exists
    if not up:
        return (
            f"{channel} exists but is down (operstate "
            f"{operstate.read_text().strip() if operstate.exists() else '?'}); "
            f"run: ip link set up {channel}"
        )
    return None


@pytest.fixture(scope="session")
def vcan_channel() -> str:
    """Name of an up SocketCAN interface (vcan0 unless VCAN_CHANNEL says)."""
    channel = os.environ.get("VCAN_CHANNEL", DEFAULT_CHANNEL)
    problem = _socketcan_problem(channel)
    if problem:
        pytest.fail(f"vcan tier: SocketCAN unavailable: {problem}. {_HOW_TO}", pytrace=False)
    return channel


@pytest.fixture
def make_bus(vcan_channel):
    """Factory for python-can socketcan buses on the vcan channel; all are shut down after the test."""
    import can

    buses: list[can.BusABC] = []

    def _make(**kwargs) -> can.BusABC:
        kwargs.setdefault("receive_own_messages", False)
        bus = can.Bus(interface="socketcan", channel=vcan_channel, **kwargs)
        buses.append(bus)
        return bus

    yield _make
    for bus in buses:
        bus.shutdown()

