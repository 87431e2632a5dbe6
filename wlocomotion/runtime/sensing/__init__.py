"""Raw sensor streams → SI quantities → the policy's observation (torch and numpy only).

- :mod:`.sensors` — :class:`~.sensors.EncoderCalibration`, potentiometer ADC ↔ joint angle
- :mod:`.imu` — :class:`~.imu.Mpu6050Scale`, MPU6050 registers ↔ SI units
- :mod:`.attitude` — :class:`~.attitude.AttitudeKalmanFilter`, roll/pitch Kalman filter + yaw
- :mod:`.state` — :class:`~.state.SensorState`, joint angles/velocities and attitude from the streams
- :mod:`.observation` — :class:`~.observation.ObservationBuilder`, the policy input from deploy.json's
  named fields (gait clock, joint-velocity estimate); privileged bundles are refused
"""
