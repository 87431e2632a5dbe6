"""SerialLink over ``loop://`` and over a real pseudo-terminal pair."""

import os
import select
import time

import pytest
import serial

from wlocomotion.runtime import (
    DriveMode,
    FrameDecoder,
    Heartbeat,
    ImuSample,
    JointCommand,
    JointState,
    SerialLink,
)

pytestmark = pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a POSIX pty")


def _read_master(fd: int, decoder: FrameDecoder, want: int, timeout: float = 2.0) -> list:
    """Read from the pty master until ``want`` messages are decoded (or ``timeout``)."""
    out, deadline = [], time.monotonic() + timeout
    while len(out) < want and time.monotonic() < deadline:
        if select.select([fd], [], [], 0.05)[0]:
            out += decoder.feed(os.read(fd, 65536))
    return out


@pytest.fixture
def pty_pair():
    master, slave = os.openpty()
    yield master, os.ttyname(slave)
    os.close(master)
    os.close(slave)


def test_loopback_round_trip_and_sequence_stamping():
    with SerialLink("loop://", timeout=0.2) as link:
        sent = [link.send(Heartbeat(i, DriveMode.HOLD, seq=99)) for i in range(3)]
        assert [m.seq for m in sent] == [0, 1, 2] and link.next_seq == 3  # the link stamps its own seq
        assert link.receive() == sent
        assert link.poll() == []
        assert link.stats.tx_frame_count == 3 and link.stats.rx_byte_count == link.stats.tx_byte_count
        assert link.stats.last_rx_time is not None
    assert not link.is_open
    link.close()  # idempotent


def test_sequence_wraps_without_gaps():
    with SerialLink("loop://") as link:
        for i in range(300):
            link.send(JointCommand(DriveMode.RUN, [0.01 * i]))
            assert len(link.poll()) == 1
        assert link.next_seq == 300 % 256
        assert link.decoder_stats.sequence_gap_count == 0 and link.decoder_stats.message_count == 300


def test_receive_times_out_empty():
    with SerialLink("loop://") as link:
        t0 = time.monotonic()
        assert link.receive(timeout=0.05) == []
        assert time.monotonic() - t0 >= 0.05


def test_send_raw_garbage_is_resynchronised():
    with SerialLink("loop://") as link:
        link.send_raw(b"\xaa\x55\x03\x00")  # a truncated header
        sent = link.send(Heartbeat(1, DriveMode.RUN))
        link.send_raw(b"noise")
        sent2 = link.send(ImuSample(2, (0, 0, 16384), (0, 0, 0), 0))
        got = []
        for _ in range(100):
            got += link.poll()
            if len(got) == 2:
                break
        assert got == [sent, sent2]
        assert link.decoder_stats.dropped_byte_count == 4 + 5


def test_invalid_timeouts():
    with pytest.raises(ValueError, match="timeout=-1"):
        SerialLink("loop://", timeout=-1)
    with pytest.raises(ValueError, match="write_timeout=0"):
        SerialLink("loop://", write_timeout=0)


def test_pty_exchange_both_directions(pty_pair):
    master, slave_name = pty_pair
    with SerialLink(slave_name, baudrate=1_000_000, timeout=1.0) as link:
        assert link.is_open and link.port == slave_name
        # Jetson → drivers
        commands = [link.send(JointCommand(DriveMode.RUN, [0.1 * i] * 12)) for i in range(20)]
        decoder = FrameDecoder()
        assert _read_master(master, decoder, 20) == commands
        assert decoder.stats.error_count == 0 and decoder.stats.sequence_gap_count == 0
        # drivers → Jetson, with garbage and frames split across writes
        replies = [JointState(1000 + i, [2048 + i] * 12, seq=i) for i in range(5)]
        stream = b"\x00\xff" + b"".join(m.encode() for m in replies) + b"\xaa"
        for k in range(0, len(stream), 7):
            os.write(master, stream[k : k + 7])
        got, deadline = [], time.monotonic() + 2.0
        while len(got) < 5 and time.monotonic() < deadline:
            got += link.receive(timeout=0.2)
        assert got == replies
        assert link.decoder.pending_byte_count == 1  # the trailing 0xAA may start a frame
        assert link.stats.rx_byte_count == len(stream)


def test_pty_write_timeout_counted(pty_pair):
    master, slave_name = pty_pair
    with SerialLink(slave_name, write_timeout=0.02) as link:
        big = JointState(0, list(range(32)), [0.0] * 32)
        with pytest.raises(serial.SerialTimeoutException):
            for _ in range(100_000):  # nobody reads the master: the pty buffer fills up
                link.send(big)
        assert link.stats.write_timeout_count == 1
        sent = link.stats.tx_frame_count
        decoder = FrameDecoder()
        got = _read_master(master, decoder, sent + 1, timeout=0.5)
        # everything written arrives intact; the timed-out frame is complete, cut off or absent
        assert sent <= len(got) <= sent + 1 and decoder.stats.crc_error_count <= 1
        link.send(Heartbeat(0, DriveMode.LIMP))  # the link still works once there is room
        assert isinstance(_read_master(master, decoder, 1)[-1], Heartbeat)
