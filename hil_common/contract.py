"""The message contract: the project's DBC file, loaded once through importlib.resources."""

from __future__ import annotations

import functools
from importlib import resources

import cantools
from cantools.database.can import Database, Message

DBC_PACKAGE = "dbc"
DBC_FILE = "clutch.dbc"

# Node names of the contract.
BENCH = "BENCH"
ECU = "ECU"
PLANT = "PLANT"


def dbc_path() -> resources.abc.Traversable:
    """The installed DBC file (found through the package, not the working directory)."""
    return resources.files(DBC_PACKAGE) / DBC_FILE


@functools.lru_cache(maxsize=None)
def load_database() -> Database:
    """The contract as a strict cantools database (overlapping signals are an error)."""
    text = dbc_path().read_text(encoding="utf-8")
    return cantools.database.load_string(text, database_format="dbc", strict=True)


def attribute(message: Message, name: str, default=None, db: Database | None = None):
    """A DBC message attribute's value; else the definition's default (``BA_DEF_DEF_``); else ``default``."""
    attrs = message.dbc.attributes if message.dbc is not None else {}
    definition = (db or load_database()).dbc.attribute_definitions.get(name)
    if name in attrs:
        value = attrs[name].value
        if definition is not None and definition.type_name == "ENUM" and isinstance(value, int):
            return definition.choices[value]  # cantools keeps BA_ enum values as indexes
        return value
    if definition is not None and definition.default_value is not None:
        return definition.default_value
    return default


def cycle_time_s(message: Message) -> float | None:
    """The message's DBC cycle time in seconds, or None for event messages."""
    return message.cycle_time / 1000.0 if message.cycle_time else None


def bitrate(db: Database | None = None) -> int:
    """The bus bitrate declared by the DBC's ``Baudrate`` attribute."""
    db = db or load_database()
    return int(db.dbc.attributes["Baudrate"].value)


def messages_received_by(node: str, db: Database | None = None) -> list[Message]:
    """Messages with at least one signal that ``node`` receives."""
    db = db or load_database()
    return [m for m in db.messages if any(node in s.receivers for s in m.signals)]


def messages_sent_by(node: str, db: Database | None = None) -> list[Message]:
    """Messages that ``node`` transmits."""
    db = db or load_database()
    return [m for m in db.messages if node in m.senders]
