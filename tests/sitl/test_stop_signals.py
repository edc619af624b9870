"""SIGTERM/SIGINT stop a process cleanly even in a burst (contracts.stopsignals).

A SIGKILLed ground station can send its SITL child several SIGTERMs (PR_SET_PDEATHSIG),
and a handler that called ``stop.set()`` itself could deadlock on the event's own lock: the child
then hung forever (gdb showed four handler calls nested inside ``Event.wait``). Here the signal
is made to land while the event's lock is held (the old handler hangs, the helper's does not),
and a burst of SIGTERMs goes to a real ``python -m sitl``, which must stop cleanly ("SITL done").
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1")

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")

# The exact moment of the hang, made certain: the signal lands while the main thread holds the
# event's own lock (as it does inside ``Event.wait``/``Event.set``). ``_cond`` is the lock of
# CPython's Event; a handler that calls ``stop.set()`` itself blocks on it here forever.
_HELD = r"""
import os, signal, sys, threading
stop = threading.Event()
if sys.argv[1] == "helper":
    from contracts.stopsignals import stop_on_signals
    stop_on_signals(stop)
else:  # the old way
    signal.signal(signal.SIGTERM, lambda signum, frame: stop.set())
with stop._cond:
    os.kill(os.getpid(), signal.SIGTERM)  # the handler runs in this thread, before the next line
    print("handler returned", flush=True)
print("stopped" if stop.wait(5.0) else "not stopped", flush=True)
"""


def _run_held(kind: str, timeout_s: float) -> tuple[int | None, str]:
    p = subprocess.Popen([sys.executable, "-c", _HELD, kind], cwd=REPO, env=ENV, stdout=subprocess.PIPE, text=True)
    try:
        out, _ = p.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        p.kill()
        out, _ = p.communicate()
        return None, out
    return p.returncode, out


def test_a_signal_inside_the_events_lock_stops_the_loop():
    code, out = _run_held("helper", 10.0)
    assert code == 0 and out.split() == ["handler", "returned", "stopped"], out


def test_the_old_handler_hangs_in_the_same_moment():
    """The check above can fail: the old handler hangs in exactly that moment."""
    code, out = _run_held("old", 3.0)
    assert code is None and "handler returned" not in out, out


def test_a_burst_of_sigterms_stops_the_sitl_cleanly(tmp_path):
    log = tmp_path / "sitl.out"
    with open(log, "wb") as out:
        p = subprocess.Popen([sys.executable, "-m", "sitl", "--scenario", "test", "--no-zenoh", "--base-port", "0",
                              "--speedup", "1", "--mavlink-out", "udp:127.0.0.1:9"],
                             cwd=REPO, env=ENV, stdout=out, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 60
        while b"SITL ready" not in log.read_bytes() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert b"SITL ready" in log.read_bytes()
        time.sleep(0.5)  # into the paced loop: the main thread waits on the stop event between frames
        for _ in range(50):  # a dying 50-thread parent's PDEATHSIGs
            os.kill(p.pid, signal.SIGTERM)
        p.wait(10)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(5)
    assert b"SITL done" in log.read_bytes(), log.read_text(errors="replace")[-2000:]
    assert p.returncode == 0
