"""Streaming frame decoder: bytes in any chunking → messages, resynchronising after garbage.

The decoder hunts for the start bytes, checks the header (known type, a payload length that type
allows) before waiting for the rest, then the CRC, then decodes the payload. Whenever a candidate
fails, it skips **one** byte and hunts again, so a valid frame that begins inside a truncated or
corrupted one is still found. A frame is consumed only when its CRC matches; nothing is ever
delivered from a frame with a bad CRC. :meth:`FrameDecoder.feed` never raises on any input bytes.

Latency after a fault: a truncated frame (bytes lost on the line) or a header whose length field was
corrupted holds back the frames that follow until as many bytes as it claims have arrived — at most
:data:`~wlocomotion.runtime.io.protocol.MAX_FRAME_SIZE` (≈ 2.6 ms at 1 Mbaud), usually one frame. The
decoder cannot do better without guessing: a frame could legitimately contain start bytes.
"""

from __future__ import annotations

import struct
from dataclasses import asdict, dataclass

from .messages import MESSAGE_CLASSES, Message
from .protocol import CRC_SIZE, HEADER_SIZE, START_BYTES, crc32

__all__ = ["DecoderStats", "FrameDecoder"]

_START0 = START_BYTES[0]


@dataclass
class DecoderStats:
    """Counters of a :class:`FrameDecoder` since it was made or :meth:`FrameDecoder.reset`.

    Every byte fed ends up in exactly one of: an accepted frame (``frame_byte_count``), the
    dropped bytes, or the decoder's pending buffer.
    """

    byte_count: int = 0
    """Bytes fed."""
    frame_count: int = 0
    """Frames with a valid CRC (including those whose payload did not decode)."""
    frame_byte_count: int = 0
    """Bytes of those frames."""
    message_count: int = 0
    """Messages delivered."""
    dropped_byte_count: int = 0
    """Bytes skipped while hunting for a frame (garbage, rejected candidates' first bytes)."""
    crc_error_count: int = 0
    """Candidates with a plausible header whose CRC did not match."""
    bad_length_count: int = 0
    """Candidates whose length field is impossible for their type."""
    unknown_type_count: int = 0
    """Candidates whose type byte is not a :class:`~wlocomotion.runtime.io.protocol.MessageType`."""
    bad_payload_count: int = 0
    """Frames with a valid CRC whose payload did not decode (e.g. NaN angle, unknown mode)."""
    sequence_gap_count: int = 0
    """Times the sequence number of a valid frame was not the previous one + 1 (mod 256)."""
    missing_frame_count: int = 0
    """Sum of those gaps: frames presumed lost (a repeated ``seq`` counts as 255 lost)."""

    @property
    def error_count(self) -> int:
        """All rejected candidates and undecodable frames."""
        return self.crc_error_count + self.bad_length_count + self.unknown_type_count + self.bad_payload_count

    def as_dict(self) -> dict[str, int]:
        """The counters as a plain dict (for logs)."""
        return asdict(self)


class FrameDecoder:
    """Turns a byte stream into :class:`~wlocomotion.runtime.io.messages.Message` objects.

    Example:
        >>> from wlocomotion.runtime import FrameDecoder, Heartbeat, DriveMode
        >>> frame = Heartbeat(1000, DriveMode.HOLD, seq=7).encode()
        >>> dec = FrameDecoder()
        >>> dec.feed(b"\\x00garbage" + frame[:4]), dec.feed(frame[4:])
        ([], [Heartbeat(seq=7, timestamp_us=1000, mode=<DriveMode.HOLD: 1>, fault_active=False)])
    """

    def __init__(self):
        self._buf = bytearray()
        self._last_seq: int | None = None
        self.stats = DecoderStats()
        """Counters (see :class:`DecoderStats`)."""

    @property
    def pending_byte_count(self) -> int:
        """Bytes buffered for a frame that has not completed yet."""
        return len(self._buf)

    def reset(self) -> None:
        """Forget buffered bytes, the last sequence number and all counters."""
        self._buf.clear()
        self._last_seq = None
        self.stats = DecoderStats()

    def feed(self, data: bytes) -> list[Message]:
        """Add received bytes; return the messages completed by them, in stream order.

        Args:
            data: Any bytes-like object, any length (a frame may span many calls).

        Returns:
            The decoded messages (possibly empty). Never raises on any input bytes.
        """
        stats, buf = self.stats, self._buf
        stats.byte_count += len(data)
        buf += data
        out: list[Message] = []
        n, i = len(buf), 0
        while i < n:
            j = buf.find(START_BYTES, i)
            if j < 0:
                # keep a trailing first start byte: its partner may be in the next chunk
                keep = n - 1 if buf[n - 1] == _START0 else n
                stats.dropped_byte_count += keep - i
                i = keep
                break
            stats.dropped_byte_count += j - i
            i = j
            if n - i < HEADER_SIZE:
                break
            msg_type, seq, length = buf[i + 2], buf[i + 3], buf[i + 4]
            cls = MESSAGE_CLASSES.get(msg_type)
            if cls is None or not cls.valid_length(length):
                if cls is None:
                    stats.unknown_type_count += 1
                else:
                    stats.bad_length_count += 1
                stats.dropped_byte_count += 1
                i += 1
                continue
            end = i + HEADER_SIZE + length + CRC_SIZE
            if end > n:
                break
            (crc,) = struct.unpack_from("<I", buf, end - CRC_SIZE)
            if crc != crc32(bytes(buf[i + 2 : end - CRC_SIZE])):
                stats.crc_error_count += 1
                stats.dropped_byte_count += 1
                i += 1
                continue
            stats.frame_count += 1
            stats.frame_byte_count += end - i
            self._track_sequence(seq)
            try:
                msg = cls.decode_payload(bytes(buf[i + HEADER_SIZE : end - CRC_SIZE]), seq=seq)
            except (ValueError, TypeError, struct.error):
                stats.bad_payload_count += 1
            else:
                stats.message_count += 1
                out.append(msg)
            i = end
        del buf[:i]
        return out

    def _track_sequence(self, seq: int) -> None:
        if self._last_seq is not None:
            gap = (seq - self._last_seq - 1) & 0xFF
            if gap:
                self.stats.sequence_gap_count += 1
                self.stats.missing_frame_count += gap
        self._last_seq = seq
