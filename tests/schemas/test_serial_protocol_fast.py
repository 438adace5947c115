"""The decode fast path (``FrameDecoder.feed_fast``): the same frames, checks and counts as
``feed``, with TELEMETRY as plain integers, on valid streams and on damaged ones."""

from __future__ import annotations

import math
import random
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skyhold.schemas import serial_protocol as sp
from tests.schemas.test_serial_protocol import STRATEGIES, raw_frame

HOST_MSGS = st.one_of(*(STRATEGIES[t] for t in sp.MCU_TO_HOST))


def as_messages(frames: list[Any]) -> list[tuple[int, int, Any]]:
    """(seq, rejected_before, message) of feed's or feed_fast's frames."""
    out = []
    for f in frames:
        if isinstance(f, sp.TelemetryCounts):
            out.append((f.seq, f.rejected_before, sp.telemetry_from_counts(f.counts)))
        else:
            out.append((f.seq, f.rejected_before, f.message))
    return out


def same(a: Any, b: Any) -> bool:
    """Equal, NaN equal to NaN (the "no value" fields)."""
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if isinstance(a, tuple | list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if hasattr(a, "__dataclass_fields__"):
        return type(a) is type(b) and all(
            same(getattr(a, k), getattr(b, k)) for k in a.__dataclass_fields__
        )
    return bool(a == b)


def feed_both(chunks: list[bytes], side: sp.Side = sp.Side.HOST) -> None:
    """Feed the same chunks to both paths; frames and every counter must agree."""
    slow, fast = sp.FrameDecoder(side), sp.FrameDecoder(side)
    for chunk in chunks:
        got_slow = as_messages(slow.feed(chunk))
        got_fast = as_messages(fast.feed_fast(chunk))
        assert same(got_slow, got_fast), (got_slow, got_fast)
        assert slow.errors == fast.errors
        assert slow.rejected_since_good == fast.rejected_since_good
        assert slow.frames_good == fast.frames_good and slow.bytes_in == fast.bytes_in
        assert fast.rejected_total == sum(fast.errors) == slow.frames_bad


@settings(max_examples=200, deadline=None)
@given(st.lists(HOST_MSGS, min_size=1, max_size=20), st.randoms(use_true_random=False))
def test_fast_path_matches_the_message_path_on_valid_streams(
    msgs: list[Any], rnd: random.Random
) -> None:
    stream = b"".join(sp.encode_frame(msg, i) for i, msg in enumerate(msgs))
    cuts = sorted(rnd.sample(range(len(stream) + 1), k=min(4, len(stream) + 1)))
    chunks = [stream[a:b] for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True)]
    feed_both(chunks)


@settings(max_examples=300, deadline=None)
@given(
    st.lists(HOST_MSGS, min_size=1, max_size=10),
    st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 255)), max_size=6),
    st.binary(max_size=80),
)
def test_fast_path_matches_on_damaged_streams(
    msgs: list[Any], flips: list[tuple[int, int]], junk: bytes
) -> None:
    stream = bytearray(b"".join(sp.encode_frame(msg, i) for i, msg in enumerate(msgs)))
    for pos, value in flips:
        stream[pos % len(stream)] = value
    feed_both([bytes(stream[:30]), junk, bytes(stream[30:])])


def test_fast_path_checks_telemetry_fields_and_direction() -> None:
    tel = sp.Telemetry(7, 2, 0, *([0.01] * 14))
    payload = bytearray(sp.encode_payload(tel))
    payload[4] = 5  # mode 5 is not a Mode: a field error, as in feed
    bad_mode = raw_frame(bytes([2, 0x01, 0]) + bytes(payload))
    dec = sp.FrameDecoder()
    assert dec.feed_fast(bad_mode) == []
    assert dec.errors[sp.DecodeError.FIELD] == 1 and dec.rejected_since_good == 1
    # a TELEMETRY arriving at the MCU is an unknown id there, on the fast path too
    to_mcu = sp.FrameDecoder(sp.Side.MCU)
    assert to_mcu.feed_fast(sp.encode_frame(tel, 1)) == []
    assert to_mcu.errors[sp.DecodeError.UNKNOWN_ID] == 1
    # and a good one comes as counts, carrying the rejection before it
    (frame,) = dec.feed_fast(sp.encode_frame(tel, 9))
    assert isinstance(frame, sp.TelemetryCounts)
    assert (frame.seq, frame.rejected_before, frame.counts[:3]) == (9, 1, (7, 2, 0))
    assert frame.counts[3] == round(0.01 / sp.ANGLE_LSB)


@pytest.mark.parametrize("count", [sp.NO_VALUE, -32767, 0, 1, 32767])
def test_counts_scale_exactly_like_decode_payload(count: int) -> None:
    counts = (1, 3, 0x55, *([count] * 14))
    payload = sp.TELEMETRY_COUNTS.pack(*counts)
    assert same(sp.telemetry_from_counts(counts), sp.decode_payload(0x01, payload))
