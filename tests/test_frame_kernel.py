"""The compiled frame kernels (hil_common.frame_kernel) give what the Python paths give, bit for bit:
profile 1's header as the autosar-e2e library stamps and checks it (every data ID mode, offset and
length), the receiver's sequence logic and counts, and every bound message of every mapping packed
and unpacked as the generated code does (clipping, NaN, rounding ties, value types)."""

import math
import random

import numpy as np
import pytest
from e2e import p01

from hil_common.e2e_profiles import E2ECheckStatus, E2EReceiver, E2ESender, E2ESettings
from hil_common.frame_kernel import check_frame, encode_frame, header_row, layout
from mapping_cases import CASES, MAPPINGS

MODES = {"BOTH": p01.E2E_P01_DATAID_BOTH, "ALT": p01.E2E_P01_DATAID_ALT, "LOW": p01.E2E_P01_DATAID_LOW,
         "NIBBLE": p01.E2E_P01_DATAID_NIBBLE}
OKS = (E2ECheckStatus.OK, E2ECheckStatus.OKSOMELOST)


def _settings(rng, mode):
    frame = rng.randrange(2, 9)
    length = rng.randrange(2, frame + 1)
    offset = rng.randrange(0, length - 1)
    data_id = rng.randrange(0x1000 if mode == "NIBBLE" else 0x10000)
    return frame, E2ESettings(1, data_id, length, 8 * offset, mode)


@pytest.mark.parametrize("mode", sorted(MODES))
def test_profile_1_header_is_the_librarys(mode):
    rng = random.Random(mode)
    for _ in range(400):
        frame, s = _settings(rng, mode)
        data = bytes(rng.randrange(256) for _ in range(frame))
        sender = E2ESender(s, frame)
        sender.counter = rng.randrange(15)
        lay = layout(header_row(frame, s, 0, (int.from_bytes(data, "little"), 0)), [])
        buf = np.zeros(frame, np.uint8)
        encode_frame(np.zeros(0), lay, buf, sender.state)
        expected = bytearray(data)
        sender.state[0] -= 1  # the library's protect, with the counter the kernel stamped
        sender.protect(expected)
        assert buf.tobytes() == bytes(expected), (s, data.hex())
        assert p01.e2e_p01_check(bytearray(buf.tobytes()), s.data_id, data_id_mode=MODES[mode], length=s.length,
                                 offset=s.offset)


def _protected_frames(rng, sender, frame: int, count: int):
    """``count`` random frames protected by ``sender``: counters repeated, stepped or jumped, one in
    five with a flipped bit."""
    for _ in range(count):
        buf = bytearray(rng.randrange(256) for _ in range(frame))
        sender.counter = (sender.counter + rng.choice([0, 0, 1, 2, 5, 14])) % 15
        sender.protect(buf)
        if rng.random() < 0.2:
            buf[rng.randrange(frame)] ^= 1 << rng.randrange(8)
        yield bytes(buf)


@pytest.mark.parametrize("mode", sorted(MODES))
def test_profile_1_check_and_sequence_are_the_receivers(mode):
    rng = random.Random("check" + mode)
    for _ in range(40):
        frame, s = _settings(rng, mode)
        sender, python, compiled = E2ESender(s, frame), E2EReceiver(s, frame), E2EReceiver(s, frame)
        lay = layout(header_row(frame, s, 0), [])
        for data in _protected_frames(rng, sender, frame, 60):
            status = compiled.record(check_frame(data, lay, compiled.state, np.zeros(0)) & 7)
            assert status == python.check(data)
            assert compiled.counters == python.counters
            assert (compiled.last_counter, compiled._rejected_since_ok) == (python.last_counter,
                                                                            python._rejected_since_ok)


@pytest.mark.parametrize("mode", sorted(MODES))
def test_a_batch_of_frames_is_counted_as_the_receiver_counts_it_frame_by_frame(mode):
    """count_e2e (the run's figures over a chunk of the log) against E2EReceiver.check on each frame:
    CRC errors, repeats, losses and jumps beyond a maximum delta, in batches of any size."""
    from dataclasses import replace

    from hil_common.frame_kernel import count_e2e, e2e_layout

    rng = random.Random("batch" + mode)
    seen = set()
    for _ in range(30):
        frame, s = _settings(rng, mode)
        s = replace(s, max_delta_counter=rng.randrange(1, 15))
        sender, python, compiled = E2ESender(s, frame), E2EReceiver(s, frame), E2EReceiver(s, frame)
        frames = list(_protected_frames(rng, sender, frame, 120))
        rows = e2e_layout(compiled)
        at = 0
        while at < len(frames):
            size = rng.choice([1, 3, 17, 120])
            batch = frames[at:at + size]
            for data in batch:
                python.check(data)
            payloads = np.frombuffer(b"".join(d.ljust(8, b"\0") for d in batch), np.uint8).reshape(len(batch), 8)
            count_e2e(compiled, rows, payloads)
            assert compiled.counters == python.counters
            assert (compiled.last_counter, compiled._rejected_since_ok) == (python.last_counter,
                                                                            python._rejected_since_ok)
            at += size
        c = python.counters
        seen |= {k for k in ("crc_errors", "repeated", "lost_frames", "wrong_sequence") if getattr(c, k)}
    assert seen == {"crc_errors", "repeated", "lost_frames", "wrong_sequence"}


def _value(rng, binding, limits):
    q = binding.quantity
    if q.kind == "enum":
        return rng.choice(sorted(binding.to_ecu))
    if q.kind == "count":
        return rng.randrange(-3, 2 * binding.modulo)
    lo, hi = limits
    scale = abs(binding.conversion.gain) * 1.0
    tie = lo + (rng.randrange(0, 1000) + 0.5) * (hi - lo) / 1000
    return rng.choice([rng.uniform(lo, hi), rng.uniform(2 * lo - hi, 2 * hi - lo), lo, hi, math.nan, tie,
                       round(rng.uniform(lo, hi) / scale) * scale])


@pytest.mark.parametrize("key,name", CASES, ids=[f"{k}:{n}" for k, n in CASES])
def test_every_bound_message_packs_as_the_generated_code(key, name):
    mapping, rng = MAPPINGS[key], random.Random(name)
    python, compiled = mapping.encoder(name), mapping.encoder(name)
    spec = mapping.messages[name]
    if python._encode_into is None:
        pytest.skip("multiplexed or float: cantools' path, no kernel")
    own = tuple(spec.constants)
    for _ in range(300):
        values = {b.quantity.name: _value(rng, b, python.limits.get(b.quantity.name)) for b in python.bindings}
        signals = {s: rng.choice([0, 1, 3, -1, 1e9]) for s in own} or None
        python._kernels[tuple(signals or ())] = python._plain_kernel = False  # the generated Python path
        assert python.encode_clipped(values, None, signals) == compiled.encode_clipped(values, None, signals)
    # the kernel carries every classic frame of the suite's mappings; wider CAN FD frames keep the generated code
    assert bool(compiled._kernels[tuple(signals or ())]) == (spec.length <= 8)


@pytest.mark.parametrize("key,name", CASES, ids=[f"{k}:{n}" for k, n in CASES])
def test_every_bound_message_unpacks_as_the_generated_code(key, name):
    mapping, rng = MAPPINGS[key], random.Random("rx" + name)
    python, compiled = mapping.decoder(name), mapping.decoder(name)
    kernel = compiled.kernel
    if python._checked is None:
        assert kernel is None
        pytest.skip("multiplexed or float: cantools' path, no kernel")
    length = mapping.messages[name].length
    if kernel is None:
        assert length > 8 or (python.e2e is not None and python.e2e.settings.profile != 1)
        pytest.skip("a CAN FD frame wider than 8 bytes, or an E2E profile the library checks")
    for _ in range(500):
        data = bytes(rng.randrange(256) for _ in range(length))
        status = python.check(data)
        expected = python.checked(data) if status in OKS else None
        code = check_frame(data, kernel.layout, kernel.e2e_state, kernel.out)
        got = E2ECheckStatus.OK if compiled.e2e is None else compiled.e2e.record(code & 7)
        assert got == status
        if expected is None:
            continue
        values, problem = compiled.checked(data) if code & 24 else (kernel.values_of(kernel.out), None)
        assert (problem is None) == (expected[1] is None)
        assert list(values) == list(expected[0])
        for q, v in values.items():
            w = expected[0][q]
            assert type(v) is type(w) and (v == w or (v != v and w != w)), (q, v, w)
    assert compiled.unmapped == python.unmapped
