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
import numpy as np
from cantools.database.can import Message, Signal

from hil_common.binding_codegen import (UNMAPPED, _constant_words, compile_decoder, compile_encoder, compile_overlay,
                                        compile_page_decoder, compile_page_encoders, pages_supported)
from hil_common.e2e_profiles import E2ECheckStatus, E2EReceiver, E2ESender
from hil_common.errors import DecodeError, EncodeError
from hil_common.fastcodec import field_layout, supports
from hil_common.frame_kernel import (COLS, D_BIG, D_CHECK, D_CONV_GAIN, D_CONV_OFF, D_ENUM_COUNT, D_ENUM_START,
                                     D_HI, D_IDENTITY, D_KIND, D_LENGTH, D_LO, D_OFFSET, D_SCALE, D_SHIFT, D_SIGNED,
                                     KIND_COUNT, KIND_ENUM, KIND_REAL, carried, encode_frame, encode_row, header_row,
                                     layout)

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
        #: compiled encoders (hil_common.frame_kernel) by the sender's own signals; False: not compilable
        self._kernels: dict[tuple[str, ...], _EncodeKernel | bool] = {}
        #: the compiled encoder without own signals (None: the message needs the Python path)
        self._plain_kernel = self._kernel(()) if self._encode_into is not None else None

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
        if signals:
            own = tuple(signals)
            kernel = self._kernels.get(own)
            if kernel is None and self._encode_into is not None:
                kernel = self._kernel(own)
        else:
            kernel = self._plain_kernel
        if kernel:
            return self._encode_kernel(kernel, values, signals)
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

    def _encode_kernel(self, kernel: "_EncodeKernel", values: dict, signals: dict | None) -> tuple[bytes, tuple]:
        """encode_clipped through the compiled kernel (hil_common.frame_kernel): the quantities gathered
        into its array by generated code, packed and protected in one call."""
        if self._alive is not None:
            self.alive = (self.alive + 1) % self._alive[1]
        if kernel.gather is None:  # a source kernel: the rows read ``values`` (an array) where they say
            q = values
        else:
            q = kernel.q
            try:
                kernel.gather(q, values, signals, self.alive)
            except KeyError as exc:
                raise EncodeError(self._missing(values, exc.args[0])) from None
            except (TypeError, ValueError):
                raise EncodeError(self._not_a_number(values)) from None
        buf = kernel.buf
        mask = encode_frame(q, kernel.layout, buf, kernel.e2e_state)
        self.sent += 1
        if kernel.library_e2e:  # a profile the kernel leaves to the library
            data = bytearray(buf)
            self.e2e.protect(data)
            data = bytes(data)
        else:
            data = buf.tobytes()
        if mask:
            return data, tuple(name for i, name in enumerate(kernel.names) if mask >> i & 1)
        return data, ()

    def source_kernel(self, index: dict[str, int]) -> "_EncodeKernel | None":
        """A compiled encoder that reads every quantity from a sender's own value array (``index``: where
        each quantity sits in it) instead of a dict: :meth:`encode_array`. None when the message needs
        more than real quantities (enumerations, counts, an alive counter) or the Python path."""
        if self._plain_kernel is None or not self._plain_kernel or self._alive is not None or any(
                b.quantity.kind != "real" or b.quantity.name not in index for b in self.bindings):
            return None
        return _EncodeKernel.build(self.name, self._message, self.bindings, self._template, None, (), self.e2e,
                                   index)

    def encode_array(self, kernel: "_EncodeKernel", values) -> tuple[bytes, tuple[str, ...]]:
        """:meth:`encode_clipped` of the quantities in ``values`` (the array ``kernel``, a
        :meth:`source_kernel`, was made for)."""
        return self._encode_kernel(kernel, values, None)

    def prepare(self, own: tuple[str, ...]) -> None:
        """Build now the encoder that :meth:`encode_clipped` uses with the sender's own signals ``own``
        (compiled, else generated), instead of at the first frame: building costs ~0.5 ms, a whole
        sample's budget at the ECU's 0.2 ms."""
        if self._encode_into is None:
            return  # the cantools path: nothing to build
        if own not in self._kernels:
            self._kernel(own)
        if not self._kernels[own]:
            self._with_own(dict.fromkeys(own, 0))

    def _kernel(self, own: tuple[str, ...]) -> "_EncodeKernel | bool":
        """The compiled encoder of this message with the sender's own signals ``own`` (False: it needs
        the generated Python path)."""
        if own:
            self._check_own(own)
        alive = None if self._alive is None else self._alive[0]
        kernel = _EncodeKernel.build(self.name, self._message, self.bindings, self._template, alive, own, self.e2e)
        self._kernels[own] = kernel if kernel is not None else False
        return self._kernels[own]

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


class _EncodeKernel:
    """What :func:`hil_common.frame_kernel.encode_frame` needs for one message and set of own signals:
    the table of the driven signals (own signals, quantities, alive counter, in that order), the
    constant words, the E2E configuration and state, and the generated ``gather`` that fills its
    value array from the quantities (enumerations mapped, counts wrapped, as compile_encoder does)."""

    __slots__ = ("layout", "buf", "e2e_state", "library_e2e", "names", "q", "gather")

    @classmethod
    def build(cls, name: str, message: Message, bindings, constants: dict, alive: str | None, own: tuple[str, ...],
              e2e: E2ESender | None, index: dict[str, int] | None = None) -> "_EncodeKernel | None":
        fields = {s.name: field_layout(s, message.length) for s in message.signals}
        const_le, const_be = _constant_words(message, {s: v for s, v in constants.items() if s not in own})
        rows, driven, lines = [], [], ["def gather(q, v, o, alive):"]
        namespace: dict = {"int": int}
        for signal in own:
            lines.append(f"    q[{len(rows)}] = o[{signal!r}]")
            rows.append(encode_row(fields[signal]))
            driven.append(fields[signal])
        for b in bindings:
            f, i, kind, quantity = fields[b.signal], len(rows), b.quantity.kind, b.quantity.name
            if kind == "real":
                convert = not (b.conversion.offset == 0 and b.conversion.gain == 1)  # as compile_encoder
                lines.append(f"    q[{i}] = v[{quantity!r}]")
                rows.append(encode_row(f, b.conversion.offset, b.conversion.gain, convert,
                                       -1 if index is None else index[quantity]))
            elif kind == "enum":
                namespace[f"T{i}"] = dict(b.to_ecu)
                lines.append(f"    q[{i}] = T{i}[v[{quantity!r}]]")
                rows.append(encode_row(f))
            else:
                lines.append(f"    q[{i}] = int(v[{quantity!r}]) % {b.modulo}")
                rows.append(encode_row(f))
            driven.append(f)
        if alive is not None:
            lines.append(f"    q[{len(rows)}] = alive")
            rows.append(encode_row(fields[alive]))
            driven.append(fields[alive])
        if not carried(driven, message.length) or const_le >= 1 << 64 or const_be >= 1 << 64:
            return None
        kernel = cls()
        settings = None if e2e is None else e2e.settings
        kernel.layout = layout(header_row(message.length, settings, len(rows), (const_le, const_be)), rows)
        kernel.buf = np.zeros(message.length, np.uint8)
        kernel.e2e_state = e2e.state if e2e is not None else np.zeros(2, np.int64)
        kernel.library_e2e = e2e is not None and settings.profile != 1
        kernel.names = tuple(f.name for f in driven)
        kernel.q = np.zeros(len(rows))
        kernel.gather = None
        if index is None:
            exec(compile("\n".join(lines), f"<gather {name}>", "exec"), namespace)
            kernel.gather = namespace["gather"]
        return kernel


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
        #: the compiled check (hil_common.frame_kernel.check_frame), None where the message needs the
        #: Python path (multiplexed, float or wide signals, an E2E profile other than 1)
        self.kernel = _DecodeKernel.build(self) if self._checked is not None else None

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


class _DecodeKernel:
    """What :func:`hil_common.frame_kernel.check_frame` needs for one received message: its layout (the
    E2E header, one row per quantity, the enumerations' pairs), the E2E receiver's state, the output
    array, and the generated ``values_of`` that turns the array into the quantities dict the Python
    decoder returns (the same values, of the same types)."""

    __slots__ = ("layout", "e2e_state", "out", "values_of")

    @classmethod
    def build(cls, decoder: "FrameDecoder") -> "_DecodeKernel | None":
        e2e = decoder.e2e
        if e2e is not None and e2e.settings.profile != 1:
            return None
        message, length = decoder._message, decoder.length
        fields = {s.name: field_layout(s, length) for s in message.signals}
        used = [fields[b.signal] for b in decoder.bindings]
        if not carried(used, length):
            return None
        rows, pairs, items = [], [], []
        namespace: dict = {"int": int}
        first_pair = 1 + len(decoder.bindings)
        for i, b in enumerate(decoder.bindings):
            f, kind, q = fields[b.signal], b.quantity.kind, b.quantity.name
            row = [0.0] * COLS
            row[D_IDENTITY], row[D_OFFSET], row[D_SCALE] = float(f.identity), float(f.offset), float(f.scale)
            row[D_LENGTH], row[D_SHIFT], row[D_BIG], row[D_SIGNED] = (float(f.length), float(f.shift),
                                                                     float(f.big_endian), float(f.signed))
            if q in decoder.limits:
                row[D_CHECK] = 1.0
                row[D_LO], row[D_HI] = (float(x) for x in decoder.limits[q])
            if kind == "real":
                row[D_KIND], row[D_CONV_GAIN], row[D_CONV_OFF] = KIND_REAL, b.conversion.gain, b.conversion.offset
                integral = all(isinstance(x, int) for x in (b.conversion.gain, b.conversion.offset)) and (
                    f.identity or all(isinstance(x, int) for x in (f.scale, f.offset)))
                items.append(f"{q!r}: int(o[{i}])" if integral else f"{q!r}: o[{i}]")
            elif kind == "enum":
                row[D_KIND], row[D_ENUM_START], row[D_ENUM_COUNT] = KIND_ENUM, first_pair + len(pairs), len(b.to_bench)
                pairs += [[float(ecu), float(code)] + [0.0] * (COLS - 2) for ecu, code in b.to_bench.items()]
                namespace[f"C{i}"] = {float(code): code for code in b.to_bench.values()}  # the codes themselves
                items.append(f"{q!r}: C{i}[o[{i}]]")
            else:
                row[D_KIND] = KIND_COUNT
                items.append(f"{q!r}: int(o[{i}])")
            rows.append(row)
        kernel = cls()
        kernel.layout = layout(header_row(length, None if e2e is None else e2e.settings, len(rows)), rows + pairs)
        kernel.e2e_state = e2e.state if e2e is not None else np.zeros(3, np.int64)
        kernel.out = np.zeros(len(rows))
        source = "def values_of(out):\n    o = out.tolist()\n    return {" + ", ".join(items) + "}"
        exec(compile(source, f"<values of {decoder.name}>", "exec"), namespace)
        kernel.values_of = namespace["values_of"]
        return kernel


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
