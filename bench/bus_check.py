"""Before a run: can the bus carry the ECU's catalogue at the scenario's rates?

* CAN FD: a catalogue with CAN FD frames needs a bus opened for them (``--fd``), the embedded bus
  too: its handles are classic unless opened with ``fd`` (as a SocketCAN socket is), and a node
  sending an FD frame on one would fail in the middle of the run.
* Bus load: on a bus with a real bitrate (a hardware interface, or a lockstep run with the
  bus-timing model) the load of the run's periodic messages, at their periods and with worst-case
  bit stuffing (:mod:`hil_common.busload`), must stay within the limit (default 70%); a run that
  would exceed it is refused with the figure (exit status 2) unless forced. vcan and the embedded
  bus have no bitrate: the load is computed at the catalogue's bitrate for reference, not checked,
  and the report says so.

The same assessment is written into the run's metrics (``bus_load``) and summary.
"""

from __future__ import annotations

from hil_common.bus import EMBEDDED_INTERFACE, BusSettings
from hil_common.contract import load_database
from hil_common.busload import DEFAULT_LOAD_LIMIT, bus_load, catalogue_bitrate, fd_messages
from hil_common.errors import ConfigError, must_be

#: python-can interfaces without a bitrate of their own (their frames take no wire time)
UNTIMED_INTERFACES = (EMBEDDED_INTERFACE, "udp_multicast")


def real_bitrate(bus: dict, mapping, *, modelled: bool = False) -> tuple[int, int | None, str] | None:
    """The (nominal, data, where from) bitrates of a bus with a real bitrate; None for vcan and the embedded bus.

    Args:
        bus: a bus description (:meth:`hil_common.bus.BusSettings.describe`).
        mapping: the run's mapping (its catalogue's bitrates are the fallback).
        modelled: the run delivers frames after their wire time (the lockstep bus-timing model).
    """
    interface = str(bus.get("interface", ""))
    channel = str(bus.get("channel") or "")
    untimed = interface in UNTIMED_INTERFACES or (interface == "socketcan" and channel.startswith("vcan"))
    if untimed and not modelled:
        return None
    nominal, data = catalogue_bitrate(mapping)
    if bus.get("bitrate"):
        return int(bus["bitrate"]), int(bus["data_bitrate"]) if bus.get("data_bitrate") else data, "--bitrate"
    where = "the bus-timing model at the catalogue's bitrate" if modelled else "the catalogue's bitrate (Baudrate)"
    return nominal, data, where


def assess(scenario, bus: dict, *, limit: float = DEFAULT_LOAD_LIMIT, modelled: bool | str | None = False,
           forced: bool = False) -> dict:
    """The bus load of a run: per message and in total, at the bus's bitrate or, without one, the catalogue's.

    ``modelled``: the lockstep bus-timing model's scope (``"ecu"``: only the ECU's traffic takes the
    modelled wire, so only its messages load it; ``"all"`` or True: every message)."""
    from bench.drivers import ecu_traffic

    mapping = scenario.mapping
    real = real_bitrate(bus, mapping, modelled=bool(modelled)) if bus else None
    nominal, data, where = real if real is not None else (*catalogue_bitrate(mapping), None)
    periods = scenario.periods
    if modelled == "ecu":
        on_wire = set(ecu_traffic(mapping, load_database()))
        periods = {name: period for name, period in periods.items() if name in on_wire}
        where += "; the ECU's traffic only, as --bus-timing ecu models it"
    loads = bus_load(periods, nominal, mapping=mapping, data_bitrate=data)
    total = sum(m.load for m in loads)
    if not bus:
        note = (f"the run's bus is not known: the load is computed at the catalogue's {nominal / 1e3:g} kbit/s for "
                "reference and not checked")
    elif real is None:
        note = (f"{bus.get('interface')} {bus.get('channel') or ''}".strip() + " has no bitrate: the load is computed "
                f"at the catalogue's {nominal / 1e3:g} kbit/s for reference and not checked")
    else:
        note = f"at {nominal / 1e3:g} kbit/s ({where}), limit {limit:.0%}" + (" (forced)" if forced else "")
    return {"bitrate": nominal, "data_bitrate": data, "bitrate_source": where, "checked": real is not None,
            "limit": limit, "forced": forced, "total": total, "note": note,
            "messages": {m.name: {"period_s": m.period_s, "bits": m.bits, "data_bits": m.data_bits, "fd": m.fd,
                                  "load": m.load} for m in loads}}


def check_fd(mapping, settings: BusSettings) -> None:
    """Refuse a catalogue with CAN FD frames on a bus not opened for them (``--fd``), before it starts.

    Raises:
        ConfigError: naming the option, the catalogue and its FD messages.
    """
    fd = fd_messages(mapping)
    if fd and not settings.config.get("fd"):
        raise ConfigError(must_be("--fd", f"given: the catalogue {mapping.catalogue.ecu.path.name} sends CAN FD frames "
                                  f"({', '.join(fd)}) and the bus {settings.interface} is opened for classic CAN",
                                  "no --fd", literal=True))


def check_bus(scenario, settings: BusSettings, *, limit: float = DEFAULT_LOAD_LIMIT, force: bool = False,
              modelled: bool | str | None = False) -> dict:
    """Refuse a run the bus cannot carry (CAN FD frames on a classic bus, a load over ``limit``).

    Returns:
        The assessment (:func:`assess`), for the run's report.

    Raises:
        ConfigError: the catalogue has CAN FD frames and the bus is not opened for them, or the
            load exceeds the limit on a bus with a real bitrate and ``force`` is not set.
    """
    if isinstance(limit, bool) or not isinstance(limit, (int, float)) or not 0 < limit <= 1:
        raise ConfigError(must_be("--bus-load-limit", "a percentage in (0, 100]", limit * 100))
    check_fd(scenario.mapping, settings)
    result = assess(scenario, settings.describe(), limit=limit, modelled=modelled, forced=force)
    if result["checked"] and result["total"] > limit and not force:
        worst = sorted(result["messages"].items(), key=lambda kv: -kv[1]["load"])[:3]
        detail = ", ".join(f"{name} {m['load']:.1%}" for name, m in worst)
        raise ConfigError(f"the bus would be loaded {result['total']:.1%} {result['note']}: over the limit ({detail}, "
                          "...); slow the periodic messages (plant.sensor_period, plant.truth_period, "
                          "ecu.status_period, ecu.Ts), raise --bus-load-limit, or give --force-bus-load")
    return result


__all__ = ["assess", "check_bus", "check_fd", "real_bitrate", "UNTIMED_INTERFACES"]
