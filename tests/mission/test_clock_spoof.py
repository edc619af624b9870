"""The fleet's clock against spoofed ``time_boot_ms`` (no signing: anyone can send a vehicle's sysid).

Each vehicle's clock is monotone and a message stamped implausibly far ahead of it is dropped and
counted (``mission.vehicle_state.MAX_CLOCK_JUMP_S``), unless ``CLOCK_CONFIRM`` messages in a row
agree (a vehicle back after a long link cut). Checked against the legitimate stamps computed here,
and end to end: a real ground station and SITL, and a pymavlink stranger spoofing the scout."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading

from pymavlink import mavutil
from scripted_messages import VehicleScript

from contracts.scenario import load_scenario
from mission.vehicle_state import CLOCK_CONFIRM, MAX_CLOCK_JUMP_S, FleetState
from models.geo import LocalFrame

SC = load_scenario("test")
FRAME = LocalFrame.from_site(SC.site)
SPOOF_MS = 2**32 - 1


def test_one_spoofed_stamp_is_dropped_and_a_real_jump_is_taken_after_confirmation():
    fleet = FleetState(FRAME)
    scout, tanker = VehicleScript(1, FRAME, tanker=False), VehicleScript(2, FRAME, tanker=True)
    for v in (scout, tanker):
        fleet.apply(v.sysid, v.heartbeat())
    legit = 0.0  # the latest honest stamp: what the fleet's clock must be
    for k in range(1, 41):  # 10 s at 4 Hz each
        t = k * 0.25
        fleet.apply(1, scout.position(t, 0.0, 0.0, 30.0))
        fleet.apply(2, tanker.position(t, 100.0, 0.0, 120.0))
        legit = t
        if k % 4 == 0:
            for v in (scout, tanker):
                fleet.apply(v.sysid, v.heartbeat())
        if k % 10 == 0:  # a stranger with the scout's sysid: far away, 49 days ahead
            assert fleet.apply(1, scout.position(SPOOF_MS / 1000.0, 5000.0, 5000.0, 30.0)) is None
        assert fleet.t_s == legit
    assert fleet.clock_jumps_dropped == 4 and fleet.views[1].clock_jumps_dropped == 4
    assert abs(fleet.views[1].e_m) < 0.1  # the spoofed position was not taken
    assert fleet.link_changes() == []  # nobody lost: the heartbeats' ages are on the honest clock
    # interleaved with honest messages, spoofs never confirm one another
    for k in range(20):
        fleet.apply(1, scout.position(SPOOF_MS / 1000.0 - k, 5000.0, 5000.0, 30.0))
        fleet.apply(1, scout.position(legit, 0.0, 0.0, 30.0))
    assert fleet.t_s == legit and fleet.clock_jumps_dropped == 24
    # the tanker comes back after a 1000 s link cut: CLOCK_CONFIRM messages in a row, then its clock moves on
    t_back = legit + 1000.0
    assert 1000.0 > MAX_CLOCK_JUMP_S
    got = [fleet.apply(2, tanker.position(t_back + 0.25 * i, 100.0, 0.0, 120.0)) for i in range(CLOCK_CONFIRM + 1)]
    assert [g is not None for g in got] == [False] * (CLOCK_CONFIRM - 1) + [True, True]
    assert fleet.t_s == t_back + 0.25 * CLOCK_CONFIRM
    assert fleet.clock_jumps_dropped == 24 + CLOCK_CONFIRM - 1


def test_a_spoofed_time_boot_ms_does_not_end_a_real_mission(tmp_path, tcp_port, udp_port):
    py = sys.executable
    sitl = subprocess.Popen([py, "-m", "sitl", "--scenario", "test", "--speedup", "20", "--base-port", "0",
                             "--seed", "1", "--mavlink-out", f"udp:127.0.0.1:{udp_port}",
                             "--zenoh-connect", f"tcp/127.0.0.1:{tcp_port}"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    stop = threading.Event()
    sent = []

    def stranger():  # one GLOBAL_POSITION_INT a second, as the scout (sysid 1), 49 days ahead
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{udp_port}", source_system=1, source_component=1)
        while not stop.wait(1.0):
            conn.mav.global_position_int_send(SPOOF_MS, 0, 0, 0, 0, 0, 0, 0, 0)
            sent.append(1)
        conn.close()

    th = threading.Thread(target=stranger, daemon=True)
    try:
        assert "SITL ready" in sitl.stdout.readline()
        th.start()
        r = subprocess.run([py, "-m", "mission.ground_station", "--mavlink", f"udpin:127.0.0.1:{udp_port}",
                            "--scenario", "test", "--seed", "1", "--policy", "myopic", "--max-sim-time", "120",
                            "--log-dir", str(tmp_path), "--zenoh-listen", f"tcp/127.0.0.1:{tcp_port}",
                            "--summary-json", str(tmp_path / "s.json")],
                           capture_output=True, text=True, timeout=180)
    finally:
        stop.set()
        th.join(5)
        sitl.send_signal(signal.SIGINT)
        sitl.communicate(timeout=30)
    assert r.returncode == 0, r.stderr[-1500:]
    s = json.loads((tmp_path / "s.json").read_text())
    assert len(sent) >= 3
    # not 4,294,967 s. The SITL here runs free at 20x, not in lockstep: the mission's last loop
    # turn can come late in wall time on a loaded machine (measured in a fresh-clone CI run next
    # to a training job: 148.5 s, 1.4 wall s late), so the bound is on the claim, not the pace.
    assert s["reason"] == "max sim time" and 120.0 <= s["t"] < 300.0
    assert s["clock_jumps_dropped"] >= 1
