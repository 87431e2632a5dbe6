"""Message dataclasses: the payloads of the wire format in :mod:`wlocomotion.runtime.io.protocol`.

Each message has ``encode()`` (the complete frame) and ``Message.decode(frame)`` (one complete frame,
strict); :class:`~wlocomotion.runtime.io.framing.FrameDecoder` decodes a byte stream. Constructors
validate every field and raise ``ValueError`` naming the bad value (out-of-range integer, NaN or
infinite angle, wrong count). Float fields are stored rounded to float32, what the wire carries.
"""

from __future__ import annotations

import abc
import struct
from dataclasses import dataclass, field
from enum import IntEnum
from typing import ClassVar

import numpy as np

from .protocol import (
    CRC_SIZE,
    HEADER_SIZE,
    MAX_JOINTS,
    NO_JOINT,
    START_BYTES,
    MessageType,
    check_uint,
    crc32,
    encode_frame,
)

__all__ = [
    "MESSAGE_CLASSES",
    "DriveMode",
    "Fault",
    "FaultCode",
    "Heartbeat",
    "ImuSample",
    "JointCommand",
    "JointState",
    "Message",
    "decode_frame",
]


class DriveMode(IntEnum):
    """What a joint driver does with its motor."""

    LIMP = 0
    """PWM off, the joint moves freely (the safe state)."""
    HOLD = 1
    """Hold the angle measured on entering HOLD; targets are ignored."""
    RUN = 2
    """Track the commanded target angles with the driver's PD loop."""


class FaultCode(IntEnum):
    """Known ``Fault.code`` values; other codes still arrive, as plain ints."""

    OVERCURRENT = 1
    OVERTEMPERATURE = 2
    ENCODER_RANGE = 3
    """ADC reading outside the potentiometer's valid range (broken wire, pot past its travel)."""
    JOINT_LIMIT = 4
    COMMAND_TIMEOUT = 5
    """No valid JOINT_COMMAND within the driver's watchdog period; the driver went LIMP."""
    UNDERVOLTAGE = 6
    IMU_ERROR = 7
    PROTOCOL_ERROR = 8
    """The driver received frames with bad CRC or length."""


def _int_tuple(name: str, values, lo: int, hi: int, size: int | None = None) -> tuple[int, ...]:
    values = tuple(values)
    if size is not None and len(values) != size:
        raise ValueError(f"{name} has {len(values)} values, expected {size}")
    if size is None and not 1 <= len(values) <= MAX_JOINTS:
        raise ValueError(f"{name} has {len(values)} values, expected 1 to {MAX_JOINTS}")
    out = []
    for i, v in enumerate(values):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise TypeError(f"{name}[{i}]={v!r} is not an integer")
        if not lo <= v <= hi:
            raise ValueError(f"{name}[{i}]={v} is outside [{lo}, {hi}]")
        out.append(int(v))
    return tuple(out)


def _f32_tuple(name: str, values, size: int | None = None) -> tuple[float, ...]:
    """Finite values rounded to float32 (what the wire carries), as Python floats."""
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name}={values!r} is not a sequence of numbers") from err
    if arr.ndim != 1 or not 1 <= arr.size <= MAX_JOINTS:
        raise ValueError(f"{name} must be 1-D with 1 to {MAX_JOINTS} values, got shape {arr.shape}")
    if size is not None and arr.size != size:
        raise ValueError(f"{name} has {arr.size} values, expected {size}")
    with np.errstate(over="ignore"):
        f32 = arr.astype(np.float32)
    bad = np.flatnonzero(~np.isfinite(f32))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{name}[{i}]={arr[i]} is not finite as float32")
    return tuple(float(v) for v in f32)


def _mode(name: str, value) -> DriveMode:
    try:
        return DriveMode(check_uint(name, value, 8))
    except ValueError as err:
        raise ValueError(f"{name}={value!r} is not a DriveMode ({', '.join(m.name for m in DriveMode)})") from err


@dataclass(frozen=True)
class Message(abc.ABC):
    """Base of all messages: ``encode()`` gives the whole frame, ``Message.decode(frame)`` parses one.

    Float fields are stored rounded to float32, so ``Message.decode(m.encode()) == m`` exactly.
    """

    TYPE: ClassVar[MessageType]
    seq: int = field(default=0, kw_only=True)
    """Frame sequence number, 0–255 (a :class:`~wlocomotion.runtime.io.link.SerialLink` stamps its own)."""

    def __post_init__(self):
        object.__setattr__(self, "seq", check_uint("seq", self.seq, 8))

    @staticmethod
    @abc.abstractmethod
    def valid_length(length: int) -> bool:
        """Whether a payload of ``length`` bytes can be this type (checked on the header alone)."""

    @abc.abstractmethod
    def encode_payload(self) -> bytes:
        """The payload bytes."""

    @classmethod
    def decode_payload(cls, payload: bytes, *, seq: int = 0) -> Message:
        """Parse a payload into this message type.

        Raises:
            ValueError: The length does not fit the type, or a field is out of range or not finite.
        """
        payload = bytes(payload)
        if not cls.valid_length(len(payload)):
            raise ValueError(f"payload length {len(payload)} is invalid for {cls.TYPE.name}")
        return cls._parse(payload, seq)

    @classmethod
    @abc.abstractmethod
    def _parse(cls, payload: bytes, seq: int) -> Message:
        """Build the message from a payload of valid length (each message type implements it)."""

    def encode(self) -> bytes:
        """The complete frame, start bytes to CRC."""
        return encode_frame(self.TYPE, self.seq, self.encode_payload())

    @classmethod
    def decode(cls, frame: bytes) -> Message:
        """Parse exactly one complete frame (see :func:`decode_frame`); on a subclass, also check the type."""
        msg = decode_frame(frame)
        if cls is not Message and not isinstance(msg, cls):
            raise ValueError(f"frame holds a {type(msg).__name__}, not a {cls.__name__}")
        return msg


@dataclass(frozen=True)
class JointCommand(Message):
    """Target joint angles for the drivers' PD loops."""

    TYPE: ClassVar[MessageType] = MessageType.JOINT_COMMAND
    mode: DriveMode
    """What the drivers should do (targets are only tracked in ``RUN``)."""
    targets: tuple[float, ...]
    """``(N,)`` target joint angles [rad], in the robot's joint order."""

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "mode", _mode("mode", self.mode))
        object.__setattr__(self, "targets", _f32_tuple("targets", self.targets))

    @staticmethod
    def valid_length(length: int) -> bool:
        return length >= 6 and (length - 2) % 4 == 0 and (length - 2) // 4 <= MAX_JOINTS

    def encode_payload(self) -> bytes:
        n = len(self.targets)
        return struct.pack(f"<BB{n}f", self.mode, n, *self.targets)

    @classmethod
    def _parse(cls, payload: bytes, seq: int) -> JointCommand:
        mode, n = struct.unpack_from("<BB", payload)
        if len(payload) != 2 + 4 * n:
            raise ValueError(f"JOINT_COMMAND payload is {len(payload)} bytes but says N={n} (needs {2 + 4 * n})")
        return cls(mode, struct.unpack_from(f"<{n}f", payload, 2), seq=seq)


@dataclass(frozen=True)
class JointState(Message):
    """What the drivers measured: raw potentiometer ADC counts, optionally the angles they computed."""

    TYPE: ClassVar[MessageType] = MessageType.JOINT_STATE
    ANGLES_FLAG: ClassVar[int] = 0x01
    timestamp_us: int
    """Driver clock at sampling [µs] (uint32, wraps)."""
    adc: tuple[int, ...]
    """``(N,)`` ADC counts (uint16), joint order."""
    angles: tuple[float, ...] | None = None
    """``(N,)`` joint angles [rad] computed by the drivers, or ``None``."""

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "timestamp_us", check_uint("timestamp_us", self.timestamp_us, 32))
        object.__setattr__(self, "adc", _int_tuple("adc", self.adc, 0, 0xFFFF))
        if self.angles is not None:
            object.__setattr__(self, "angles", _f32_tuple("angles", self.angles, size=len(self.adc)))

    @staticmethod
    def valid_length(length: int) -> bool:
        n2, n6 = divmod(length - 6, 2), divmod(length - 6, 6)
        return (n2[1] == 0 and 1 <= n2[0] <= MAX_JOINTS) or (n6[1] == 0 and 1 <= n6[0] <= MAX_JOINTS)

    def encode_payload(self) -> bytes:
        n = len(self.adc)
        flags = self.ANGLES_FLAG if self.angles is not None else 0
        head = struct.pack(f"<IBB{n}H", self.timestamp_us, flags, n, *self.adc)
        return head if self.angles is None else head + struct.pack(f"<{n}f", *self.angles)

    @classmethod
    def _parse(cls, payload: bytes, seq: int) -> JointState:
        stamp, flags, n = struct.unpack_from("<IBB", payload)
        if flags & ~cls.ANGLES_FLAG:
            raise ValueError(f"JOINT_STATE flags=0x{flags:02x} has reserved bits set")
        has_angles = bool(flags & cls.ANGLES_FLAG)
        need = 6 + (6 if has_angles else 2) * n
        if len(payload) != need:
            raise ValueError(
                f"JOINT_STATE payload is {len(payload)} bytes but says N={n}, flags=0x{flags:02x} (needs {need})"
            )
        adc = struct.unpack_from(f"<{n}H", payload, 6)
        angles = struct.unpack_from(f"<{n}f", payload, 6 + 2 * n) if has_angles else None
        return cls(stamp, adc, angles, seq=seq)


@dataclass(frozen=True)
class ImuSample(Message):
    """One raw MPU6050 reading (register values; :mod:`wlocomotion.runtime.sensing.imu` converts them)."""

    TYPE: ClassVar[MessageType] = MessageType.IMU_SAMPLE
    _FORMAT: ClassVar[str] = "<I7h"
    timestamp_us: int
    """IMU board clock at sampling [µs] (uint32, wraps)."""
    accel: tuple[int, int, int]
    """Raw accelerometer x, y, z (int16 LSB)."""
    gyro: tuple[int, int, int]
    """Raw gyroscope x, y, z (int16 LSB)."""
    temperature: int
    """Raw temperature (int16 LSB)."""

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "timestamp_us", check_uint("timestamp_us", self.timestamp_us, 32))
        object.__setattr__(self, "accel", _int_tuple("accel", self.accel, -32768, 32767, size=3))
        object.__setattr__(self, "gyro", _int_tuple("gyro", self.gyro, -32768, 32767, size=3))
        object.__setattr__(self, "temperature", _int_tuple("temperature", (self.temperature,), -32768, 32767, 1)[0])

    @staticmethod
    def valid_length(length: int) -> bool:
        return length == 18

    def encode_payload(self) -> bytes:
        return struct.pack(self._FORMAT, self.timestamp_us, *self.accel, *self.gyro, self.temperature)

    @classmethod
    def _parse(cls, payload: bytes, seq: int) -> ImuSample:
        stamp, ax, ay, az, gx, gy, gz, temp = struct.unpack(cls._FORMAT, payload)
        return cls(stamp, (ax, ay, az), (gx, gy, gz), temp, seq=seq)


@dataclass(frozen=True)
class Heartbeat(Message):
    """Sent periodically by both sides; its absence trips the other side's watchdog."""

    TYPE: ClassVar[MessageType] = MessageType.HEARTBEAT
    FAULT_ACTIVE: ClassVar[int] = 0x01
    timestamp_us: int
    """Sender clock [µs] (uint32, wraps)."""
    mode: DriveMode
    """The sender's current (drivers) or commanded (Jetson) drive mode."""
    fault_active: bool = False
    """Whether the sender has an uncleared fault."""

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "timestamp_us", check_uint("timestamp_us", self.timestamp_us, 32))
        object.__setattr__(self, "mode", _mode("mode", self.mode))
        if not isinstance(self.fault_active, (bool, np.bool_)):
            raise TypeError(f"fault_active={self.fault_active!r} is not a bool")
        object.__setattr__(self, "fault_active", bool(self.fault_active))

    @staticmethod
    def valid_length(length: int) -> bool:
        return length == 6

    def encode_payload(self) -> bytes:
        return struct.pack("<IBB", self.timestamp_us, self.mode, self.FAULT_ACTIVE if self.fault_active else 0)

    @classmethod
    def _parse(cls, payload: bytes, seq: int) -> Heartbeat:
        stamp, mode, status = struct.unpack("<IBB", payload)
        if status & ~cls.FAULT_ACTIVE:
            raise ValueError(f"HEARTBEAT status=0x{status:02x} has reserved bits set")
        return cls(stamp, mode, bool(status & cls.FAULT_ACTIVE), seq=seq)


@dataclass(frozen=True)
class Fault(Message):
    """A driver or the IMU board reports a fault."""

    TYPE: ClassVar[MessageType] = MessageType.FAULT
    timestamp_us: int
    """Sender clock when the fault was raised [µs] (uint32, wraps)."""
    code: int
    """A :class:`FaultCode` (unknown codes are kept as plain ints, 0–255)."""
    joint: int | None = None
    """Index of the joint concerned, or ``None``."""
    detail: int = 0
    """Code-specific detail (uint16), e.g. the offending ADC count."""

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "timestamp_us", check_uint("timestamp_us", self.timestamp_us, 32))
        code = check_uint("code", self.code, 8)
        object.__setattr__(self, "code", FaultCode(code) if code in FaultCode._value2member_map_ else code)
        if self.joint is not None:
            joint = check_uint("joint", self.joint, 8)
            if joint == NO_JOINT:
                raise ValueError(f"joint={joint} is reserved for 'no joint'; pass joint=None")
            object.__setattr__(self, "joint", joint)
        object.__setattr__(self, "detail", check_uint("detail", self.detail, 16))

    @staticmethod
    def valid_length(length: int) -> bool:
        return length == 8

    def encode_payload(self) -> bytes:
        joint = NO_JOINT if self.joint is None else self.joint
        return struct.pack("<IBBH", self.timestamp_us, self.code, joint, self.detail)

    @classmethod
    def _parse(cls, payload: bytes, seq: int) -> Fault:
        stamp, code, joint, detail = struct.unpack("<IBBH", payload)
        return cls(stamp, code, None if joint == NO_JOINT else joint, detail, seq=seq)


MESSAGE_CLASSES: dict[int, type[Message]] = {
    cls.TYPE: cls for cls in (JointCommand, JointState, ImuSample, Heartbeat, Fault)
}
"""Message class for each ``type`` byte."""


def decode_frame(frame: bytes) -> Message:
    """Parse exactly one complete frame into its message (strict; for streams use ``FrameDecoder``).

    Raises:
        ValueError: Naming what is wrong: start bytes, size, type, length for the type, CRC, payload.
    """
    frame = bytes(frame)
    if len(frame) < HEADER_SIZE + CRC_SIZE:
        raise ValueError(f"frame is {len(frame)} bytes; the shortest is {HEADER_SIZE + CRC_SIZE}")
    if frame[:2] != START_BYTES:
        raise ValueError(f"frame starts with {frame[:2].hex()}, not {START_BYTES.hex()}")
    msg_type, seq, length = frame[2], frame[3], frame[4]
    if len(frame) != HEADER_SIZE + length + CRC_SIZE:
        raise ValueError(
            f"frame is {len(frame)} bytes but its length field says {length} payload bytes "
            f"(frame of {HEADER_SIZE + length + CRC_SIZE})"
        )
    cls = MESSAGE_CLASSES.get(msg_type)
    if cls is None:
        raise ValueError(f"unknown message type 0x{msg_type:02x}")
    if not cls.valid_length(length):
        raise ValueError(f"payload length {length} is invalid for {cls.TYPE.name}")
    (crc,) = struct.unpack_from("<I", frame, HEADER_SIZE + length)
    expected = crc32(frame[2 : HEADER_SIZE + length])
    if crc != expected:
        raise ValueError(f"CRC mismatch: frame carries 0x{crc:08x}, contents give 0x{expected:08x}")
    return cls.decode_payload(frame[HEADER_SIZE : HEADER_SIZE + length], seq=seq)
