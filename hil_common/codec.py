"""Encode and decode the contract's messages.

cantools is the reference codec. Messages sent every control sample use a fast path that is
*generated from the cantools database* at start-up (start bit, length, sign, scale and offset of
every signal), so it cannot drift from the DBC; ``tests/test_codec.py`` shows it bit-exact with
cantools over random in-range values. Both paths reject a value out of its signal's range with
an error naming the signal, the value and the range.
"""

from __future__ import annotations

from dataclasses import dataclass

from cantools.database.can import Database, Message

from hil_common.contract import load_database
from hil_common.errors import DecodeError, EncodeError


@dataclass(frozen=True)
class _FieldLayout:
    """Where and how one signal sits in a little-endian frame."""

    name: str
    start: int
    mask: int
    signed: bool
    length: int
    scale: float
    offset: float
    minimum: float
    maximum: float


def _layout(message: Message) -> tuple[_FieldLayout, ...] | None:
    """The fast-path layout, or None when a signal needs cantools (float, big-endian, mux)."""
    if message.is_multiplexed():
        return None
    fields = []
    for s in message.signals:
        if s.byte_order != "little_endian" or s.is_float:
            return None
        fields.append(
            _FieldLayout(
                name=s.name,
                start=s.start,
                mask=(1 << s.length) - 1,
                signed=s.is_signed,
                length=s.length,
                scale=s.scale,
                offset=s.offset,
                minimum=s.minimum if s.minimum is not None else -float("inf"),
                maximum=s.maximum if s.maximum is not None else float("inf"),
            )
        )
    return tuple(fields)


def _range_error(message: str, field: _FieldLayout, value) -> EncodeError:
    return EncodeError(
        f'signal "{field.name}" of message "{message}": value {value!r} is outside its range '
        f"[{field.minimum:g}, {field.maximum:g}]"
    )


class MessageCodec:
    """Encoder and decoder of one message; uses the generated fast path when possible."""

    def __init__(self, message: Message):
        self.message = message
        self.name = message.name
        self.frame_id = message.frame_id
        self.length = message.length
        self.signal_names = tuple(s.name for s in message.signals)
        self._fields = _layout(message)

    @property
    def has_fast_path(self) -> bool:
        """True when encode/decode bypass cantools."""
        return self._fields is not None

    def encode(self, signals: dict[str, float]) -> bytes:
        """Physical values to payload bytes; every signal of the message must be given."""
        if self._fields is None:
            return self.encode_cantools(signals)
        word = 0
        try:
            for f in self._fields:
                value = signals[f.name]
                if not f.minimum <= value <= f.maximum:
                    raise _range_error(self.name, f, value)
                raw = round((value - f.offset) / f.scale)
                word |= (raw & f.mask) << f.start
        except KeyError as exc:
            raise EncodeError(f'message "{self.name}": signal {exc.args[0]!r} is missing') from None
        except TypeError:
            raise EncodeError(f'message "{self.name}": signal "{f.name}" got {value!r}, expected a number') from None
        return word.to_bytes(self.length, "little")

    def decode(self, data: bytes) -> dict[str, float]:
        """Payload bytes to physical values (numbers, not named choices)."""
        if len(data) != self.length:
            raise DecodeError(f'message "{self.name}": {len(data)} bytes, expected {self.length}')
        if self._fields is None:
            return self.decode_cantools(data)
        word = int.from_bytes(data, "little")
        out = {}
        for f in self._fields:
            raw = (word >> f.start) & f.mask
            if f.signed and raw >> (f.length - 1):
                raw -= 1 << f.length
            out[f.name] = raw * f.scale + f.offset
        return out

    def encode_cantools(self, signals: dict[str, float]) -> bytes:
        """The reference path: cantools, strict."""
        try:
            return bytes(self.message.encode(signals, scaling=True, padding=False, strict=True))
        except Exception as exc:  # cantools raises its own EncodeError / KeyError
            raise EncodeError(f'message "{self.name}": {exc}') from exc

    def decode_cantools(self, data: bytes) -> dict[str, float]:
        """The reference path: cantools, no named choices."""
        try:
            return dict(self.message.decode(data, decode_choices=False, scaling=True))
        except Exception as exc:
            raise DecodeError(f'message "{self.name}": {exc}') from exc


class Codec:
    """Codecs for every message of a database, by name and by frame id."""

    def __init__(self, db: Database | None = None):
        self.db = db or load_database()
        self.by_name: dict[str, MessageCodec] = {}
        self.by_id: dict[int, MessageCodec] = {}
        for m in self.db.messages:
            mc = MessageCodec(m)
            self.by_name[m.name] = mc
            self.by_id[m.frame_id] = mc

    def __getitem__(self, name: str) -> MessageCodec:
        try:
            return self.by_name[name]
        except KeyError:
            raise EncodeError(f"unknown message {name!r}; the DBC has {sorted(self.by_name)}") from None

    def choices(self, message: str, signal: str) -> dict[int, str]:
        """The value table of an enumerated signal, value -> name."""
        sig = self.db.get_message_by_name(message).get_signal_by_name(signal)
        return {int(k): str(v) for k, v in (sig.choices or {}).items()}

    def choice_value(self, message: str, signal: str, name: str) -> int:
        """The number of a named choice; raises EncodeError when the name is not in the table."""
        for value, label in self.choices(message, signal).items():
            if label == name:
                return value
        raise EncodeError(
            f'signal "{signal}" of message "{message}": no choice {name!r}; '
            f"expected one of {list(self.choices(message, signal).values())}"
        )
