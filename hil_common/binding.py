"""Per-message bindings: the bench's quantities (SI, bench codes) to a protected frame and back.

What phase 2's nodes call once per frame. A :class:`FrameEncoder` owns a preallocated frame
buffer and the message's E2E sender: it converts the quantities into the catalogue's signal
values, packs them with the generated codec (:mod:`hil_common.fastcodec`; cantools for
multiplexed and float messages), stamps counter and CRC in place and hands out the payload with
everything ``can.Message`` needs (identifier, extended flag, FD flag, bitrate switch). A
:class:`FrameDecoder` checks a received payload's E2E (AUTOSAR status names, counts kept) and
converts its signals back into quantities; a multiplexed frame yields the quantities of the page
it carries.

Encoders and decoders are stateful (counter, receiver sequence): make one per node and message
(:meth:`hil_common.mapping.Mapping.encoder`, :meth:`~hil_common.mapping.Mapping.decoder`).
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Callable, NamedTuple

import can
from cantools.database.can import Message, Signal

from hil_common.binding_codegen import (UNMAPPED, compile_decoder, compile_encoder, compile_overlay,
                                        compile_page_decoder, compile_page_encoders, pages_supported)
from hil_common.e2e_profiles import E2ECheckStatus, E2EReceiver, E2ESender
from hil_common.errors import DecodeError, EncodeError
from hil_common.fastcodec import field_layout, supports

__all__ = ["UNMAPPED", "FrameDecoder", "FrameEncoder", "Reception", "signal_bits"]


def signal_bits(signal: Signal, frame_length: int) -> frozenset[int]:
    """Frame bits (byte * 8 + bit, bit 0 the byte's LSB) the signal occupies."""
    f = field_layout(signal, frame_length)
    bits = range(f.shift, f.shift + f.length)
    if not f.big_endian:
        return frozenset(bits)
    return frozenset((frame_length - 1 - q // 8) * 8 + q % 8 for q in bits)


class Reception(NamedTuple):
    """A checked frame: its quantities (None when E2E rejected it) and its E2E status."""

    values: dict | None
    status: E2ECheckStatus


class _Binding:
    """What encoder and decoder share: the message's identity and the per-quantity conversions."""

    def __init__(self, spec, message: Message, bindings):
        self.spec = spec
        self.name = spec.name
        self.frame_id: int = spec.frame_id
        self.is_extended_id: bool = spec.is_extended
        self.is_fd: bool = spec.is_fd
        self.bitrate_switch: bool = spec.bitrate_switch
        self.length: int = spec.length
        self.period_s: float | None = spec.period_s
        self.quantities = tuple(b.quantity.name for b in bindings)
        self.bindings = tuple(bindings)
        self._message = message
        #: straight-line code (hil_common.binding_codegen), per page for a multiplexed message; else cantools
        self._generated = supports(message) or pages_supported(message, spec.multiplexer)
        self._signals = {s.name: s for s in message.signals}
        self._reals = tuple((b.quantity.name, b.signal, b.conversion.gain, b.conversion.offset)
                            for b in bindings if b.quantity.kind == "real")
        self._enums = tuple((b.quantity.name, b.signal, b.to_ecu, b.to_bench)
                            for b in bindings if b.quantity.kind == "enum")
        self._counts = tuple((b.quantity.name, b.signal, b.modulo) for b in bindings if b.quantity.kind == "count")
        #: quantity -> the range (SI or count) its signal's declared range carries
        self.limits = {q: _si_range(self._signals[s], gain, offset) for q, s, gain, offset in self._reals}
        self.limits.update({q: (0, modulo - 1) for q, _, modulo in self._counts})


class FrameEncoder(_Binding):
    """Quantities -> protected payload of one message (one per sending node)."""

    def __init__(self, spec, message: Message, bindings):
        super().__init__(spec, message, bindings)
        self._buf = bytearray(self.length)
        self.e2e = E2ESender(spec.e2e, self.length) if spec.e2e is not None else None
        self._template = {**spec.constants, **{s: _zero(self._signals[s]) for s in spec.e2e_signals}}
        self._alive = spec.alive_counter  #: (signal, modulo) or None
        self.alive = -1 if self._alive is None else self._alive[1] - 1  #: the last alive counter sent
        alive = None if self._alive is None else self._alive[0]
        self._encode_into = self._page_encoders = None
        if spec.multiplexer is not None and self._generated:
            self._page_encoders = compile_page_encoders(self.name, message, bindings, self._template, alive,
                                                        spec.multiplexer, spec.pages)
        elif self._generated:
            self._encode_into = compile_encoder(self.name, message, bindings, self._template, alive)
        self.pages = spec.pages
        self._overlays: dict[tuple[str, ...], Callable] = {}  #: compiled overlays by the signals they write
        self._own_encoders: dict[tuple[str, ...], Callable] = {}  #: generated encoders with a sender's own signals
        if spec.multiplexer is not None:
            self._page_signals = {page: {s.name for s in message.signals
                                         if s.multiplexer_ids is None or page in s.multiplexer_ids}
                                  for page in spec.pages}
        self.sent = 0

    def encode(self, values: dict, page: int | None = None, signals: dict | None = None) -> bytes:
        """The protected payload carrying ``values`` (every quantity of the message, or of ``page``).

        Args:
            values: quantity -> SI value (real), bench code (enum) or integer (count, wrapped to
                the signal's modulo).
            page: the multiplexer value, for a multiplexed message.
            signals: values of signals no quantity drives, for this frame instead of their
                constants (a sender's own counts); physical values of the catalogue's signals.

        Raises:
            EncodeError: a quantity is missing, has no ECU value, or is outside its signal's range.
        """
        return self._encode(values, page, None, signals)

    def encode_clipped(self, values: dict, page: int | None = None,
                       signals: dict | None = None) -> tuple[bytes, tuple[str, ...]]:
        """Like :meth:`encode`, but values outside a signal's range are clipped to it and named."""
        clipped: list[str] = []
        encode_into = self._encode_into
        if encode_into is None:
            data = self._encode(values, page, clipped, signals)
            return data, tuple(clipped)
        if signals:
            encode_into = self._with_own(signals)
        # the periodic frames' path: one generated function, then the E2E stamp (what _encode does)
        if self._alive is not None:
            self.alive = (self.alive + 1) % self._alive[1]
        buf = self._buf
        try:
            encode_into(buf, values, clipped, self.alive, signals)
        except KeyError as exc:
            raise EncodeError(self._missing(values, exc.args[0])) from None
        except TypeError:
            raise EncodeError(self._not_a_number(values)) from None
        if self.e2e is not None:
            self.e2e.protect(buf)
        self.sent += 1
        return bytes(buf), (tuple(clipped) if clipped else ())

    def message(self, values: dict, page: int | None = None, timestamp: float = 0.0) -> can.Message:
        """The frame, ready for ``bus.send``."""
        return can.Message(timestamp=timestamp, arbitration_id=self.frame_id, is_extended_id=self.is_extended_id,
                           is_fd=self.is_fd, bitrate_switch=self.bitrate_switch, data=self.encode(values, page))

    def _encode(self, values: dict, page: int | None, clipped: list | None, signals: dict | None = None) -> bytes:
        if self._alive is not None:
            self.alive = (self.alive + 1) % self._alive[1]
        encode_into = self._encode_into
        if self._page_encoders is not None:
            encode_into = self._page_encoders.get(page)
            if encode_into is None:
                raise EncodeError(f'message "{self.name}" is multiplexed: give page, one of {list(self.pages)}')
        own = signals if signals and encode_into is not None and encode_into is self._encode_into else None
        if own:
            encode_into = self._with_own(own)
        if encode_into is not None:
            try:
                encode_into(self._buf, values, clipped, self.alive, own)
            except KeyError as exc:
                raise EncodeError(self._missing(values, exc.args[0])) from None
            except TypeError:
                raise EncodeError(self._not_a_number(values)) from None
        else:
            self._buf[:] = self._encode_cantools(values, page, clipped)
        if signals and not own:
            self._overlay(signals, clipped)
        if self.e2e is not None:
            self.e2e.protect(self._buf)
        self.sent += 1
        return bytes(self._buf)

    def _with_own(self, signals: dict) -> Callable:
        """The generated encoder that also packs ``signals`` (signals no quantity drives) in the same pass."""
        names = tuple(signals)
        encode_into = self._own_encoders.get(names)
        if encode_into is None:
            self._check_own(names)
            alive = None if self._alive is None else self._alive[0]
            encode_into = self._own_encoders[names] = compile_encoder(self.name, self._message, self.bindings,
                                                                      self._template, alive, own=names)
        return encode_into

    def _check_own(self, names: tuple[str, ...]) -> None:
        for name in names:
            if name not in self.spec.constants:
                raise EncodeError(f'message "{self.name}": signal "{name}" is not one of the signals no quantity '
                                  f"drives ({sorted(self.spec.constants)})")

    def _overlay(self, signals: dict, clipped: list | None) -> None:
        """Write ``signals`` (constant signals of this message) over their constants in the buffer."""
        names = tuple(signals)
        overlay = self._overlays.get(names)
        if overlay is None:
            self._check_own(names)
            overlay = self._overlays[names] = compile_overlay(self.name, self._message, names)
        try:
            overlay(self._buf, signals, clipped)
        except TypeError:
            raise EncodeError(f'message "{self.name}": a signal value is not a number: {signals}') from None

    def _fill(self, signals: dict, values: dict, present: set | None) -> None:
        try:
            for q, s, gain, offset in self._reals:
                if present is None or s in present:
                    signals[s] = (values[q] - offset) / gain
            for q, s, to_ecu, _ in self._enums:
                if present is None or s in present:
                    signals[s] = to_ecu[values[q]]
            for q, s, modulo in self._counts:
                if present is None or s in present:
                    signals[s] = int(values[q]) % modulo
        except KeyError as exc:
            raise EncodeError(self._missing(values, exc.args[0])) from None
        except TypeError:
            raise EncodeError(self._not_a_number(values)) from None

    def _not_a_number(self, values: dict) -> str:
        return f'message "{self.name}": a quantity is not a number: { {q: values.get(q) for q in self.quantities} }'

    def _missing(self, values: dict, key) -> str:
        for q, s, to_ecu, _ in self._enums:
            if q in values and values[q] == key and key not in to_ecu:
                return (f'message "{self.name}": {q} = {key!r} has no value in signal "{s}" (the mapping\'s value '
                        f"map gives {sorted(to_ecu)})")
        return f'message "{self.name}": quantity {key!r} is missing; the message carries {list(self.quantities)}'

    def _encode_cantools(self, values: dict, page: int | None, clipped: list | None) -> bytes:
        if self.spec.multiplexer is not None:
            if page not in self._page_signals:
                raise EncodeError(f'message "{self.name}" is multiplexed: give page, one of {list(self.pages)}')
            present = self._page_signals[page]
            signals = {s: v for s, v in self._template.items() if s in present}
            signals[self.spec.multiplexer] = page
        else:
            present, signals = None, dict(self._template)
        self._fill(signals, values, present)
        if self._alive is not None and (present is None or self._alive[0] in present):
            signals[self._alive[0]] = self.alive
        for name, value in signals.items():
            sig = self._signals[name]
            lo = -math.inf if sig.minimum is None else sig.minimum
            hi = math.inf if sig.maximum is None else sig.maximum
            if not lo <= value <= hi:
                if clipped is None:
                    raise EncodeError(f'signal "{name}" of message "{self.name}": value {value!r} is outside its '
                                      f"range [{lo:g}, {hi:g}]")
                signals[name] = min(max(value, lo), hi)
                clipped.append(name)
        try:
            return bytes(self._message.encode(signals, scaling=True, padding=False, strict=True))
        except Exception as exc:  # cantools' EncodeError, KeyError
            raise EncodeError(f'message "{self.name}": {exc}') from exc


class FrameDecoder(_Binding):
    """Payload -> E2E status and quantities of one message (one per receiving node)."""

    def __init__(self, spec, message: Message, bindings):
        super().__init__(spec, message, bindings)
        #: the E2E receiver (None when unprotected); hand it to a MessageMonitor to share the counts
        self.e2e = E2EReceiver(spec.e2e, self.length) if spec.e2e is not None else None
        self.unmapped: Counter = Counter()  #: (quantity, ECU value) decoded without a bench name
        self.unknown_pages: Counter = Counter()  #: multiplexer values decoded that no page has
        if spec.multiplexer is not None and self._generated:
            self._decode = compile_page_decoder(self.name, message, bindings, self.unmapped, spec.multiplexer,
                                                self.unknown_pages)
        else:
            self._decode = compile_decoder(self.name, message, bindings, self.unmapped) if self._generated else None
        #: payload -> (quantities, None or why one is outside its range): the node's hot path
        self._checked = None
        if spec.multiplexer is None and self._generated:
            self._checked = compile_decoder(self.name, message, bindings, self.unmapped, limits=self.limits,
                                            problem=self.out_of_range)

    def check(self, data: bytes) -> E2ECheckStatus:
        """The frame's E2E status (OK for an unprotected message); counts are updated."""
        return E2ECheckStatus.OK if self.e2e is None else self.e2e.check(data)

    def no_new_data(self) -> E2ECheckStatus:
        """A receive cycle passed without this frame (counted for protected messages)."""
        return E2ECheckStatus.NONEWDATA if self.e2e is None else self.e2e.no_new_data()

    def decode(self, data: bytes) -> Reception:
        """Check and convert one payload; values is None when E2E rejected the frame."""
        if len(data) != self.length:
            raise DecodeError(f'message "{self.name}": {len(data)} bytes, expected {self.length}')
        status = self.check(data)
        if not status.accepted:
            return Reception(None, status)
        return Reception(self.values(data), status)

    def out_of_range(self, values: dict) -> str | None:
        """The first decoded quantity outside what its signal's declared range carries, as a
        message naming the signal; None when every one is within (enumerated quantities decode to
        a bench code or UNMAPPED, which the receiver judges)."""
        for q, value in values.items():
            limits = self.limits.get(q)
            if limits is None:
                continue
            lo, hi = limits
            if not lo <= value <= hi:  # False for NaN
                b = next(b for b in self.bindings if b.quantity.name == q)
                return (f'{self.name}.{b.signal} ({q}) must be within [{lo:g}, {hi:g}] '
                        f'{b.quantity.unit if b.quantity.kind == "real" else ""}'.rstrip() + f", got {value!r}")
        return None

    def checked(self, data: bytes) -> tuple[dict, str | None]:
        """The quantities a payload of the right length carries and :meth:`out_of_range`'s verdict on
        them, in one pass (no E2E check; the caller checked the length).

        Raises:
            DecodeError: the payload cannot be decoded (cantools' path).
        """
        if self._checked is not None:
            return self._checked(data)
        values = self.values(data)
        return values, self.out_of_range(values)

    def values(self, data: bytes) -> dict:
        """The quantities a payload carries, without an E2E check (for logs and offline reads)."""
        if len(data) != self.length:
            raise DecodeError(f'message "{self.name}": {len(data)} bytes, expected {self.length}')
        if self._decode is not None:
            return self._decode(data)
        try:
            signals = self._message.decode(data, decode_choices=False, scaling=True)
        except Exception as exc:
            raise DecodeError(f'message "{self.name}": {exc}') from exc
        out = {}
        for q, s, gain, offset in self._reals:
            if s in signals:
                out[q] = gain * signals[s] + offset
        for q, s, _, to_bench in self._enums:
            if s in signals:
                code = to_bench.get(signals[s], UNMAPPED)
                if code == UNMAPPED:
                    self.unmapped[(q, signals[s])] += 1
                out[q] = code
        for q, s, _ in self._counts:
            if s in signals:
                out[q] = int(signals[s])
        return out


def _si_range(signal: Signal, gain: float, offset: float) -> tuple[float, float]:
    """The SI range of a signal's declared range under SI = gain * value + offset, with the slack of
    the float arithmetic that decodes a raw value at a bound."""
    lo = -math.inf if signal.minimum is None else signal.minimum
    hi = math.inf if signal.maximum is None else signal.maximum
    a, b = sorted((gain * lo + offset, gain * hi + offset))
    slack = 1e-9 * max(abs(a) if math.isfinite(a) else 0.0, abs(b) if math.isfinite(b) else 0.0,
                       abs(gain * signal.scale))
    return a - slack, b + slack


def _zero(signal: Signal) -> float:
    """The value an E2E header signal is packed with before the protection overwrites its bits."""
    lo = -math.inf if signal.minimum is None else signal.minimum
    hi = math.inf if signal.maximum is None else signal.maximum
    return 0 if lo <= 0 <= hi else lo
