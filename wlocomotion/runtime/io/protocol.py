"""UART wire format between the Jetson and the STM32 joint drivers / IMU board.

Every message travels in one frame; all multi-byte fields are little-endian:

| Offset  | Size | Field   | Content                                                                 |
|---------|------|---------|-------------------------------------------------------------------------|
| 0       | 1    | start 0 | ``0xAA``                                                                |
| 1       | 1    | start 1 | ``0x55``                                                                |
| 2       | 1    | type    | :class:`MessageType`                                                    |
| 3       | 1    | seq     | per-sender frame counter, 0–255, wraps 255 → 0                          |
| 4       | 1    | length  | payload length ``L`` in bytes (what each type allows: table below)      |
| 5       | L    | payload | per type, below                                                         |
| 5 + L   | 4    | crc     | CRC-32 (IEEE 802.3, as ``zlib.crc32``) of bytes 2 … 4 + L, uint32       |

Payloads (``u8/u16/u32`` unsigned, ``i16`` signed, ``f32`` IEEE-754 single; ``N`` joints,
1 ≤ N ≤ :data:`MAX_JOINTS`; reserved bits must be 0):

| Type (code)          | Direction       | Payload                                                             | L          |
|----------------------|-----------------|---------------------------------------------------------------------|------------|
| JOINT_COMMAND (0x01) | Jetson → driver | u8 mode (:class:`DriveMode`), u8 N, N × f32 target angle [rad]      | 2 + 4N     |
| JOINT_STATE (0x02)   | driver → Jetson | u32 time [µs], u8 flags (bit 0: angles follow), u8 N, N × u16 ADC   | 6 + 2N     |
|                      |                 | count, then if bit 0: N × f32 joint angle [rad]                     | or 6 + 6N  |
| IMU_SAMPLE (0x03)    | IMU → Jetson    | u32 time [µs], 3 × i16 accel x/y/z, 3 × i16 gyro x/y/z, i16 temp    | 18         |
|                      |                 | (raw MPU6050 register values, see :mod:`wlocomotion.runtime.sensing.imu`)   |            |
| HEARTBEAT (0x04)     | both            | u32 time [µs], u8 mode (:class:`DriveMode`), u8 status (bit 0:      | 6          |
|                      |                 | a fault is active)                                                  |            |
| FAULT (0x05)         | driver → Jetson | u32 time [µs], u8 code (:class:`FaultCode`), u8 joint (0xFF: none), | 8          |
|                      |                 | u16 detail (code-specific, e.g. the offending ADC count)            |            |

Times are the sender's free-running microsecond clock (uint32, wraps every ~71.6 min; use
:func:`elapsed_us`). Each sender numbers its frames on one link with one counter, so a receiver sees
lost frames as gaps in ``seq``. A frame is accepted only if its start bytes, type, length (checked
against the type before the payload is awaited) and CRC are right and its payload decodes.

**Integrity check: CRC-32 in both directions.** The CRC is the IEEE 802.3 CRC-32 (polynomial
0x04C11DB7, reflected, init and final xor 0xFFFFFFFF; ``b"123456789"`` → 0xCBF43926), what
``zlib.crc32`` computes and what the STM32's CRC unit computes in hardware when configured for it
(``REV_IN`` = byte, ``REV_OUT`` on, initial value 0xFFFFFFFF, output xor-ed with 0xFFFFFFFF in
firmware). One frame format serves both directions, so one encoder/decoder pair exists on each end.
What it guarantees for a frame whose length field arrived intact (a corrupted length field makes
the receiver check another span of bytes, which must then also pass the CRC):

- every error burst of up to 32 bits — every corruption confined to 4 consecutive bytes — is
  detected (a CRC of degree 32 detects all bursts up to its degree), so the residual rate for
  bursts of ≤ 4 bytes is **0**; the 16-bit CRC used before accepted about one 3-byte burst in 10⁵;
- every pattern of up to 4 flipped bits anywhere in a frame up to the longest JOINT_COMMAND
  (Hamming distance ≥ 5 for data words up to 2974 bits; the test suite checks it for the 12-joint
  command frame);
- any other corruption passes with probability ≈ 2⁻³² ≈ 2.3·10⁻¹⁰ per corrupted frame; at 100
  commands/s with *every* frame corrupted that is one accepted bad frame per ~1.4 years of running,
  and a bad frame that passes must also carry a plausible type, length and payload (modes 0–2,
  finite float32 targets) and the expected sequence number.

The table-driven :func:`crc32_reference` is the byte-by-byte form to port to firmware without a CRC
unit; :data:`CRC32_TABLE` is its table.

This module holds the frame level; :mod:`~wlocomotion.runtime.io.messages` the payload dataclasses
(``encode()`` / ``decode()``), :mod:`~wlocomotion.runtime.io.framing` the streaming
:class:`~wlocomotion.runtime.io.framing.FrameDecoder` that resynchronises after garbage.
"""

from __future__ import annotations

import struct
import zlib
from enum import IntEnum

import numpy as np

__all__ = [
    "CRC32_TABLE",
    "CRC_SIZE",
    "HEADER_SIZE",
    "MAX_FRAME_SIZE",
    "MAX_JOINTS",
    "MAX_PAYLOAD",
    "NO_JOINT",
    "START_BYTES",
    "MessageType",
    "crc32",
    "crc32_reference",
    "elapsed_us",
    "encode_frame",
]

START_BYTES = b"\xaa\x55"
"""The two bytes every frame starts with."""
HEADER_SIZE = 5
"""Start bytes + type + seq + length [bytes]."""
CRC_SIZE = 4
"""CRC-32 trailer [bytes]."""
MAX_PAYLOAD = 255
"""Longest payload one frame carries (the length field is one byte) [bytes]."""
MAX_FRAME_SIZE = HEADER_SIZE + MAX_PAYLOAD + CRC_SIZE
"""Longest frame [bytes]."""
MAX_JOINTS = 32
"""Most joints one message carries (every message type then fits in :data:`MAX_PAYLOAD`)."""
NO_JOINT = 0xFF
"""``Fault.joint`` on the wire when a fault concerns no single joint."""


# --- CRC ---------------------------------------------------------------------------------------
# Hand-written reference, not a dependency such as crcmod: on the robot the runtime may rely on torch,
# numpy and pyserial only. The fast path is the standard library's zlib.crc32 (C); the table-driven
# reference is the form to port to firmware (C) that has no CRC unit.
CRC32_POLY_REFLECTED = 0xEDB88320
"""The CRC-32 polynomial 0x04C11DB7, bit-reversed (the reflected, LSB-first form)."""


def _make_crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ CRC32_POLY_REFLECTED if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


CRC32_TABLE = _make_crc_table()
"""256-entry table of the reflected CRC-32 (``CRC32_TABLE[1] == 0x77073096``)."""


def crc32_reference(data: bytes) -> int:
    """Table-driven CRC-32, byte by byte as firmware computes it (slow in Python)::

    crc = 0xFFFFFFFF
    for each byte b:  crc = (crc >> 8) ^ CRC32_TABLE[(crc ^ b) & 0xFF]
    return crc ^ 0xFFFFFFFF
    """
    crc = 0xFFFFFFFF
    for byte in data:
        crc = (crc >> 8) ^ CRC32_TABLE[(crc ^ byte) & 0xFF]
    return crc ^ 0xFFFFFFFF


def crc32(data: bytes) -> int:
    """CRC-32 (IEEE 802.3: poly 0x04C11DB7 reflected, init 0xFFFFFFFF, final xor 0xFFFFFFFF) of ``data``;
    ``b"123456789"`` → 0xCBF43926. The standard library's C implementation (``zlib.crc32``);
    :func:`crc32_reference` is the table-driven equivalent."""
    return zlib.crc32(data) & 0xFFFFFFFF


class MessageType(IntEnum):
    """The ``type`` byte of a frame."""

    JOINT_COMMAND = 0x01
    JOINT_STATE = 0x02
    IMU_SAMPLE = 0x03
    HEARTBEAT = 0x04
    FAULT = 0x05


def check_uint(name: str, value, bits: int) -> int:
    """``value`` as an int if it is an integer in [0, 2**bits); ``TypeError``/``ValueError`` naming it otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name}={value!r} is not an integer")
    if not 0 <= value < (1 << bits):
        raise ValueError(f"{name}={value} is outside the uint{bits} range [0, {(1 << bits) - 1}]")
    return int(value)


def encode_frame(msg_type: int, seq: int, payload: bytes) -> bytes:
    """Frame a payload: start bytes, type, seq, length, payload, CRC (see the module docstring).

    Raises:
        ValueError: ``msg_type`` or ``seq`` is not a byte, or the payload is longer than :data:`MAX_PAYLOAD`.
    """
    msg_type, seq = check_uint("msg_type", msg_type, 8), check_uint("seq", seq, 8)
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload is {len(payload)} bytes; a frame carries at most {MAX_PAYLOAD}")
    body = bytes((msg_type, seq, len(payload))) + bytes(payload)
    return START_BYTES + body + struct.pack("<I", crc32(body))


def elapsed_us(now_us: int, then_us: int) -> int:
    """Microseconds from ``then_us`` to ``now_us`` on a wrapping uint32 clock (correct across one wrap)."""
    return (int(now_us) - int(then_us)) & 0xFFFFFFFF
