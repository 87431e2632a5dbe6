"""Wire format: CRC, frame layout, message round trips and validation, the streaming decoder (fuzzed)."""

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wlocomotion.runtime import (
    MAX_FRAME_SIZE,
    MAX_JOINTS,
    DriveMode,
    Fault,
    FaultCode,
    FrameDecoder,
    Heartbeat,
    ImuSample,
    JointCommand,
    JointState,
    Message,
    MessageType,
    decode_frame,
    elapsed_us,
    encode_frame,
)
from wlocomotion.runtime.io.protocol import (
    CRC32_TABLE,
    START_BYTES,
    crc32,
    crc32_reference,
)

EXAMPLES = [
    JointCommand(DriveMode.RUN, [0.1, -0.25, 1.5] * 4, seq=3),
    JointCommand(DriveMode.LIMP, [0.0], seq=255),
    JointCommand(DriveMode.HOLD, np.linspace(-3, 3, MAX_JOINTS)),
    JointState(123456, [0, 2048, 4095, 65535], seq=17),
    JointState(0xFFFFFFFF, list(range(12)), [0.5] * 12, seq=0),
    ImuSample(42, (16384, -1, -32768), (32767, 0, -131), -521, seq=200),
    Heartbeat(7, DriveMode.RUN, seq=1),
    Heartbeat(0, DriveMode.LIMP, True),
    Fault(99, FaultCode.ENCODER_RANGE, 3, 4095, seq=9),
    Fault(5, 200, None, 0),  # unknown code travels as a plain int
]


def _fix_crc(frame: bytes) -> bytes:
    """The frame's content with the CRC it should have."""
    return frame[:-4] + struct.pack("<I", crc32(frame[2:-4]))


# --- CRC and frame layout -----------------------------------------------------------------------
def test_crc_check_value_and_table():
    assert crc32(b"123456789") == 0xCBF43926  # the catalogue check value of CRC-32 (IEEE 802.3, zlib)
    assert crc32_reference(b"123456789") == 0xCBF43926
    assert crc32(b"") == 0
    assert len(CRC32_TABLE) == 256 and CRC32_TABLE[1] == 0x77073096 and CRC32_TABLE[255] == 0x2D02EF8D
    data = np.random.default_rng(0).integers(0, 256, 2000, dtype=np.uint8).tobytes()
    for n in (1, 2, 7, 100, 2000):
        assert crc32(data[:n]) == crc32_reference(data[:n])


def test_frame_layout_byte_by_byte():
    frame = Heartbeat(0x01020304, DriveMode.HOLD, True, seq=7).encode()
    body = bytes([0x04, 7, 6, 0x04, 0x03, 0x02, 0x01, 1, 1])  # type, seq, len, u32 LE, mode, status
    crc = crc32_reference(body)
    assert frame == b"\xaa\x55" + body + bytes([crc & 0xFF, (crc >> 8) & 0xFF, (crc >> 16) & 0xFF, crc >> 24])
    cmd = JointCommand(DriveMode.RUN, [1.0, -2.0], seq=0).encode()
    assert cmd[2:5] == bytes([0x01, 0, 10]) and cmd[5:7] == bytes([2, 2])
    assert struct.unpack("<2f", cmd[7:15]) == (1.0, -2.0)
    state = JointState(1, [0x1234], [0.5]).encode()
    assert state[4] == 12 and state[9] == 0x01 and state[10] == 1 and state[11:13] == b"\x34\x12"
    assert len(ImuSample(0, (0, 0, 0), (0, 0, 0), 0).encode()) == 5 + 18 + 4


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip_every_type(msg):
    frame = msg.encode()
    assert frame[:2] == START_BYTES and frame[2] == msg.TYPE and frame[3] == msg.seq
    back = Message.decode(frame)
    assert back == msg and type(back) is type(msg)
    assert type(msg).decode(frame) == msg
    assert decode_frame(frame).encode() == frame


def test_every_message_type_has_an_example():
    assert {m.TYPE for m in EXAMPLES} == set(MessageType)


def test_floats_are_stored_as_float32():
    msg = JointCommand(DriveMode.RUN, [0.1])
    assert msg.targets[0] == float(np.float32(0.1)) != 0.1
    assert Message.decode(msg.encode()) == msg


def test_fault_codes_and_joint():
    assert Fault(0, 5).code is FaultCode.COMMAND_TIMEOUT
    assert Fault(0, 200).code == 200 and not isinstance(Fault(0, 200).code, FaultCode)
    assert Message.decode(Fault(0, 1, None).encode()).joint is None
    assert Fault(0, 1, 0).encode()[10] == 0 and Fault(0, 1, None).encode()[10] == 0xFF


# --- validation ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: JointCommand(DriveMode.RUN, [0.0, math.nan]), r"targets\[1\]=nan"),
        (lambda: JointCommand(DriveMode.RUN, [math.inf]), r"targets\[0\]=inf"),
        (lambda: JointCommand(DriveMode.RUN, [1e39]), r"targets\[0\]=1e\+39"),  # overflows float32
        (lambda: JointCommand(DriveMode.RUN, []), "1 to 32"),
        (lambda: JointCommand(DriveMode.RUN, [0.0] * (MAX_JOINTS + 1)), "1 to 32"),
        (lambda: JointCommand(7, [0.0]), "mode=7 is not a DriveMode"),
        (lambda: JointCommand(DriveMode.RUN, [0.0], seq=256), "seq=256"),
        (lambda: JointCommand(DriveMode.RUN, [0.0], seq=-1), "seq=-1"),
        (lambda: JointState(0, [70000]), r"adc\[0\]=70000"),
        (lambda: JointState(0, [1, 2], [0.0]), "angles has 1 values, expected 2"),
        (lambda: JointState(2**32, [1]), "timestamp_us=4294967296"),
        (lambda: ImuSample(0, (0, 0, 40000), (0, 0, 0), 0), r"accel\[2\]=40000"),
        (lambda: ImuSample(0, (0, 0), (0, 0, 0), 0), "accel has 2 values"),
        (lambda: Fault(0, 300), "code=300"),
        (lambda: Fault(0, 1, 255), "reserved"),
        (lambda: Fault(0, 1, None, 70000), "detail=70000"),
        (lambda: encode_frame(1, 0, bytes(256)), "payload is 256 bytes"),
        (lambda: encode_frame(1, 300, b""), "seq=300"),
    ],
)
def test_invalid_values_raise_value_error_naming_them(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_wrong_types_raise_type_error():
    with pytest.raises(TypeError, match="seq=1.5"):
        Heartbeat(0, DriveMode.LIMP, seq=1.5)
    with pytest.raises(TypeError, match=r"adc\[0\]=1.0"):
        JointState(0, [1.0])
    with pytest.raises(TypeError, match="fault_active"):
        Heartbeat(0, DriveMode.LIMP, fault_active=1)


@pytest.mark.parametrize(
    ("frame", "match"),
    [
        (Heartbeat(0, DriveMode.LIMP).encode()[:-1], "length field says 6"),
        (b"\x55\xaa" + Heartbeat(0, DriveMode.LIMP).encode()[2:], "starts with 55aa"),
        (Heartbeat(0, DriveMode.LIMP).encode()[:-1] + b"\x00", "CRC mismatch"),
        (encode_frame(0x7E, 0, b""), "unknown message type 0x7e"),
        (encode_frame(MessageType.IMU_SAMPLE, 0, bytes(17)), "length 17 is invalid for IMU_SAMPLE"),
        (encode_frame(MessageType.JOINT_COMMAND, 0, struct.pack("<BBf", 2, 1, math.nan)), r"targets\[0\]=nan"),
        (encode_frame(MessageType.JOINT_COMMAND, 0, struct.pack("<BB2f", 2, 1, 0, 0)), "says N=1"),
        (encode_frame(MessageType.HEARTBEAT, 0, struct.pack("<IBB", 0, 9, 0)), "mode=9"),
        (encode_frame(MessageType.HEARTBEAT, 0, struct.pack("<IBB", 0, 0, 2)), "reserved bits"),
        (b"\xaa\x55", "shortest is 9"),
    ],
)
def test_decode_frame_rejects(frame, match):
    with pytest.raises(ValueError, match=match):
        decode_frame(frame)


def test_decode_as_wrong_subclass():
    with pytest.raises(ValueError, match="holds a Heartbeat, not a Fault"):
        Fault.decode(Heartbeat(0, DriveMode.LIMP).encode())


def test_elapsed_us_wraps():
    assert elapsed_us(100, 40) == 60
    assert elapsed_us(5, 0xFFFFFFFF - 4) == 10


# --- streaming decoder --------------------------------------------------------------------------
def test_decoder_byte_by_byte_and_any_chunking():
    stream = b"".join(m.encode() for m in EXAMPLES)
    dec = FrameDecoder()
    out = [m for b in stream for m in dec.feed(bytes([b]))]
    assert out == EXAMPLES and dec.pending_byte_count == 0
    assert dec.stats.dropped_byte_count == 0 and dec.stats.error_count == 0


def test_decoder_recovers_frame_inside_truncated_frame():
    good = JointState(1, [100, 200, 300], [0.1, 0.2, 0.3], seq=1)
    truncated = JointCommand(DriveMode.RUN, [0.0] * 12, seq=0).encode()[:20]
    after = Heartbeat(2, DriveMode.RUN, seq=2)
    dec = FrameDecoder()
    # the truncated candidate claims 59 bytes: the decoder waits for them before it can reject it...
    assert dec.feed(truncated + good.encode()) == []
    # ...then skips one byte at a time and finds the good frame that started inside it
    assert dec.feed(after.encode()) == [good, after]
    assert dec.stats.crc_error_count == 1 and dec.stats.dropped_byte_count == len(truncated)
    assert dec.stats.missing_frame_count == 0


def test_decoder_counts_each_error_kind():
    dec = FrameDecoder()
    ok = Heartbeat(1, DriveMode.RUN, seq=0)
    bad_crc = bytearray(Heartbeat(2, DriveMode.RUN, seq=1).encode())
    bad_crc[6] ^= 0x10
    unknown = encode_frame(0x42, 2, b"abc")
    bad_len = encode_frame(MessageType.IMU_SAMPLE, 3, bytes(4))
    bad_payload = encode_frame(MessageType.JOINT_COMMAND, 4, struct.pack("<BBf", 2, 1, math.nan))
    last = Heartbeat(3, DriveMode.RUN, seq=5)
    out = dec.feed(b"\x00\x01" + ok.encode() + bytes(bad_crc) + unknown + bad_len + bad_payload + last.encode())
    s = dec.stats
    assert out == [ok, last]
    assert (s.crc_error_count, s.unknown_type_count, s.bad_length_count, s.bad_payload_count) == (1, 1, 1, 1)
    assert s.frame_count == 3 and s.message_count == 2
    # the bad-CRC frame (seq 1) and the frames without valid CRC are lost; seq 4 (bad payload) was received
    assert (s.sequence_gap_count, s.missing_frame_count) == (1, 3)
    assert s.frame_byte_count + s.dropped_byte_count + dec.pending_byte_count == s.byte_count


def test_sequence_gaps():
    dec = FrameDecoder()
    seqs = [250, 251, 252, 255, 0, 1, 1, 2]  # 3 lost, wrap, a repeat (counts as 255 lost)
    out = dec.feed(b"".join(Heartbeat(0, DriveMode.HOLD, seq=s).encode() for s in seqs))
    assert [m.seq for m in out] == seqs
    assert dec.stats.sequence_gap_count == 2 and dec.stats.missing_frame_count == 2 + 255
    dec.reset()
    assert dec.stats.sequence_gap_count == 0 and dec.feed(Heartbeat(0, DriveMode.HOLD, seq=9).encode())
    assert dec.stats.sequence_gap_count == 0


# hypothesis strategies
_f32 = st.floats(-10.0, 10.0, allow_nan=False, width=32)
_u32 = st.integers(0, 2**32 - 1)
_i16 = st.integers(-32768, 32767)
_seq = st.integers(0, 255)
_n = st.integers(1, MAX_JOINTS)
messages = st.one_of(
    st.builds(JointCommand, st.sampled_from(DriveMode), st.lists(_f32, min_size=1, max_size=MAX_JOINTS), seq=_seq),
    _n.flatmap(
        lambda n: st.builds(
            JointState,
            _u32,
            st.lists(st.integers(0, 65535), min_size=n, max_size=n),
            st.none() | st.lists(_f32, min_size=n, max_size=n),
            seq=_seq,
        )
    ),
    st.builds(ImuSample, _u32, st.tuples(_i16, _i16, _i16), st.tuples(_i16, _i16, _i16), _i16, seq=_seq),
    st.builds(Heartbeat, _u32, st.sampled_from(DriveMode), st.booleans(), seq=_seq),
    st.builds(Fault, _u32, st.integers(0, 255), st.none() | st.integers(0, 254), st.integers(0, 65535), seq=_seq),
)
_no_start = st.binary(max_size=40).map(lambda b: b.replace(b"\xaa", b"\x00"))  # garbage that cannot start a frame


def _feed_in_chunks(dec: FrameDecoder, stream: bytes, cuts: list[int]) -> list[Message]:
    out, prev = [], 0
    for cut in sorted({c % (len(stream) + 1) for c in cuts}) + [len(stream)]:
        out += dec.feed(stream[prev:cut])
        prev = cut
    return out


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=600), st.lists(st.integers(0, 10**6), max_size=8))
def test_fuzz_random_bytes_never_raise(data, cuts):
    dec = FrameDecoder()
    out = _feed_in_chunks(dec, data, cuts)  # must not raise
    s = dec.stats
    assert s.frame_byte_count + s.dropped_byte_count + dec.pending_byte_count == s.byte_count == len(data)
    assert dec.pending_byte_count < MAX_FRAME_SIZE
    for msg in out:  # anything delivered is a genuine CRC-valid frame of the input
        assert msg.encode() in data


@settings(max_examples=120, deadline=None)
@given(
    st.lists(st.tuples(_no_start, messages), min_size=1, max_size=12),
    _no_start,
    st.lists(st.integers(0, 10**6), max_size=10),
)
def test_fuzz_frames_between_garbage_all_recovered(pairs, tail, cuts):
    stream = b"".join(g + m.encode() for g, m in pairs) + tail
    dec = FrameDecoder()
    out = _feed_in_chunks(dec, stream, cuts)
    assert out == [m for _, m in pairs]
    assert dec.stats.dropped_byte_count == sum(len(g) for g, _ in pairs) + len(tail) - dec.pending_byte_count
    assert dec.stats.crc_error_count == dec.stats.bad_length_count == dec.stats.unknown_type_count == 0


def _flip_bit(frame: bytes, bit: int) -> bytes:
    bit %= 8 * len(frame)
    out = bytearray(frame)
    out[bit // 8] ^= 1 << (bit % 8)
    return bytes(out)


# A junk segment is random bytes (start bytes included) or a frame with one flipped bit. Before every
# valid frame comes a guard of MAX_FRAME_SIZE bytes without 0xAA: no candidate frame that starts in the
# junk can reach the valid frame, so the valid frame is recovered whatever the junk does (sound test).
_junk = st.one_of(
    st.binary(max_size=80).map(lambda b: (b, None)),
    st.tuples(messages, st.integers(0, 10**6)).map(lambda t: (_flip_bit(t[0].encode(), t[1]), t[0])),
)
_guard = bytes(i % 0xA0 for i in range(MAX_FRAME_SIZE))  # no 0xAA inside
assert b"\xaa" not in _guard


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(_junk, messages), min_size=1, max_size=8), st.lists(st.integers(0, 10**6), max_size=10))
def test_fuzz_corrupted_frames_and_garbage(segments, cuts):
    stream = b"".join(junk + _guard + m.encode() for (junk, _), m in segments)
    dec = FrameDecoder()
    out = _feed_in_chunks(dec, stream, cuts)
    delivered = [m.encode() for m in out]
    for frame in delivered:  # never a frame with a bad CRC
        assert frame in stream
    it = iter(out)  # every valid frame, in order (other genuine CRC-valid frames in the junk may be interleaved)
    assert all(any(o == m for o in it) for _, m in segments)
    for (junk, original), _ in segments:
        if original is not None:  # a corrupted frame never comes out with its corrupted content
            content = _fix_crc(junk)
            if content not in stream:
                assert content not in delivered
    s = dec.stats
    assert s.frame_byte_count + s.dropped_byte_count + dec.pending_byte_count == s.byte_count


def test_single_bit_flips_are_all_detected():
    frames = [m.encode() for m in EXAMPLES]
    for frame in frames:
        for bit in range(8 * len(frame)):
            dec = FrameDecoder()
            out = dec.feed(_flip_bit(frame, bit))
            assert out == [], (frame.hex(), bit)
