"""Bus access: a node's socket gets a large kernel receive queue where the kernel allows it."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from hil_common.bus import RX_BUFFER_BYTES, _enlarge_receive_buffer


class _SocketBus:
    """What python-can's socketcan bus offers for this: a ``socket`` attribute."""

    def __init__(self):
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)


@pytest.mark.skipif(not Path("/proc/sys/net/core/rmem_max").exists(), reason="Linux only")
def test_a_socket_interface_gets_a_large_receive_queue():
    bus = _SocketBus()
    try:
        default = bus.socket.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        _enlarge_receive_buffer(bus)
        size = bus.socket.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    finally:
        bus.socket.close()
    rmem_max = int(Path("/proc/sys/net/core/rmem_max").read_text())
    # with CAP_NET_ADMIN the kernel gives what was asked (doubled); without, what rmem_max allows
    expected = 2 * RX_BUFFER_BYTES if _may_force() else min(2 * RX_BUFFER_BYTES, 2 * rmem_max)
    assert size >= expected and size >= default


def _may_force() -> bool:
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.setsockopt(socket.SOL_SOCKET, 33, RX_BUFFER_BYTES)  # SO_RCVBUFFORCE
        return True
    except OSError:
        return False
    finally:
        probe.close()


def test_an_interface_without_a_socket_is_left_alone():
    class NoSocket:
        pass

    _enlarge_receive_buffer(NoSocket())  # the virtual bus, a serial adapter...


# -- serial adapters (SLCAN): the device and the port's speed on the command line ------------
def _parse(*argv: str):
    import argparse

    from hil_common.bus import add_bus_arguments, settings_from_namespace

    parser = argparse.ArgumentParser()
    add_bus_arguments(parser)
    return settings_from_namespace(parser.parse_args(list(argv)))


def test_slcan_device_and_serial_speed_reach_python_can(monkeypatch):
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    settings = _parse("--interface", "slcan", "--channel", "/dev/ttyACM0", "--bitrate", "500000",
                      "--serial-baudrate", "921600")
    assert settings.config == {"interface": "slcan", "channel": "/dev/ttyACM0", "bitrate": 500000,
                               "tty_baudrate": 921600}
    # python-can's own spelling (device@speed) passes through untouched
    assert _parse("--interface", "slcan", "--channel", "/dev/ttyUSB0@115200").channel == "/dev/ttyUSB0@115200"
    # python-can's serial interface names the same thing baudrate
    assert _parse("--interface", "serial", "--channel", "/dev/ttyS0", "--serial-baudrate", "9600").config[
        "baudrate"] == 9600


@pytest.mark.parametrize("argv, named", [
    (("--interface", "slcan", "--channel", "/dev/ttyACM0", "--serial-baudrate", "fast"), "--serial-baudrate"),
    (("--interface", "slcan", "--channel", "/dev/ttyACM0", "--serial-baudrate", "0"), "--serial-baudrate"),
    (("--interface", "socketcan", "--channel", "vcan0", "--serial-baudrate", "115200"), "--serial-baudrate"),
    (("--interface", "slcan", "--serial-baudrate", "115200"), "--channel"),
])
def test_bad_serial_options_name_the_option(argv, named, monkeypatch):
    from hil_common.errors import ConfigError

    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    with pytest.raises(ConfigError, match=f"`{named}`"):
        _parse(*argv)


def test_a_missing_serial_device_is_an_infrastructure_error_saying_what_to_check(tmp_path):
    from hil_common.bus import open_bus, resolve_settings
    from hil_common.errors import BusError

    device = tmp_path / "ttyACM9"
    settings = resolve_settings({"interface": "slcan", "channel": str(device), "tty_baudrate": 115200})
    with pytest.raises(BusError, match=f"{device}.*serial device"):
        open_bus(settings)
