"""Robot-side runtime: runs on the Jetson with torch, numpy and pyserial only.

Nothing here imports Newton, Warp, MuJoCo, TorchRL or TensorDict (a test checks it).

- :mod:`~wlocomotion.runtime.protocol` — frame format (start bytes, type, seq, length, CRC-32), the byte tables
- :mod:`~wlocomotion.runtime.messages` — message dataclasses with ``encode()`` / ``decode()``
- :mod:`~wlocomotion.runtime.framing` — :class:`FrameDecoder`, bytes → messages, resynchronising after garbage
- :mod:`~wlocomotion.runtime.link` — :class:`SerialLink`, pyserial transport (UART, pty, ``loop://``)
- :mod:`~wlocomotion.runtime.sensors` — :class:`EncoderCalibration`, potentiometer ADC ↔ joint angle
- :mod:`~wlocomotion.runtime.imu` — :class:`Mpu6050Scale`, MPU6050 registers ↔ SI units
- :mod:`~wlocomotion.runtime.attitude` — :class:`AttitudeKalmanFilter`, roll/pitch Kalman filter + yaw
- :mod:`~wlocomotion.runtime.observation` — :class:`ObservationBuilder`, the policy input from deploy.json's
  named fields (gait clock, joint-velocity estimate); privileged bundles are refused
- :mod:`~wlocomotion.runtime.sensing` — :class:`SensorState`, joint angles/velocities and attitude from the streams
- :mod:`~wlocomotion.runtime.safety` — start-up ramp, target rate/limit clamps, sensor watchdog, tilt guard
- :mod:`~wlocomotion.runtime.scheduler` — :class:`FixedRateLoop`, perf_counter scheduling with jitter statistics
- :mod:`~wlocomotion.runtime.controller` — :class:`Controller`, the 100 Hz loop on the robot
- :mod:`~wlocomotion.runtime.cyclelog` — per-cycle logs (.npz / .jsonl), :func:`load_log`
- :mod:`~wlocomotion.runtime.contract` — the deployment contract checked at load (:class:`BundleError` naming
  the file and the field), the policy's dry call
- :mod:`~wlocomotion.runtime.deployment` — bundle loading, joint limits, default calibrations
- :mod:`~wlocomotion.runtime.loopback` — :class:`LoopbackRobot`, in-process fake drivers (``--dry-run``)
- :mod:`~wlocomotion.runtime.cli` — ``python -m wlocomotion.runtime --deploy DIR --port /dev/ttyTHS1``
- :mod:`~wlocomotion.runtime.virtual_robot`, :mod:`~wlocomotion.runtime.virtual_process` — the simulator
  behind a pty (import them explicitly: they need Newton, which this package never imports)
- :mod:`~wlocomotion.runtime.twin` — :class:`DigitalTwin`, mirrors the sensor stream (live or a log) into a
  simulated model and runs a shadow robot on the same commands (imported explicitly, like the VirtualRobot)
"""

from .attitude import Attitude, AttitudeFilterConfig, AttitudeKalmanFilter
from .contract import BundleError, validate_deployment
from .controller import Controller, ControllerConfig, EstimatorInput, Phase
from .cyclelog import CycleLog, load_log
from .deployment import (
    DEFAULT_IMU_SCALE,
    joint_limits,
    load_bundle,
    mid_travel_calibration,
)
from .framing import DecoderStats, FrameDecoder
from .imu import STANDARD_GRAVITY, ImuReading, Mpu6050Scale
from .link import LinkStats, SerialLink
from .loopback import LoopbackRobot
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
from .observation import GaitPhaseClock, JointVelocityEstimator, ObservationBuilder
from .protocol import (
    MAX_FRAME_SIZE,
    MAX_JOINTS,
    MessageType,
    crc32,
    elapsed_us,
    encode_frame,
)
from .safety import SensorWatchdog, StartupRamp, TargetLimiter, TiltGuard
from .scheduler import FixedRateLoop
from .sensing import SensorState
from .sensors import EncoderCalibration

__all__ = [
    "DEFAULT_IMU_SCALE",
    "MAX_FRAME_SIZE",
    "MAX_JOINTS",
    "STANDARD_GRAVITY",
    "Attitude",
    "BundleError",
    "AttitudeFilterConfig",
    "AttitudeKalmanFilter",
    "Controller",
    "ControllerConfig",
    "CycleLog",
    "DecoderStats",
    "DriveMode",
    "EncoderCalibration",
    "EstimatorInput",
    "Fault",
    "FaultCode",
    "FixedRateLoop",
    "FrameDecoder",
    "GaitPhaseClock",
    "Heartbeat",
    "ImuReading",
    "ImuSample",
    "JointCommand",
    "JointState",
    "JointVelocityEstimator",
    "LinkStats",
    "LoopbackRobot",
    "Message",
    "MessageType",
    "Mpu6050Scale",
    "ObservationBuilder",
    "Phase",
    "SensorState",
    "SensorWatchdog",
    "SerialLink",
    "StartupRamp",
    "TargetLimiter",
    "TiltGuard",
    "crc32",
    "decode_frame",
    "elapsed_us",
    "encode_frame",
    "joint_limits",
    "load_bundle",
    "load_log",
    "mid_travel_calibration",
    "validate_deployment",
]
