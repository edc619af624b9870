"""Shared fixture: one whole `test` mission, flown once per session and read by several modules.

``mission_run`` runs ``python -m mission.ground_station --sitl --scenario test`` with an outside
Zenoh subscriber (``python -m mission.listen``, another process) and a watching ground station
on ``--forward`` (a UDP socket here, parsing with pymavlink). test_ground_station_e2e.py checks
the run from outside; test_analyze_flight.py analyses its log (instead of flying another one).
"""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time
from collections import Counter

import pytest

from contracts.dialect import mavlink

PY = sys.executable
SPEEDUP = "30"
SEED = "1"


def _free(kind):
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Watcher:
    """The --forward peer: counts every forwarded MAVLink message per (sysid, type)."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.counts: Counter = Counter()
        self._parsers = {}
        self._stop = threading.Event()
        self.th = threading.Thread(target=self._run, daemon=True)
        self.th.start()

    @property
    def port(self):
        return self.sock.getsockname()[1]

    def _run(self):
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            p = self._parsers.setdefault(addr, mavlink.MAVLink(None))
            for m in p.parse_buffer(data) or []:
                if m.get_type() != "BAD_DATA":
                    self.counts[(m.get_srcSystem(), m.get_type())] += 1

    def close(self):
        time.sleep(0.3)
        self._stop.set()
        self.th.join()
        self.sock.close()


@pytest.fixture(scope="session")
def mission_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("gs")
    zport = _free(socket.SOCK_STREAM)
    watcher = _Watcher()
    cmd = [PY, "-m", "mission.ground_station", "--sitl", "--scenario", "test", "--policy", "myopic",
           "--seed", SEED, "--speedup", SPEEDUP, "--log-dir", str(tmp / "logs"),
           "--zenoh-listen", f"tcp/127.0.0.1:{zport}",
           "--forward", f"udp:127.0.0.1:{watcher.port}", "--summary-json", str(tmp / "summary.json")]
    gs = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = gs.stdout.readline()
    listen_out = open(tmp / "listen.jsonl", "w")  # noqa: SIM115
    listener = subprocess.Popen([PY, "-m", "mission.listen", "firefight/**", "--connect", f"tcp/127.0.0.1:{zport}"],
                                stdout=listen_out, stderr=subprocess.PIPE, text=True)
    try:
        out, err = gs.communicate(timeout=240)
    finally:
        if gs.poll() is None:
            gs.kill()
        time.sleep(1.0)
        listener.terminate()
        listener.wait(10)
        listen_out.close()
        watcher.close()
    run_dir = next((tmp / "logs").iterdir())
    return {"rc": gs.returncode, "stdout": first + out, "stderr": err, "dir": run_dir, "tmp": tmp,
            "forwarded": watcher.counts, "listen": (tmp / "listen.jsonl").read_text().splitlines()}


