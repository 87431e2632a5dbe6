"""Command integrity: the CRC-32 of the wire format against burst errors (fuzzed, counted).

Three complementary checks of JOINT_COMMAND frames (12 joints, 59 bytes):

- ``test_burst_corrupted_commands_are_never_accepted_batched`` — 1.2·10⁶ frames, each with one error
  burst of 1–4 bytes (random non-zero pattern) anywhere in type, seq, payload or CRC; the CRC-32 of
  every corrupted frame is computed batched with numpy (the table-driven algorithm of
  :func:`~wlocomotion.runtime.io.protocol.crc32_reference`, vectorised over frames) and compared with
  the CRC it carries: 0 accepted. The same corruptions under the former CRC-16/CCITT-FALSE are
  accepted about 15 times (≈ 2⁻¹⁶ per burst longer than 16 bits), which shows the count has power.
  Bursts touching the length byte are left to the decoder test (a changed length makes the receiver
  check another span of bytes, which is not a per-frame CRC comparison).
- ``test_burst_corrupted_commands_through_the_real_decoder`` — 10⁵ frames with a burst anywhere
  (start bytes and length byte included), each followed by a valid HEARTBEAT, through the real
  :class:`~wlocomotion.runtime.io.framing.FrameDecoder`: exactly the heartbeats come out.
- ``test_crc32_detects_every_short_burst_and_four_bit_error`` — exhaustive, by the linearity of the
  CRC (a corrupted frame passes iff the CRC of its error pattern, without init/final xor, equals the
  error in the CRC field): every burst of 1–2 bytes at every offset, and every pattern of ≤ 4 flipped
  bits in the 12-joint command frame (no two bit pairs share a syndrome, no single bit's syndrome is
  a pair's), i.e. Hamming distance ≥ 5.
"""

import binascii
import zlib

import numpy as np

from wlocomotion.runtime import DriveMode, FrameDecoder, Heartbeat, JointCommand
from wlocomotion.runtime.io.protocol import CRC32_TABLE, CRC_SIZE, HEADER_SIZE

N_JOINTS = 12
FRAME_LEN = HEADER_SIZE + 2 + 4 * N_JOINTS + CRC_SIZE  # 59
LENGTH_BYTE = 4
_T32 = np.array(CRC32_TABLE, dtype=np.uint32)


def _crc16_table() -> np.ndarray:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return np.array(table, dtype=np.uint32)


_T16 = _crc16_table()


def _batched_crc32(body: np.ndarray) -> np.ndarray:
    """``(M, L)`` uint8 → ``(M,)`` CRC-32 (zlib's), one table step per byte column for all rows at once."""
    crc = np.full(body.shape[0], 0xFFFFFFFF, dtype=np.uint32)
    for j in range(body.shape[1]):
        crc = _T32[(crc ^ body[:, j]) & 0xFF] ^ (crc >> 8)
    return crc ^ np.uint32(0xFFFFFFFF)


def _batched_crc16(body: np.ndarray) -> np.ndarray:
    """``(M, L)`` uint8 → ``(M,)`` CRC-16/CCITT-FALSE (the former check), batched likewise."""
    crc = np.full(body.shape[0], 0xFFFF, dtype=np.uint32)
    for j in range(body.shape[1]):
        crc = ((crc << 8) & 0xFFFF) ^ _T16[((crc >> 8) ^ body[:, j]) & 0xFF]
    return crc


def _commands(rng, count: int) -> list[bytes]:
    return [
        JointCommand(
            DriveMode(int(rng.integers(0, 3))), rng.uniform(-2.5, 2.5, N_JOINTS), seq=int(rng.integers(0, 256))
        ).encode()
        for _ in range(count)
    ]


def _bursts(rng, m: int, lo: int, hi: int) -> tuple[np.ndarray, np.ndarray]:
    """Burst start (in [lo, hi − len]) and ``(m, 4)`` error bytes: 1–4 bytes long, first and last non-zero."""
    length = rng.integers(1, 5, m)
    start = lo + (rng.random(m) * (hi - lo - length + 1)).astype(np.int64)
    err = rng.integers(0, 256, (m, 4)).astype(np.uint8)
    err[:, 0] = rng.integers(1, 256, m)
    last = rng.integers(1, 256, m).astype(np.uint8)
    err[np.arange(m), length - 1] = last
    err[np.arange(4)[None, :] >= length[:, None]] = 0
    return start, err


def test_burst_corrupted_commands_are_never_accepted_batched():
    rng = np.random.default_rng(20)
    frames = np.frombuffer(b"".join(_commands(rng, 256)), dtype=np.uint8).reshape(256, FRAME_LEN)
    m = 1_200_000
    which = rng.integers(0, len(frames), m)
    data = frames[which].copy()
    # bursts in bytes 5..58 (payload and CRC) or 2..3 (type, seq: bursts of 1-2 bytes ending before the length)
    start, err = _bursts(rng, m, HEADER_SIZE, FRAME_LEN)
    head = rng.random(m) < 0.04
    start[head] = 2 + rng.integers(0, 2, head.sum())
    err[head, 2:] = 0
    err[head & (start == 3), 1] = 0
    err[head, 0] = np.where(err[head, 0] == 0, 1, err[head, 0])
    rows = np.arange(m)
    for k in range(4):
        pos = np.minimum(start + k, FRAME_LEN - 1)
        data[rows, pos] ^= np.where(start + k < FRAME_LEN, err[:, k], 0)
    changed = (data != frames[which]).any(axis=1)
    assert changed.all() and (data[:, LENGTH_BYTE] == frames[which][:, LENGTH_BYTE]).all()
    assert np.bincount((err != 0).sum(axis=1), minlength=5)[1:].min() > 100_000  # every burst length is well sampled
    # sanity of the batched CRC: the intact frames carry exactly what it computes (and what zlib computes)
    carried = frames[:, -4:].copy().view("<u4")[:, 0]
    np.testing.assert_array_equal(_batched_crc32(frames[:, 2:-4]), carried)
    assert int(carried[0]) == zlib.crc32(frames[0, 2:-4].tobytes())
    accepted = _batched_crc32(data[:, 2:-4]) == data[:, -4:].copy().view("<u4")[:, 0]
    print(f"CRC-32: {int(accepted.sum())} of {m} burst-corrupted JOINT_COMMAND frames accepted")
    assert int(accepted.sum()) == 0
    # the former CRC-16 on the same bodies (its 2-byte field = the first two CRC bytes' corruption pattern)
    body16 = data[:, 2:-4]
    crc16_ok = _batched_crc16(frames[:, 2:-4])
    assert int(crc16_ok[0]) == binascii.crc_hqx(frames[0, 2:-4].tobytes(), 0xFFFF)
    err16 = (data[:, -4:-2].astype(np.uint32) ^ frames[which][:, -4:-2]) @ np.array([1, 256], dtype=np.uint32)
    changed16 = (err16 != 0) | (body16 != frames[which][:, 2:-4]).any(axis=1)  # bursts only in CRC bytes 3-4: none
    accepted16 = changed16 & (_batched_crc16(body16) == (crc16_ok[which] ^ err16))
    print(f"CRC-16 (former): {int(accepted16.sum())} of the same corruptions accepted")
    assert 3 <= int(accepted16.sum()) <= 60  # ≈ 15 expected: the test finds acceptances where there are some


def test_burst_corrupted_commands_through_the_real_decoder():
    rng = np.random.default_rng(5)
    frames = _commands(rng, 64)
    n = 100_000
    start, err = _bursts(rng, n, 0, FRAME_LEN)
    which = rng.integers(0, len(frames), n)
    sentinels = [Heartbeat(k, DriveMode.HOLD, seq=k & 0xFF) for k in range(n)]
    dec, out = FrameDecoder(), []
    chunk = bytearray()
    for k in range(n):
        frame = bytearray(frames[which[k]])
        for j in range(4):
            if start[k] + j < FRAME_LEN:
                frame[start[k] + j] ^= int(err[k, j])
        assert frame != frames[which[k]]
        chunk += frame
        chunk += sentinels[k].encode()
        if len(chunk) > 60_000 or k == n - 1:
            out += dec.feed(bytes(chunk))
            chunk.clear()
    out += dec.feed(bytes(300))  # flush a candidate still waiting for the bytes its length claims
    print(f"decoder: {len(out)} messages from {n} corrupted commands + {n} heartbeats; {dec.stats.as_dict()}")
    assert out == sentinels  # not one corrupted command accepted, every heartbeat after it recovered
    assert dec.stats.crc_error_count + dec.stats.bad_length_count + dec.stats.unknown_type_count > 0.9 * n


def _syndromes(length: int) -> np.ndarray:
    """``(8 · length,)`` syndromes of single-bit errors in a frame body of ``length`` bytes + its CRC-32:
    the CRC's linear part of the flipped body bit, xor the CRC bit it would have to match (0 for body bits)."""
    zero = zlib.crc32(bytes(length))
    out = []
    for i in range(length):
        for b in range(8):
            e = bytearray(length)
            e[i] = 1 << b
            out.append(zlib.crc32(bytes(e)) ^ zero)
    out += [1 << k for k in range(32)]  # a flipped bit of the carried CRC (little-endian, LSB first)
    return np.array(out, dtype=np.uint32)


def test_crc32_detects_every_short_burst_and_four_bit_error():
    body = FRAME_LEN - 2 - CRC_SIZE  # type, seq, length, payload: the CRC-protected bytes
    syn = _syndromes(body)
    n_bits = syn.size
    assert n_bits == 8 * (FRAME_LEN - 2)
    # byte-error syndromes: table[pos, v] = xor of the bit syndromes of value v at byte pos
    bits = syn.reshape(-1, 8)
    values = np.arange(256)
    table = np.zeros((bits.shape[0], 256), dtype=np.uint32)
    for b in range(8):
        table ^= np.where((values >> b) & 1, bits[:, b][:, None], 0).astype(np.uint32)
    assert (table[:, 1:] != 0).all()  # every 1-byte burst
    two = table[:-1, 1:, None] ^ table[1:, None, :]  # bursts of 2 bytes: (pos, first ≠ 0, second)
    assert (two != 0).all(), "a 2-byte burst passes the CRC"
    assert two.size == (bits.shape[0] - 1) * 255 * 256
    # ≤ 4 flipped bits: singles distinct and non-zero, no two pairs with one syndrome, no single = a pair
    assert np.unique(syn).size == n_bits and (syn != 0).all()
    i, j = np.triu_indices(n_bits, 1)
    pairs = syn[i] ^ syn[j]
    assert np.unique(pairs).size == pairs.size, "two 2-bit errors share a syndrome: a 4-bit error passes"
    assert not np.isin(syn, pairs).any(), "a 3-bit error passes"
