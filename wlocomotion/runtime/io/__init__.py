"""The wire to the joint drivers and the IMU board, and the per-cycle log (torch, numpy, pyserial only).

- :mod:`.protocol` — frame format (start bytes, type, seq, length, CRC-32), the byte tables
- :mod:`.messages` — message dataclasses with ``encode()`` / ``decode()``
- :mod:`.framing` — :class:`~.framing.FrameDecoder`, bytes → messages, resynchronising after garbage
- :mod:`.link` — :class:`~.link.SerialLink`, pyserial transport (UART, pty, ``loop://``)
- :mod:`.loopback` — :class:`~.loopback.LoopbackRobot`, in-process fake drivers behind the link's interface
  (``python -m wlocomotion.runtime --dry-run`` runs on the robot itself, so it lives here, not in
  :mod:`wlocomotion.hil`)
- :mod:`.cyclelog` — per-cycle logs (.npz / .jsonl), :func:`~.cyclelog.load_log`
"""
