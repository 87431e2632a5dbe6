"""Development-side doubles of the robot: they drive the simulator, so they never run on the robot.

- :mod:`.virtual_robot` — :class:`~.virtual_robot.VirtualRobot`, a 1-world simulation behind a pty that
  answers the wire protocol like the joint drivers and the IMU board
- :mod:`.virtual_process` — :class:`~.virtual_process.VirtualRobotProcess`, the same in a child process
  (the controller under test keeps its interpreter to itself)
- :mod:`.virtual_config` — options, counters and state snapshots of the virtual robot
- :mod:`.twin` — :class:`~.twin.DigitalTwin`, mirrors the sensor stream (live or a log) into a simulated
  model and runs a shadow robot on the same commands (``python -m wlocomotion.hil.twin``)

The robot-side code they talk to is :mod:`wlocomotion.runtime` (which never imports this package).
The in-process fake drivers used by ``--dry-run`` run on the robot and are
:mod:`wlocomotion.runtime.io.loopback`.
"""
