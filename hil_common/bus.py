"""Bus access through python-can, configured exactly as python-can's own tools are.

Options ``--interface``, ``--channel``, ``--bitrate``, ``--fd``, ``--data-bitrate``,
``--timing`` and ``--bus-kwargs`` come from :func:`can.cli.add_bus_arguments`; python-can's
configuration file (``--can-config FILE`` or its default locations) and its environment
variables (``CAN_INTERFACE``, ``CAN_CHANNEL``, ``CAN_BITRATE``, ``CAN_CONFIG``) are honoured
through :func:`can.util.load_config`. With no bus configured anywhere, the embedded default
is python-can's ``virtual`` interface on a fresh channel, all nodes in one process.
The resolved configuration is kept so that every run's report says how its bus was made.
"""

from __future__ import annotations

import argparse
import os
import uuid
from dataclasses import dataclass, field
from typing import Any

import can
import can.cli
import can.util

from hil_common.errors import ConfigError

EMBEDDED_INTERFACE = "virtual"
_BUS_KEYS = ("interface", "channel", "bitrate", "fd", "data_bitrate", "timing")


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
        """True for the in-process virtual bus: all nodes must run in this process."""
        return self.interface == EMBEDDED_INTERFACE

    def describe(self) -> dict[str, Any]:
        """JSON-friendly description for reports."""
        return {"source": self.source, **{k: _jsonable(v) for k, v in self.config.items()}}


def _jsonable(value: Any) -> Any:
    return value if isinstance(value, (str, int, float, bool, type(None), list, dict)) else repr(value)


def embedded_settings(channel: str | None = None) -> BusSettings:
    """The embedded default bus: python-can ``virtual`` on a channel unique to this run."""
    channel = channel or f"clutch-bench-{uuid.uuid4().hex[:8]}"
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


def settings_from_namespace(ns: argparse.Namespace) -> BusSettings:
    """Resolve the bus from parsed options, python-can's config file and environment."""
    explicit = {k: getattr(ns, k) for k in _BUS_KEYS if k in ns}
    explicit.update(getattr(ns, "bus_kwargs", {}) or {})
    return resolve_settings(explicit, config_file=getattr(ns, "can_config", None))


def resolve_settings(explicit: dict[str, Any] | None = None, config_file: str | None = None) -> BusSettings:
    """Merge explicit options over python-can's configuration; embedded default when none."""
    explicit = dict(explicit or {})
    if config_file is not None and not os.path.isfile(config_file):
        raise ConfigError(f"--can-config: no such file {config_file!r}")
    has_any_source = bool(explicit.get("interface")) or config_file is not None or _python_can_configured()
    if not has_any_source:
        settings = embedded_settings(explicit.get("channel"))
        return BusSettings({**settings.config, **explicit, "interface": EMBEDDED_INTERFACE}, "embedded")
    try:
        config = can.util.load_config(path=config_file, config=explicit)
    except (can.CanInterfaceNotImplementedError, can.CanInitializationError, ValueError) as exc:
        raise ConfigError(f"bus configuration: {exc}") from exc
    source = "command line" if explicit.get("interface") else "python-can config"
    return BusSettings(dict(config), source)


def _python_can_configured() -> bool:
    """True when python-can's environment or default config files name an interface."""
    if os.environ.get("CAN_INTERFACE") or os.environ.get("CAN_CONFIG"):
        return True
    if can.rc.get("interface"):
        return True
    try:
        return bool(can.util.load_file_config().get("interface"))
    except Exception:  # an unreadable default file is python-can's business, not a source
        return False


def open_bus(settings: BusSettings, *, rx_ids: list[int] | None = None, **kwargs: Any) -> can.BusABC:
    """Open one node's handle on the bus, with kernel id filters for what it consumes."""
    config = dict(settings.config)
    if rx_ids is not None:
        config["can_filters"] = [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in rx_ids]
    config.update(kwargs)
    try:
        return can.Bus(**config)
    except (can.CanError, OSError, ValueError) as exc:
        raise ConfigError(f"cannot open bus {settings.describe()}: {exc}") from exc
