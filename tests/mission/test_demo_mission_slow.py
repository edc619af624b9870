"""`make run`'s mission: the demo scenario flown to the end with the default policy and with myopic."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest


@pytest.mark.slow
@pytest.mark.parametrize("policy", ["sartsa", "myopic"])
def test_demo_mission_puts_every_fire_out_within_five_minutes(policy, tmp_path, tcp_port):
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "mission.ground_station", "--sitl", "--scenario", "demo", "--policy",
                        policy, "--log-dir", str(tmp_path), "--zenoh-listen", f"tcp/127.0.0.1:{tcp_port}",
                        "--summary-json", str(tmp_path / "s.json")], capture_output=True, text=True, timeout=600)
    wall = time.monotonic() - t0
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["finished"] and s["fires_out"] == s["fires_total"] >= 5
    assert wall < 300.0
