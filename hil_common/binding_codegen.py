"""Straight-line code for one bound message: quantities straight into the frame and back.

For a message the generated codec can carry (:func:`hil_common.fastcodec.supports`), the
conversion of each quantity (SI -> signal value, a bench code -> the ECU's value, a count
wrapped to its modulo) is fused with the packing of its signal, and the signals no quantity drives
(constants, start values, the E2E header's zeros) are packed once, at build time, into constant
words. The arithmetic is the unfused path's, term for term: ``(x - offset) / gain`` then the
codec's ``round((v - offset) / scale)``; ``gain * (raw * scale + offset) + offset`` back (a conversion with gain 1 and offset 0 is left out
when encoding: ``(x - 0) / 1`` is ``x``, and the packing's arithmetic is the same on either).
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Callable

from cantools.database.can import Message

from hil_common.fastcodec import (field_layout, load_statements, out_of_range, pack_statements, raw_bits,
                                  store_statement, unpack_statements)

UNMAPPED = -1


def _constant_words(message: Message, constants: dict[str, float]) -> tuple[int, int]:
    le = be = 0
    for s in message.signals:
        if s.name in constants:
            f = field_layout(s, message.length)
            if not f.minimum <= constants[s.name] <= f.maximum:
                raise ValueError(f"constant {constants[s.name]!r} of {message.name}.{s.name} is out of its range")
            if f.big_endian:
                be |= raw_bits(f, constants[s.name])
            else:
                le |= raw_bits(f, constants[s.name])
    return le, be


def compile_encoder(name: str, message: Message, bindings, constants: dict[str, float],
                    alive: str | None, own: tuple[str, ...] = ()) -> Callable:
    """``encode_into(buf, quantities, clipped, alive_value, own_values=None)`` for one message.

    Args:
        name: the message's name (for errors).
        message: the cantools message.
        bindings: its QuantityBindings.
        constants: signal -> value for every signal no quantity drives (E2E header included).
        alive: the signal of a plain alive counter, or None.
        own: signals among ``constants`` whose physical value every frame gives (``own_values``, a
            sender's own counts) instead of their constant.
    """
    fields = {s.name: field_layout(s, message.length) for s in message.signals}
    const_le, const_be = _constant_words(message, {s: v for s, v in constants.items() if s not in own})
    namespace: dict = {"_from_bytes": int.from_bytes, "round": round, "int": int}
    driven = []
    lines = ["def encode_into(buf, q, clipped, alive, o=None):", f"    le = {const_le}", f"    be = {const_be}"]
    for signal in own:
        driven.append(fields[signal])
        lines += pack_statements(fields[signal], len(driven) - 1, f"o[{signal!r}]")
    for i, b in enumerate(bindings, start=len(driven)):
        f = fields[b.signal]
        driven.append(f)
        kind = b.quantity.kind
        if kind == "real" and b.conversion.offset == 0 and b.conversion.gain == 1:
            value = f"q[{b.quantity.name!r}]"  # (x - 0) / 1 is x: the arithmetic below is the same on it
        elif kind == "real":
            value = f"(q[{b.quantity.name!r}] - {b.conversion.offset!r}) / {b.conversion.gain!r}"
        elif kind == "enum":
            namespace[f"T{i}"] = dict(b.to_ecu)
            value = f"T{i}[q[{b.quantity.name!r}]]"
        else:
            value = f"int(q[{b.quantity.name!r}]) % {b.modulo}"
        lines += pack_statements(f, i, value)
    if alive is not None:
        driven.append(fields[alive])
        lines += pack_statements(fields[alive], len(driven) - 1, "alive")
    lines.append(store_statement(tuple(fields.values()), message.length))
    namespace["_out_of_range"] = lambda index, v, clipped: out_of_range(name, driven[index], v, clipped)
    exec(compile("\n".join(lines), f"<bound encode {name}>", "exec"), namespace)
    return namespace["encode_into"]


def compile_overlay(name: str, message: Message, signals: tuple[str, ...]) -> Callable:
    """``overlay(buf, values, clipped)``: write the physical ``values`` of ``signals`` (signals no
    quantity drives) over what ``buf`` holds in their bits, the rest of the frame unchanged; a value
    outside its signal's range raises or is clipped and named (``clipped``), as the encoder does."""
    fields = [field_layout(s, message.length) for s in message.signals if s.name in signals]
    length = message.length
    namespace: dict = {"_from_bytes": int.from_bytes, "round": round}
    lines = ["def overlay(buf, values, clipped):"]
    for order in ("little", "big"):
        group = [(i, f) for i, f in enumerate(fields) if f.big_endian == (order == "big")]
        if not group:
            continue
        keep = ~sum(((1 << f.length) - 1) << f.shift for _, f in group) & ((1 << 8 * length) - 1)
        word = "be" if order == "big" else "le"
        lines.append(f"    {word} = _from_bytes(buf, {order!r}) & {keep}")
        for i, f in group:
            lines += pack_statements(f, i, f"values[{f.name!r}]")
        lines.append(f"    buf[:] = {word}.to_bytes({length}, {order!r})")
    namespace["_out_of_range"] = lambda index, v, clipped: out_of_range(name, fields[index], v, clipped)
    exec(compile("\n".join(lines), f"<overlay {name}>", "exec"), namespace)
    return namespace["overlay"]


def compile_decoder(name: str, message: Message, bindings, unmapped: Counter, *, limits: dict | None = None,
                    problem: Callable | None = None) -> Callable:
    """``decode(data) -> {quantity: value}`` for one message; enumerated values without a bench
    name decode as UNMAPPED and are counted in ``unmapped`` by (quantity, ECU value).

    With ``limits`` (quantity -> (lo, hi), what the decoder's ``out_of_range`` checks) and
    ``problem`` (values -> the reason one is outside, its ``out_of_range``), the function is
    ``decode(data) -> (quantities, None or the reason)``: the range check fused into the decoding,
    so an accepted frame costs one comparison per quantity.
    """
    fields = {s.name: field_layout(s, message.length) for s in message.signals}
    used = [fields[b.signal] for b in bindings]
    namespace: dict = {"_from_bytes": int.from_bytes, "int": int, "_unmapped": unmapped, "UNMAPPED": UNMAPPED,
                       "inf": math.inf, "_problem": problem}
    lines = ["def decode(data):"] + load_statements(used)
    items, checks = [], []
    for i, b in enumerate(bindings):
        more, physical = unpack_statements(fields[b.signal], i)
        lines += more
        q, kind = b.quantity.name, b.quantity.kind
        if kind == "real":
            lines.append(f"    v{i} = {b.conversion.gain!r} * ({physical}) + {b.conversion.offset!r}")
        elif kind == "enum":
            namespace[f"T{i}"] = dict(b.to_bench)
            lines.append(f"    p{i} = {physical}")
            lines.append(f"    v{i} = T{i}.get(p{i}, UNMAPPED)")
            lines.append(f"    if v{i} == UNMAPPED:")
            lines.append(f"        _unmapped[({q!r}, p{i})] += 1")
        else:
            lines.append(f"    v{i} = int({physical})")
        items.append(f"{q!r}: v{i}")
        if limits is not None and q in limits:
            lo, hi = limits[q]
            checks.append(f"{float(lo)!r} <= v{i} <= {float(hi)!r}")
    lines.append("    d = {" + ", ".join(items) + "}")
    if limits is None:
        lines.append("    return d")
    else:
        if checks:
            lines.append(f"    if {' and '.join(checks)}:")
            lines.append("        return d, None")
        lines.append("    return d, _problem(d)" if checks else "    return d, None")
    exec(compile("\n".join(lines), f"<bound decode {name}>", "exec"), namespace)
    return namespace["decode"]


def pages_supported(message: Message, multiplexer: str | None) -> bool:
    """True for a message with one, not nested, multiplexer and no float signal."""
    return (multiplexer is not None and not message.is_container and all(not s.is_float for s in message.signals)
            and all(s.multiplexer_signal in (None, multiplexer) for s in message.signals)
            and next(s for s in message.signals if s.name == multiplexer).multiplexer_ids is None)


def _on_page(message: Message, page: int) -> set[str]:
    return {s.name for s in message.signals if s.multiplexer_ids is None or page in s.multiplexer_ids}


def compile_page_encoders(name: str, message: Message, bindings, constants: dict[str, float], alive: str | None,
                          multiplexer: str, pages) -> dict[int, Callable]:
    """One encoder (as :func:`compile_encoder`) per page of a multiplexed message, its selector fixed."""
    out = {}
    for page in pages:
        present = _on_page(message, page)
        page_constants = {s: v for s, v in constants.items() if s in present} | {multiplexer: page}
        page_bindings = [b for b in bindings if b.signal in present]
        out[page] = compile_encoder(name, message, page_bindings, page_constants,
                                    alive if alive in present else None)
    return out


def compile_page_decoder(name: str, message: Message, bindings, unmapped: Counter, multiplexer: str,
                         unknown_pages: Counter) -> Callable:
    """``decode(data)`` of a multiplexed message: the selector picks the page's generated decoder;
    a selector value without a page yields no quantity and is counted in ``unknown_pages``."""
    selector = field_layout(next(s for s in message.signals if s.name == multiplexer), message.length)
    pages = sorted({p for s in message.signals if s.multiplexer_ids for p in s.multiplexer_ids})
    decoders = {page: compile_decoder(name, message, [b for b in bindings if b.signal in _on_page(message, page)],
                                      unmapped) for page in pages}
    order, shift, mask = ("big" if selector.big_endian else "little"), selector.shift, (1 << selector.length) - 1

    def decode(data):
        page = (int.from_bytes(data, order) >> shift) & mask
        page_decoder = decoders.get(page)
        if page_decoder is None:
            unknown_pages[page] += 1
            return {}
        return page_decoder(data)
    return decode
