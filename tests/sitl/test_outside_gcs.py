"""Outside ground stations, unmodified, against ``python -m sitl`` with the real JSBSim vehicles.

MAVProxy (PyPI) is driven through its command prompt; MAVSDK (PyPI ``mavsdk`` 4.x, the native
C++ library behind ctypes) runs in-process. Each test starts its own SITL child process with two
``--mavlink-out`` addresses: one for the outside tool, one for a pymavlink observer that checks
what the tool made the vehicle do.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from mavclient import Client, free_port

from contracts.dialect import mavlink as mav
from contracts.scenario import load_scenario
from contracts.vehicle import CopterMode, MissionItem
from models.geo import LocalFrame

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
pytestmark = pytest.mark.timeout(180)


class SitlProcess:
    def __init__(self, tmp_path, *out_ports, scenario="test", speedup="1"):
        self.ready_file = tmp_path / "ready.json"
        cmd = [sys.executable, "-m", "sitl", "--scenario", scenario, "--speedup", speedup, "--base-port", "0",
               "--no-zenoh", "--ready-file", str(self.ready_file), "--max-sim-time", "600"]
        for p in out_ports:
            cmd += ["--mavlink-out", f"udp:127.0.0.1:{p}"]
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        t_end = time.monotonic() + 60
        while not self.ready_file.exists():
            assert self.proc.poll() is None, self.proc.stdout.read()
            assert time.monotonic() < t_end, "SITL did not become ready"
            time.sleep(0.1)
        self.info = json.loads(self.ready_file.read_text())

    def stop(self) -> str:
        self.proc.terminate()
        out, _ = self.proc.communicate(timeout=20)
        return out


def _scout_param_names() -> set[str]:
    """The parameters of a real scout, from the vehicle itself (independent of the link)."""
    from sitl.vehicles import make_team

    sc = load_scenario("test")
    scout = next(v for v in make_team(sc) if v.kind == "scout")
    return set(scout.params)


def _mission(frame: LocalFrame, alt: float = 20.0) -> list[MissionItem]:
    items = [MissionItem(0, mav.MAV_CMD_NAV_WAYPOINT)]
    for k in range(1, 4):
        lat, lon, _ = frame.to_latlon(25.0 * k, 40.0 + 5.0 * k)
        items.append(MissionItem(k, mav.MAV_CMD_NAV_WAYPOINT, x=int(round(lat * 1e7)), y=int(round(lon * 1e7)),
                                 z=alt))
    return items


class MavproxyPrompt:
    """MAVProxy as a user runs it: commands typed at its prompt, its console read back."""

    def __init__(self, port: int, cwd: Path):
        self.proc = subprocess.Popen(
            [str(BIN / "mavproxy.py"), f"--master=udpin:127.0.0.1:{port}", "--target-system=1", "--no-state"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=cwd,
            env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def text(self) -> str:
        return "\n".join(self.lines)

    def wait_for(self, pattern: str, timeout: float = 20.0):
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            m = re.search(pattern, self.text())
            if m:
                return m
            time.sleep(0.1)
        return None

    def type(self, command: str):
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def close(self):
        self.proc.kill()
        self.proc.wait(10)


def test_mavproxy_connects_shows_modes_lists_mission_fetches_params(tmp_path):
    pytest.importorskip("MAVProxy")  # the optional [gcs] extra
    if not (BIN / "mavproxy.py").exists():
        pytest.skip("mavproxy.py is not installed next to this Python")
    p_obs, p_mp = free_port(), free_port()
    sitl = SitlProcess(tmp_path, p_obs, p_mp)
    obs = Client(p_obs)
    mp = None
    try:
        frame = LocalFrame.from_site(load_scenario("test").site)
        items = _mission(frame)
        assert obs.wait_heartbeat(1, timeout=10)
        assert obs.upload_mission(1, items) == mav.MAV_MISSION_ACCEPTED
        mp = MavproxyPrompt(p_mp, tmp_path)
        assert mp.wait_for(r"Detected vehicle 1:1"), mp.text()
        assert mp.wait_for(r"Mode LOITER"), mp.text()  # the mode *name*, from the custom mode number
        m = mp.wait_for(r"Received (\d+) parameters", timeout=30)
        assert m, mp.text()
        assert int(m.group(1)) == len(_scout_param_names())
        mp.type("wp list")
        assert mp.wait_for(r"Requesting 4 waypoints"), mp.text()
        for it in items[1:]:  # each uploaded waypoint listed with its coordinates
            assert mp.wait_for(rf"{it.x / 1e7:.10f} {it.y / 1e7:.10f}"), mp.text()
        mp.type("param show WPNAV_SPEED")
        assert mp.wait_for(r"WPNAV_SPEED\s+\d+"), mp.text()
        mp.type("mode GUIDED")
        assert mp.wait_for(r"GUIDED>"), mp.text()
        hb = obs.recv("HEARTBEAT", 5.0, src=1, cond=lambda h: h.custom_mode == CopterMode.GUIDED)
        assert hb is not None  # the vehicle really changed mode
        assert "fence breach" not in mp.text()  # SYS_STATUS health bits read as ArduPilot's
    finally:
        if mp is not None:
            mp.close()
        obs.close()
        out = sitl.stop()
    assert "SITL done" in out


def test_mavsdk_telemetry_mission_arm_takeoff(tmp_path):
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.mission import Mission, MissionPlan
    from mavsdk.plugins.mission import MissionItem as SdkItem
    from mavsdk.plugins.telemetry import Telemetry

    p_obs, p_sdk = free_port(), free_port()
    sitl = SitlProcess(tmp_path, p_obs, p_sdk)
    obs = Client(p_obs)
    sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
    try:
        assert sdk.add_any_connection(f"udpin://127.0.0.1:{p_sdk}") == mavsdk.ConnectionResult.SUCCESS
        system = None
        t_end = time.monotonic() + 15
        while system is None and time.monotonic() < t_end:
            system = next((s for s in sdk.get_systems() if s.get_system_id() == 1 and s.has_autopilot()), None)
            time.sleep(0.2)
        assert system is not None
        tel, act, mis = Telemetry(system), Action(system), Mission(system)
        frame = LocalFrame.from_site(load_scenario("test").site)
        home_lat, home_lon, _ = frame.to_latlon(0.0, 0.0)
        t_end = time.monotonic() + 10
        while not tel.health().is_home_position_ok and time.monotonic() < t_end:
            time.sleep(0.2)
        pos = tel.position()
        assert pos.latitude_deg == pytest.approx(home_lat, abs=1e-6)
        assert pos.longitude_deg == pytest.approx(home_lon, abs=1e-6)
        assert tel.health().is_global_position_ok and tel.battery().remaining_percent > 50
        assert not tel.armed()
        # ArduPilot convention: item 0 is home, so the plan starts with a placeholder there
        wps = [(home_lat, home_lon)] + [frame.to_latlon(30.0 * k, 20.0 * k)[:2] for k in range(1, 4)]
        plan = MissionPlan([SdkItem(latitude_deg=la, longitude_deg=lo, relative_altitude_m=20.0, speed_m_s=5.0,
                                    is_fly_through=True) for la, lo in wps])
        mis.upload_mission(plan)
        got = mis.download_mission().mission_items
        assert len(got) == len(wps)
        for (la, lo), it in zip(wps[1:], got[1:]):
            assert it.latitude_deg == pytest.approx(la, abs=1e-7) and it.longitude_deg == pytest.approx(lo, abs=1e-7)
            assert it.relative_altitude_m == pytest.approx(20.0)
        raw = obs.download_mission(1)  # the vehicle holds it, not just MAVSDK (plus DO_CHANGE_SPEED items)
        assert sum(it.command == mav.MAV_CMD_NAV_WAYPOINT for it in raw) == len(wps)
        mis.clear_mission()  # on ArduPilot this uploads a mission of one item (home)
        assert len(obs.download_mission(1)) == 1
        act.set_takeoff_altitude(12.0)
        act.arm()
        act.takeoff()
        t_end = time.monotonic() + 30
        alt = 0.0
        while alt < 11.0 and time.monotonic() < t_end:
            time.sleep(0.3)
            alt = tel.position().relative_altitude_m
        assert alt >= 11.0 and tel.armed() and tel.in_air()
        # the observer (its socket still holds the ground-time backlog) sees the same climb
        gp = obs.recv("GLOBAL_POSITION_INT", 10.0, src=1, cond=lambda m: m.relative_alt > 10_000)
        assert gp is not None and gp.relative_alt / 1000.0 == pytest.approx(alt, abs=2.0)
        assert math.isfinite(tel.attitude_euler().yaw_deg)
    finally:
        sdk.destroy()
        obs.close()
        sitl.stop()
