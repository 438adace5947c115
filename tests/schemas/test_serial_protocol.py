"""The serial codec: round trips, garbage, bit flips, truncation and every split point."""

from __future__ import annotations

import dataclasses
import math
import random
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skyhold.schemas import serial_protocol as sp

U8 = st.integers(0, 0xFF)
U16 = st.integers(0, 0xFFFF)
U32 = st.integers(0, 0xFFFFFFFF)
I64 = st.integers(-(2**63), 2**63 - 1)
F32 = st.floats(width=32, allow_nan=False, allow_infinity=False)


def fixed(lsb: float) -> st.SearchStrategy[float]:
    """Values inside an int16 fixed-point field's range."""
    return st.floats(-32767 * lsb, 32767 * lsb, allow_nan=False)


ANGLE, RATE, TERR, DUTY = (
    fixed(x) for x in (sp.ANGLE_LSB, sp.RATE_LSB, sp.TRACK_ERR_LSB, sp.DUTY_LSB)
)
FAULTS = st.integers(0, 0xFF).map(sp.Fault)

STRATEGIES: dict[type[Any], st.SearchStrategy[Any]] = {
    sp.Telemetry: st.builds(
        sp.Telemetry,
        U32,
        st.sampled_from(sp.Mode),
        FAULTS,
        ANGLE,
        ANGLE,
        RATE,
        RATE,
        RATE,
        RATE,
        RATE,
        RATE,
        RATE,
        RATE,
        ANGLE,
        ANGLE,
        DUTY,
        DUTY,
        TERR,
        TERR,
    ),
    sp.Status: st.builds(
        sp.Status,
        U32,
        st.sampled_from(sp.Mode),
        U8,
        U16,
        U32.map(sp.Fault),
        U16,
        U32,
        U32,
        U32,
        U16,
    ),
    sp.Ack: st.builds(sp.Ack, U16, st.sampled_from(sp.CommandCode), st.sampled_from(sp.AckResult)),
    sp.ParamValue: st.builds(sp.ParamValue, U16, U16, st.sampled_from(sp.AckResult), F32, F32, F32),
    sp.Target: st.builds(sp.Target, U16, F32, F32, U16, U16, st.booleans(), U32),
    sp.Command: st.builds(
        sp.Command, U16, st.sampled_from(sp.CommandCode), st.sampled_from(sp.Mode), F32, F32
    ),
    sp.ParamGet: st.builds(sp.ParamGet, U16, U16),
    sp.ParamSet: st.builds(sp.ParamSet, U16, U16, F32),
    sp.Heartbeat: st.builds(sp.Heartbeat, U32, U8),
    sp.TimeSync: st.builds(sp.TimeSync, I64, I64),
}
ANY_MESSAGE = st.one_of(*STRATEGIES.values())
ALL_TYPES = sorted({*sp.MCU_TO_HOST, *sp.HOST_TO_MCU}, key=lambda t: int(t.MSG_ID))


def assert_same(sent: Any, got: Any) -> None:
    """Equal field by field; fixed-point fields within half a count."""
    assert type(got) is type(sent)
    for f in dataclasses.fields(sent):
        a, b = getattr(sent, f.name), getattr(got, f.name)
        if isinstance(a, float) and type(sent) is sp.Telemetry:
            lsb = {
                "psi": sp.ANGLE_LSB,
                "theta": sp.ANGLE_LSB,
                "pos_cmd_yaw": sp.ANGLE_LSB,
                "pos_cmd_pitch": sp.ANGLE_LSB,
                "motor_yaw": sp.DUTY_LSB,
                "motor_pitch": sp.DUTY_LSB,
                "track_err_yaw": sp.TRACK_ERR_LSB,
                "track_err_pitch": sp.TRACK_ERR_LSB,
            }.get(f.name, sp.RATE_LSB)
            assert abs(a - b) <= lsb / 2 + 1e-12, f.name
        elif isinstance(a, float):
            assert b == pytest.approx(a, rel=1e-6, abs=1e-30) or (math.isclose(a, b)), f.name
        else:
            assert a == b, f.name


SAMPLES: dict[type[Any], Any] = {
    sp.Telemetry: sp.Telemetry(
        123456,
        sp.Mode.TRACK,
        sp.Fault.TARGET_LOST,
        0.5,
        -0.25,
        0.01,
        -0.02,
        0.03,
        0.1,
        -0.2,
        0.3,
        0.04,
        -0.05,
        0.6,
        -0.7,
        0.25,
        -0.75,
        0.001,
        -0.002,
    ),
    sp.Status: sp.Status(99, sp.Mode.SAFE, 1, 0x0102, sp.Fault.WATCHDOG, 1000, 3, 500, 2, 250),
    sp.Ack: sp.Ack(77, sp.CommandCode.SET_RATE, sp.AckResult.OUT_OF_RANGE),
    sp.ParamValue: sp.ParamValue(5, 12, sp.AckResult.OK, 1.5, 0.0, 10.0),
    sp.Target: sp.Target(300, 1296.25, 971.75, 2592, 1944, True, 15000),
    sp.Command: sp.Command(8, sp.CommandCode.SET_POSITION, sp.Mode.MANUAL, 0.1, -0.2),
    sp.ParamGet: sp.ParamGet(9, 3),
    sp.ParamSet: sp.ParamSet(10, 3, 2.5),
    sp.Heartbeat: sp.Heartbeat(123000, 2),
    sp.TimeSync: sp.TimeSync(0, 1_765_000_000_000_000_000),
}


def sample(msg_type: type[Any]) -> Any:
    """A fixed example of a message type."""
    return SAMPLES[msg_type]


@settings(max_examples=300, deadline=None)
@given(ANY_MESSAGE, U8)
def test_every_message_round_trips(msg: Any, seq: int) -> None:
    frames = sp.FrameDecoder().feed(sp.encode_frame(msg, seq))
    assert len(frames) == 1
    assert frames[0].seq == seq
    assert_same(msg, frames[0].message)


@pytest.mark.parametrize("msg_type", ALL_TYPES, ids=lambda t: t.__name__)
def test_frame_size_matches_encoding(msg_type: type[Any]) -> None:
    frame = sp.encode_frame(sample(msg_type), 7)
    assert len(frame) == sp.frame_size(msg_type)
    assert frame.count(0) == 1 and frame.endswith(b"\x00")


def test_crc_is_ccitt_false() -> None:
    assert sp.crc16(b"123456789") == 0x29B1


def test_telemetry_at_1khz_uses_at_most_half_the_link() -> None:
    assert sp.frame_size(sp.Telemetry) == 45
    assert sp.link_utilisation(sp.Telemetry, 1000.0, 921600) <= 0.5


def test_fixed_point_fields_saturate_instead_of_wrapping() -> None:
    msg = dataclasses.replace(sample(sp.Telemetry), rate_px=100.0, psi=-10.0)
    (frame,) = sp.FrameDecoder().feed(sp.encode_frame(msg, 0))
    assert isinstance(frame.message, sp.Telemetry)
    assert frame.message.rate_px == pytest.approx(32767 * sp.RATE_LSB)
    assert frame.message.psi == pytest.approx(-32767 * sp.ANGLE_LSB)


def test_encoder_refuses_values_that_do_not_fit() -> None:
    with pytest.raises(ValueError):
        sp.encode_frame(sp.Heartbeat(uptime_ms=-1, state=0), 0)
    with pytest.raises(ValueError):
        sp.encode_frame(dataclasses.replace(sample(sp.Telemetry), psi=math.nan), 0)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=2000))
def test_garbage_never_raises_and_is_counted(garbage: bytes) -> None:
    decoder = sp.FrameDecoder()
    frames = decoder.feed(garbage)
    assert decoder.frames_good == len(frames)
    assert decoder.frames_good + decoder.frames_bad <= garbage.count(0) + 1
    # After garbage and a delimiter, the decoder is back in sync.
    msg = sample(sp.Telemetry)
    after = decoder.feed(b"\x00" + sp.encode_frame(msg, 3))
    assert after, "no frame decoded after the delimiter"
    assert_same(msg, after[-1].message)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(ANY_MESSAGE, min_size=1, max_size=8),
    st.lists(st.integers(1, 255), min_size=1, max_size=300).map(bytes),
)
def test_garbage_between_frames_costs_only_the_garbage(msgs: list[Any], junk: bytes) -> None:
    enc = sp.FrameEncoder()
    stream = b"".join(enc.encode(m) + junk + b"\x00" for m in msgs)
    decoder = sp.FrameDecoder()
    got = decoder.feed(stream)
    assert len(got) == len(msgs)
    for m, f in zip(msgs, got, strict=True):
        assert_same(m, f.message)
    assert decoder.frames_bad == len(msgs)  # each junk run is one rejected frame


@pytest.mark.parametrize("msg_type", ALL_TYPES, ids=lambda t: t.__name__)
def test_every_single_bit_flip_is_rejected(msg_type: type[Any]) -> None:
    msg = sample(msg_type)
    frame = sp.encode_frame(msg, 42)
    follow = sp.encode_frame(sample(sp.Heartbeat), 43)
    for bit in range((len(frame) - 1) * 8):  # every bit but the delimiter's
        damaged = bytearray(frame)
        damaged[bit // 8] ^= 1 << (bit % 8)
        decoder = sp.FrameDecoder()
        got = decoder.feed(bytes(damaged) + follow)
        assert [f.seq for f in got] == [43], f"bit {bit}: accepted {got}"
        assert decoder.frames_bad >= 1


@settings(max_examples=200, deadline=None)
@given(ANY_MESSAGE, st.integers(2, 40), st.randoms(use_true_random=False))
def test_burst_errors_up_to_16_bits_are_rejected(msg: Any, width: int, rnd: random.Random) -> None:
    frame = bytearray(sp.encode_frame(msg, 1))
    raw_len = len(frame) - 1
    start = rnd.randrange(0, raw_len * 8 - min(width, 16))
    span = min(width, 16)
    for bit in range(start, start + span):
        if bit in (start, start + span - 1) or rnd.random() < 0.5:
            frame[bit // 8] ^= 1 << (bit % 8)
    if bytes(frame) == sp.encode_frame(msg, 1):
        return
    got = sp.FrameDecoder().feed(bytes(frame))
    for f in got:  # a burst may only ever re-create the original frame, never a new one
        assert_same(msg, f.message)
    assert not got


@pytest.mark.parametrize("msg_type", ALL_TYPES, ids=lambda t: t.__name__)
def test_truncated_frames_are_rejected_and_the_next_one_decodes(msg_type: type[Any]) -> None:
    frame = sp.encode_frame(sample(msg_type), 9)
    nxt = sample(sp.TimeSync)
    for cut in range(1, len(frame) - 1):
        decoder = sp.FrameDecoder()
        got = decoder.feed(frame[:cut] + b"\x00" + sp.encode_frame(nxt, 10))
        assert [f.message for f in got] == [nxt]
        assert decoder.frames_bad == 1


def test_frames_split_at_every_byte_boundary() -> None:
    enc = sp.FrameEncoder()
    msgs = [sample(t) for t in ALL_TYPES]
    stream = b"".join(enc.encode(m) for m in msgs)
    for cut in range(len(stream) + 1):
        decoder = sp.FrameDecoder()
        got = decoder.feed(stream[:cut]) + decoder.feed(stream[cut:])
        assert [f.message for f in got] == [
            sp.FrameDecoder().feed(sp.encode_frame(m, 0))[0].message for m in msgs
        ]
        assert decoder.frames_bad == 0


@settings(max_examples=50, deadline=None)
@given(st.lists(ANY_MESSAGE, min_size=1, max_size=10), st.data())
def test_any_chunking_gives_the_same_frames(msgs: list[Any], data: st.DataObject) -> None:
    enc = sp.FrameEncoder()
    stream = b"".join(enc.encode(m) for m in msgs)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=20)))
    decoder = sp.FrameDecoder()
    got = []
    for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        got += decoder.feed(stream[a:b])
    assert [f.seq for f in got] == list(range(len(msgs)))


def test_wrong_version_unknown_id_and_bad_length_are_counted() -> None:
    from cobs import cobs

    def raw_frame(body: bytes) -> bytes:
        encoded: bytes = cobs.encode(body + sp.CRC.pack(sp.crc16(body)))
        return encoded + b"\x00"

    payload = sp.encode_payload(sample(sp.Heartbeat))
    decoder = sp.FrameDecoder()
    decoder.feed(raw_frame(bytes([2, sp.MsgId.HEARTBEAT, 0]) + payload))
    decoder.feed(raw_frame(bytes([1, 0x7F, 0]) + payload))
    decoder.feed(raw_frame(bytes([1, sp.MsgId.HEARTBEAT, 0]) + payload + b"\x01"))
    decoder.feed(raw_frame(bytes([1, sp.MsgId.TELEMETRY, 0]) + bytes(37)))
    bad_mode = bytearray(sp.encode_payload(sample(sp.Telemetry)))
    bad_mode[4] = 9  # mode byte: no such mode
    assert decoder.feed(raw_frame(bytes([1, sp.MsgId.TELEMETRY, 0]) + bytes(bad_mode))) == []
    errors = decoder.errors
    assert errors[sp.DecodeError.VERSION] == 1
    assert errors[sp.DecodeError.UNKNOWN_ID] == 1
    assert errors[sp.DecodeError.LENGTH] == 2
    assert errors[sp.DecodeError.FIELD] == 1
    assert decoder.frames_good == 0


def test_a_frame_without_delimiter_overruns_and_recovers() -> None:
    decoder = sp.FrameDecoder()
    assert decoder.feed(bytes([1]) * 500) == []
    msg = sample(sp.Ack)
    got = decoder.feed(b"\x00" + sp.encode_frame(msg, 5))
    assert [f.message for f in got] == [msg]
    assert decoder.errors[sp.DecodeError.OVERRUN] == 1


def test_sequence_tracker_counts_gaps_across_wraparound() -> None:
    tracker = sp.SequenceTracker()
    for seq in [250, 251, 253, 255, 0, 4]:
        tracker.update(seq)
    assert tracker.dropped == 1 + 1 + 3
    tracker.reset()
    assert tracker.update(100) == 0
