"""Robot-side runtime: runs on the Jetson with torch, numpy and pyserial only.

Nothing here imports Newton, Warp, MuJoCo, TorchRL or TensorDict (a test checks it).

- :mod:`~wlocomotion.runtime.protocol` — frame format (start bytes, type, seq, length, CRC-16), the byte tables
- :mod:`~wlocomotion.runtime.messages` — message dataclasses with ``encode()`` / ``decode()``
- :mod:`~wlocomotion.runtime.framing` — :class:`FrameDecoder`, bytes → messages, resynchronising after garbage
- :mod:`~wlocomotion.runtime.link` — :class:`SerialLink`, pyserial transport (UART, pty, ``loop://``)
- :mod:`~wlocomotion.runtime.sensors` — :class:`EncoderCalibration`, potentiometer ADC ↔ joint angle
- :mod:`~wlocomotion.runtime.imu` — :class:`Mpu6050Scale`, MPU6050 registers ↔ SI units
- :mod:`~wlocomotion.runtime.attitude` — :class:`AttitudeKalmanFilter`, roll/pitch Kalman filter + yaw
"""

from .attitude import Attitude, AttitudeFilterConfig, AttitudeKalmanFilter
from .framing import DecoderStats, FrameDecoder
from .imu import STANDARD_GRAVITY, ImuReading, Mpu6050Scale
from .link import LinkStats, SerialLink
from .messages import (
    DriveMode,
    Fault,
    FaultCode,
    Heartbeat,
    ImuSample,
    JointCommand,
    JointState,
    Message,
    decode_frame,
)
from .protocol import (
    MAX_FRAME_SIZE,
    MAX_JOINTS,
    MessageType,
    crc16_ccitt_false,
    elapsed_us,
    encode_frame,
)
from .sensors import EncoderCalibration

__all__ = [
    "MAX_FRAME_SIZE",
    "MAX_JOINTS",
    "STANDARD_GRAVITY",
    "Attitude",
    "AttitudeFilterConfig",
    "AttitudeKalmanFilter",
    "DecoderStats",
    "DriveMode",
    "EncoderCalibration",
    "Fault",
    "FaultCode",
    "FrameDecoder",
    "Heartbeat",
    "ImuReading",
    "ImuSample",
    "JointCommand",
    "JointState",
    "LinkStats",
    "Message",
    "MessageType",
    "Mpu6050Scale",
    "SerialLink",
    "crc16_ccitt_false",
    "decode_frame",
    "elapsed_us",
    "encode_frame",
]
