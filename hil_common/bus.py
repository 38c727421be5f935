"""Bus access through python-can, configured exactly as python-can's own tools are.

Options ``--interface``, ``--channel``, ``--bitrate``, ``--fd``, ``--data-bitrate``,
``--timing`` and ``--bus-kwargs`` come from :func:`can.cli.add_bus_arguments`; python-can's
configuration file (``--can-config FILE`` or its default locations) and its environment
variables (``CAN_INTERFACE``, ``CAN_CHANNEL``, ``CAN_BITRATE``, ``CAN_CONFIG``) are honoured
through :func:`can.util.load_config`. With no bus configured anywhere, the embedded default
is the bench's own python-can interface ``clutch-embedded`` (:mod:`hil_common.embedded_bus`)
on a fresh channel, all nodes in one process.
The resolved configuration is kept so that every run's report says how its bus was made, and
handed whole to the node processes the bench starts (:func:`settings_to_json`,
``--bus-json``), so that a node opens exactly the bus the bench opened: ``--fd``, ``--timing``,
``--bus-kwargs`` and whatever a configuration file or the environment added included.

A bad value the user gave (a file that cannot be read, an unknown interface, a bitrate of 0)
is a :class:`ConfigError`; a bus that cannot be opened is a :class:`BusError` (infrastructure).
"""

from __future__ import annotations

import argparse
import configparser
import errno
import json
import os
import platform
import socket
import sys
import uuid
from dataclasses import dataclass, field
from typing import Any

import can
import can.cli
import can.util

from hil_common.embedded_bus import INTERFACE as EMBEDDED_INTERFACE
from hil_common.errors import BusError, ConfigError, must_be
from hil_common.textfile import read_text

#: in-process interfaces: every node must run in this process
IN_PROCESS_INTERFACES = (EMBEDDED_INTERFACE, "virtual")
#: receive buffer asked of the kernel for a node's socket (SocketCAN), so that a node starved of CPU
#: for a moment (a loaded machine, a slow VM) finds its frames queued instead of dropped
RX_BUFFER_BYTES = 4 << 20
# Python's socket module lacks SO_RCVBUFFORCE; it is 33 in Linux's generic socket.h (x86, arm)
_SO_RCVBUFFORCE = 33 if sys.platform == "linux" and platform.machine() in ("x86_64", "aarch64", "i686", "armv7l") \
    else None
_BUS_KEYS = ("interface", "channel", "bitrate", "fd", "data_bitrate", "timing")
_TIMING_TYPES = {"BitTiming": can.BitTiming, "BitTimingFd": can.BitTimingFd}


@dataclass(frozen=True)
class BusSettings:
    """A resolved bus configuration: what ``can.Bus(**kwargs)`` gets."""

    config: dict[str, Any] = field(default_factory=dict)
    source: str = "embedded"  #: "embedded", or what supplied it ("command line", "python-can config")

    @property
    def interface(self) -> str:
        return str(self.config["interface"])

    @property
    def channel(self) -> Any:
        return self.config.get("channel")

    @property
    def is_embedded(self) -> bool:
        """True for an in-process bus (the embedded one, python-can's ``virtual``): all nodes run in this process."""
        return self.interface in IN_PROCESS_INTERFACES

    def describe(self) -> dict[str, Any]:
        """JSON-friendly description for reports."""
        return {"source": self.source, **{k: _jsonable(v) for k, v in self.config.items()}}


def _jsonable(value: Any) -> Any:
    return value if isinstance(value, (str, int, float, bool, type(None), list, dict)) else repr(value)


def embedded_settings(channel: str | None = None) -> BusSettings:
    """The embedded default bus (``clutch-embedded``) on a channel unique to this run."""
    if channel is None:
        channel = f"clutch-bench-{uuid.uuid4().hex[:8]}"
    return BusSettings({"interface": EMBEDDED_INTERFACE, "channel": channel}, source="embedded")


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """python-can's bus options plus ``--can-config`` for python-can's configuration file."""
    can.cli.add_bus_arguments(parser)
    parser.add_argument(
        "--can-config",
        metavar="FILE",
        default=argparse.SUPPRESS,
        help="python-can configuration file (INI, as read by python-can's tools)",
    )
    parser.add_argument(
        "--serial-baudrate",
        metavar="BAUD",
        default=argparse.SUPPRESS,
        help="speed of a serial CAN adapter's port (SLCAN: --interface slcan --channel /dev/ttyACM0; python-can's "
             "tty_baudrate, default 115200; ignored by USB CDC adapters such as the CANable, needed by real UARTs)",
    )
    parser.add_argument("--bus-json", metavar="FILE", default=argparse.SUPPRESS,
                        help=argparse.SUPPRESS)  # the bench's hand-over of its resolved bus to its node processes


def settings_from_namespace(ns: argparse.Namespace) -> BusSettings:
    """Resolve the bus from parsed options, python-can's config file and environment."""
    if "bus_json" in ns:
        return settings_from_json(read_text(ns.bus_json, "--bus-json"), "--bus-json")
    explicit = {k: getattr(ns, k) for k in _BUS_KEYS if k in ns}
    explicit.update(getattr(ns, "bus_kwargs", None) or {})
    settings = resolve_settings(explicit, config_file=getattr(ns, "can_config", None))
    if "serial_baudrate" in ns:
        settings = with_serial_baudrate(settings, ns.serial_baudrate)
    return settings


#: python-can's serial-port adapters and the name of their port-speed argument
SERIAL_INTERFACES = {"slcan": "tty_baudrate", "serial": "baudrate"}


def with_serial_baudrate(settings: BusSettings, baud: Any) -> BusSettings:
    """The settings with the serial port's speed of a serial adapter (``--serial-baudrate``).

    Raises:
        ConfigError: not a whole number of baud > 0, or the interface is not a serial adapter.
    """
    try:
        number = int(str(baud).strip())
    except ValueError:
        number = 0
    if number <= 0:
        raise ConfigError(must_be("--serial-baudrate", "a serial port speed in baud > 0 (e.g. 115200)", baud))
    key = SERIAL_INTERFACES.get(settings.config.get("interface"))
    if key is None:
        raise ConfigError(must_be("--serial-baudrate", "given with a serial adapter's interface (--interface "
                                  f"{' or '.join(SERIAL_INTERFACES)})", settings.config.get("interface")))
    return BusSettings({**settings.config, key: number}, settings.source)


def resolve_settings(explicit: dict[str, Any] | None = None, config_file: str | None = None) -> BusSettings:
    """Merge explicit options over python-can's configuration; embedded default when none."""
    explicit = dict(explicit or {})
    if "channel" in explicit and not str(explicit["channel"]).strip():
        raise ConfigError(must_be("--channel", "a channel name", explicit["channel"]))
    if config_file is not None:
        _check_config_file(config_file, "--can-config")
    elif os.environ.get("CAN_CONFIG"):
        _check_config_file(os.environ["CAN_CONFIG"], "CAN_CONFIG")
    has_any_source = bool(explicit.get("interface")) or config_file is not None or _python_can_configured()
    if not has_any_source:
        settings = embedded_settings(explicit.get("channel"))
        config = {**settings.config, **explicit, "interface": EMBEDDED_INTERFACE}
        _check_values(config)
        return BusSettings(config, "embedded")
    try:
        config = dict(can.util.load_config(path=config_file, config=explicit))
    except (can.CanInterfaceNotImplementedError, can.CanInitializationError, ValueError, configparser.Error) as exc:
        raise ConfigError(f"bus configuration: {exc}".replace("\n", " ")) from exc
    _check_values(config)
    source = "command line" if explicit.get("interface") else "python-can config"
    return BusSettings(config, source)


def _check_config_file(path: str, what: str) -> None:
    text = read_text(path, what)
    parser = configparser.ConfigParser()
    try:
        parser.read_string(text, source=path)
    except configparser.Error as exc:
        raise ConfigError(must_be(what, "a python-can configuration file (INI)", f"{path!r}: "
                                  f"{str(exc).splitlines()[0]}", literal=True)) from None


def _check_values(config: dict[str, Any]) -> None:
    """Values python-can would take silently: a bitrate of 0, or text where a number belongs; a serial
    adapter without its device."""
    if config.get("interface") in SERIAL_INTERFACES and not str(config.get("channel") or "").strip():
        raise ConfigError(must_be("--channel", f"the serial device of the {config['interface']} adapter (for example "
                                  "/dev/ttyACM0, COM8, or /dev/ttyUSB0@115200)", config.get("channel")))
    for key in ("bitrate", "data_bitrate"):
        if key not in config:
            continue
        value = config[key]
        try:
            number = int(value) if not isinstance(value, bool) else None
        except (TypeError, ValueError):
            number = None
        if number is None or number <= 0 or str(number) != str(value).strip():
            raise ConfigError(must_be(f"--{key.replace('_', '-')}", "bits per second > 0", value))
        config[key] = number


def _python_can_configured() -> bool:
    """True when python-can's environment or default config files name an interface."""
    if os.environ.get("CAN_INTERFACE") or os.environ.get("CAN_CONFIG"):
        return True
    if can.rc.get("interface"):
        return True
    try:
        return bool(can.util.load_file_config().get("interface"))
    except (OSError, UnicodeDecodeError, configparser.Error):  # python-can's default files; not a source then
        return False


def settings_to_json(settings: BusSettings) -> str:
    """The resolved bus configuration, whole, for a node process (:func:`settings_from_json`)."""
    config = {}
    for key, value in settings.config.items():
        if isinstance(value, tuple(_TIMING_TYPES.values())):
            value = {"__timing__": type(value).__name__, **dict(value)}
        config[key] = value
    try:
        return json.dumps({"source": settings.source, "config": config}, indent=2)
    except TypeError as exc:
        raise ConfigError(must_be("bus configuration", "values a node process can be given (JSON)",
                                  settings.config)) from exc


def settings_from_json(text: str, what: str) -> BusSettings:
    """Settings written by :func:`settings_to_json` (a bench's hand-over to its node process)."""
    try:
        data = json.loads(text)
        config = dict(data["config"])
        for key, value in config.items():
            if isinstance(value, dict) and "__timing__" in value:
                fields = dict(value)
                config[key] = _TIMING_TYPES[fields.pop("__timing__")](**fields)
        return BusSettings(config, f"{data['source']} (from the bench)")
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ConfigError(must_be(what, "a bus configuration written by the bench", f"{exc}", literal=True)) from None


def open_bus(settings: BusSettings, *, rx_ids: list[int | tuple[int, bool]] | None = None,
             **kwargs: Any) -> can.BusABC:
    """Open one node's handle on the bus, with kernel id filters for what it consumes.

    Args:
        settings: the resolved bus configuration.
        rx_ids: the identifiers to receive: 11-bit ids, or (id, extended) pairs (29-bit ids of an
            ECU's catalogue); None receives everything.

    Raises:
        BusError: python-can cannot open it; the message says what to check.
    """
    config = dict(settings.config)
    if rx_ids is not None:
        config["can_filters"] = [_filter(key) for key in rx_ids]
    config.update(kwargs)
    try:
        bus = can.Bus(**config)
    except (can.CanError, OSError, ValueError, TypeError) as exc:
        # TypeError: python-can passes --bus-kwargs straight to the interface's constructor
        raise BusError(f"cannot open the bus ({_describe(settings)}): {exc}; {_hint(settings, exc)}") from exc
    _enlarge_receive_buffer(bus)
    return bus


def _filter(key: int | tuple[int, bool]) -> dict[str, Any]:
    """A python-can filter passing exactly one identifier (11-bit, or 29-bit when extended)."""
    can_id, extended = (key, False) if isinstance(key, int) else key
    return {"can_id": can_id, "can_mask": 0x1FFFFFFF if extended else 0x7FF, "extended": bool(extended)}


def _enlarge_receive_buffer(bus: can.BusABC) -> None:
    """Ask for a large kernel receive queue where the interface has a socket (SocketCAN).

    The kernel drops what does not fit in a socket's queue; its default holds a couple of hundred
    frames, less than a second of this bench's traffic. ``SO_RCVBUFFORCE`` (allowed with
    CAP_NET_ADMIN) goes past ``net.core.rmem_max``; otherwise ``SO_RCVBUF`` gets what that allows.
    """
    sock = getattr(bus, "socket", None)
    if not isinstance(sock, socket.socket):
        return
    for option in (getattr(socket, "SO_RCVBUFFORCE", _SO_RCVBUFFORCE), socket.SO_RCVBUF):
        if option is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, option, RX_BUFFER_BYTES)
            return
        except OSError:
            continue


def _describe(settings: BusSettings) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in settings.describe().items() if k != "source")


def _hint(settings: BusSettings, exc: Exception) -> str:
    err = getattr(exc, "errno", None) or getattr(exc.__context__, "errno", None)
    if settings.interface == "socketcan":
        if err == errno.EAFNOSUPPORT:
            return ("this host's kernel has no SocketCAN: use a machine with CAN support, tools/vcan_tier.sh, "
                    "or the embedded bus (no --interface)")
        if settings.channel is None:
            return "give the CAN interface with --channel (for example --channel vcan0)"
        return (f"check that interface {settings.channel} exists and is up (for a virtual one: "
                f"ip link add dev {settings.channel} type vcan && ip link set up {settings.channel})")
    if settings.interface in SERIAL_INTERFACES:
        return (f"check that {settings.channel} is the adapter's serial device (ls /dev/ttyACM* /dev/ttyUSB*), that "
                "you may open it (the dialout group), and --serial-baudrate and --bitrate")
    return "check --interface, --channel, --bitrate and --bus-kwargs against the adapter (python-can's docs)"
