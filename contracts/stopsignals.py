"""Stop a process's loop on SIGINT/SIGTERM without a lock in the signal handler.

A Python signal handler runs in the main thread between two bytecodes, which may be while that
thread holds the very lock the handler wants: ``threading.Event.set`` and ``Event.wait`` both take
the event's condition lock. A handler that calls ``stop.set()`` therefore deadlocks if the signal
lands while the main thread is inside ``stop.wait()``/``stop.set()`` holding that lock, or inside
an earlier handler's ``stop.set()``. A SITL child whose ground station was SIGKILLed hung this way
forever (``tests/mission/test_crash_safety.py``, about 1 run in 3): gdb showed four SIGTERM
handler calls nested inside the runner's ``stop_event.wait``, the innermost blocked on the lock,
and the parent-watch thread, which would have ended the process, blocked on the same lock.

So the handler here only writes a byte to a pipe (no Python lock), and a daemon thread that reads
the pipe sets the event.
"""

from __future__ import annotations

import os
import signal
import threading

__all__ = ["stop_on_signals"]


def stop_on_signals(stop: threading.Event, signals=(signal.SIGINT, signal.SIGTERM)) -> None:
    """Set ``stop`` when one of ``signals`` arrives. Call from the main thread (Python's rule for
    ``signal.signal``). Repeated signals are harmless: the pipe is non-blocking and the extra
    bytes are dropped once it is full."""
    r_fd, w_fd = os.pipe()
    os.set_blocking(w_fd, False)

    def handler(signum, frame):
        try:
            os.write(w_fd, b"\x00")
        except OSError:  # full (a burst of signals) or closed: the first byte already woke the thread
            pass

    def waker():
        try:
            os.read(r_fd, 1)
        except OSError:
            pass
        stop.set()  # a normal thread: it waits for the lock like any other

    threading.Thread(target=waker, daemon=True, name="stop-signals").start()
    for sig in signals:
        signal.signal(sig, handler)
