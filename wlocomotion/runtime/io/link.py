"""Serial transport: frames over a UART (or a pseudo-terminal, or ``loop://``) with pyserial.

:class:`SerialLink` opens any pyserial URL with ``serial.serial_for_url`` — a device such as
``/dev/ttyTHS1`` (the Jetson Nano's UART), a pty slave such as ``/dev/pts/3`` (the virtual robot),
or ``loop://`` (everything sent comes back; for tests). Reads never block: :meth:`SerialLink.poll`
takes what ``in_waiting`` reports and runs it through a
:class:`~wlocomotion.runtime.io.framing.FrameDecoder`. Writes block for at most about ``write_timeout``; a
frame cut off by a timeout fails the receiver's CRC check, and the receiver resynchronises.
"""

from __future__ import annotations

import dataclasses
import math
import select
import time
from dataclasses import dataclass
from typing import Self

import serial

from .framing import DecoderStats, FrameDecoder
from .messages import Message

__all__ = ["LinkStats", "SerialLink"]


@dataclass
class LinkStats:
    """Transport counters of a :class:`SerialLink` (the decoder's are in :attr:`SerialLink.decoder_stats`)."""

    tx_frame_count: int = 0
    """Frames written completely."""
    tx_byte_count: int = 0
    """Bytes of completed writes (frames and :meth:`SerialLink.send_raw`)."""
    rx_byte_count: int = 0
    """Bytes read."""
    write_timeout_count: int = 0
    """Writes that hit ``write_timeout``: none, part or all of their bytes may be on the wire."""
    last_rx_time: float | None = None
    """``time.monotonic()`` when a message last arrived [s], ``None`` before the first."""


class SerialLink:
    """One UART link: sends messages, polls for received ones.

    Args:
        port: A pyserial URL or device path (``"/dev/ttyTHS1"``, ``"/dev/pts/3"``, ``"loop://"``).
        baudrate: Line rate [bit/s] (8N1: 10 bits per byte, so 1 Mbaud carries 100 kB/s).
        timeout: Default wait of :meth:`receive` [s]. The port itself is opened non-blocking.
        write_timeout: Longest a :meth:`send` may block [s]; ``None`` blocks until written.
        flush_input: Discard bytes already waiting on the port when opening it.

    Raises:
        ValueError: A negative or non-finite timeout.
        serial.SerialException: The port cannot be opened.

    Example:
        >>> from wlocomotion.runtime import SerialLink, Heartbeat, DriveMode
        >>> with SerialLink("loop://") as link:
        ...     sent = link.send(Heartbeat(0, DriveMode.LIMP))
        ...     link.receive(timeout=0.1) == [sent]
        True
    """

    def __init__(
        self,
        port: str,
        baudrate: int = 1_000_000,
        *,
        timeout: float = 0.0,
        write_timeout: float | None = 0.01,
        flush_input: bool = True,
    ):
        for name, value in (("timeout", timeout), ("write_timeout", write_timeout)):
            if value is not None and not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name}={value} must be a finite number of seconds >= 0")
        if write_timeout == 0:
            raise ValueError("write_timeout=0 would let writes cut frames short; use a small positive value")
        self.timeout = float(timeout)
        """Default wait of :meth:`receive` [s]."""
        self._serial = serial.serial_for_url(port, baudrate=baudrate, timeout=0, write_timeout=write_timeout)
        if flush_input:
            self._serial.reset_input_buffer()
        self.decoder = FrameDecoder()
        """The stream decoder (its counters: :attr:`decoder_stats`)."""
        self.stats = LinkStats()
        """Transport counters."""
        self._tx_seq = 0
        try:
            self._fileno: int | None = self._serial.fileno()
        except (AttributeError, NotImplementedError, OSError, serial.SerialException):
            self._fileno = None  # e.g. loop:// has no file descriptor

    # --- state -----------------------------------------------------------------------------------
    @property
    def port(self) -> str:
        """The port name or URL."""
        return self._serial.port

    @property
    def is_open(self) -> bool:
        """Whether the port is open."""
        return bool(self._serial.is_open)

    @property
    def serial(self) -> serial.SerialBase:
        """The underlying pyserial object."""
        return self._serial

    @property
    def decoder_stats(self) -> DecoderStats:
        """Receive-side counters: frames, CRC errors, dropped bytes, sequence gaps, ..."""
        return self.decoder.stats

    def fileno(self) -> int | None:
        """The port's file descriptor, for ``select`` (``None`` for ports without one, e.g. ``loop://``)."""
        return self._fileno

    @property
    def next_seq(self) -> int:
        """Sequence number the next :meth:`send` will stamp."""
        return self._tx_seq

    # --- sending ---------------------------------------------------------------------------------
    def send(self, message: Message) -> Message:
        """Stamp the link's next sequence number on ``message`` and write its frame.

        Returns:
            The message as sent (with its ``seq``).

        Raises:
            serial.SerialTimeoutException: The port stayed full for ``write_timeout`` (counted in
                :attr:`LinkStats.write_timeout_count`). None, part or all of the frame may be on the
                wire (pyserial can time out waiting for room after writing everything); the
                sequence number is used up either way.
        """
        message = dataclasses.replace(message, seq=self._tx_seq)
        self._tx_seq = (self._tx_seq + 1) & 0xFF
        frame = message.encode()
        self._write(frame)
        self.stats.tx_frame_count += 1
        return message

    def send_raw(self, data: bytes) -> None:
        """Write bytes as they are (fault injection in tests, forwarding)."""
        self._write(bytes(data))

    def _write(self, data: bytes) -> None:
        try:
            written = self._serial.write(data)
        except serial.SerialTimeoutException:
            self.stats.write_timeout_count += 1
            raise
        self.stats.tx_byte_count += len(data) if written is None else int(written)

    # --- receiving -------------------------------------------------------------------------------
    def poll(self) -> list[Message]:
        """Read whatever bytes are waiting, without blocking, and return the messages they complete."""
        waiting = self._serial.in_waiting
        if not waiting:
            return []
        data = self._serial.read(waiting)
        self.stats.rx_byte_count += len(data)
        messages = self.decoder.feed(data)
        if messages:
            self.stats.last_rx_time = time.monotonic()
        return messages

    def receive(self, timeout: float | None = None) -> list[Message]:
        """Wait up to ``timeout`` seconds (default :attr:`timeout`) for at least one message.

        Returns:
            The messages received (empty if none arrived in time).
        """
        timeout = self.timeout if timeout is None else float(timeout)
        deadline = time.monotonic() + timeout
        while True:
            messages = self.poll()
            left = deadline - time.monotonic()
            if messages or left <= 0:
                return messages
            if self._fileno is not None:
                select.select([self._fileno], [], [], left)
            else:
                time.sleep(min(left, 0.0005))

    # --- lifetime --------------------------------------------------------------------------------
    def close(self) -> None:
        """Close the port (idempotent)."""
        if self._serial.is_open:
            self._serial.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "open" if self.is_open else "closed"
        return (
            f"SerialLink({self.port!r}, {state}, tx={self.stats.tx_frame_count}, rx={self.decoder.stats.message_count})"
        )
