"""SIGTERM handling shared by the trainers: a scheduler's pre-emption stops a run like Ctrl-C."""

from __future__ import annotations

import signal
import threading

__all__ = ["sigterm_as_interrupt"]


def sigterm_as_interrupt():
    """Turn SIGTERM into KeyboardInterrupt (main thread only); returns the previous handler or None."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        raise KeyboardInterrupt

    return signal.signal(signal.SIGTERM, handler)
