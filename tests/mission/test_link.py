"""The fleet link against scripted pymavlink vehicles over real UDP."""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav
from scripted_vehicle import ScriptedVehicle

from contracts.links import LinkUrlError, parse_link_url
from contracts.vehicle import DROP_SERVO_CHANNEL, DROP_SERVO_PWM_RELEASE, MissionItem
from mission.link import CommandError, FleetLink, LinkError, MissionUploadError
from models.geo import LocalFrame

FRAME = LocalFrame(-35.0, 149.0, 584.0)


@pytest.fixture
def link():
    taps = []
    lk = FleetLink("udpin:127.0.0.1:0", FRAME, tap=lambda *a: taps.append(a), heartbeat_timeout_s=1.5)
    lk.taps = taps
    yield lk
    lk.close()


@pytest.fixture
def vehicles(link):
    made = []

    def make(**kw):
        v = ScriptedVehicle(link.local_port, **kw)
        made.append(v)
        return v

    yield make
    for v in made:
        v.close()


def test_discovers_two_vehicles_with_state_in_enu(link, vehicles):
    n_e, n_n = 100.0, -50.0
    lat, lon, _ = FRAME.to_latlon(n_e, n_n)
    vehicles(sysid=1, lat_deg=lat, lon_deg=lon)
    vehicles(sysid=2, mav_type=mav.MAV_TYPE_FIXED_WING)
    fleet = link.wait_vehicles(2, timeout_s=5)
    assert [p.sysid for p in fleet] == [1, 2]
    scout, tanker = fleet
    deadline = time.monotonic() + 3
    while scout.battery_pct < 0 and time.monotonic() < deadline:  # SYS_STATUS follows the position
        time.sleep(0.02)
    assert (scout.kind, tanker.kind) == ("scout", "tanker")
    assert scout.e_m == pytest.approx(n_e, abs=0.05) and scout.n_m == pytest.approx(n_n, abs=0.05)
    # GLOBAL_POSITION_INT vx is north, vy east (cm/s), vz down: ENU is (vy, vx, -vz)
    assert (scout.ve_m_s, scout.vn_m_s, scout.vu_m_s) == (2.0, 1.0, 0.5)
    assert scout.battery_pct == 87 and scout.heading_deg == 90.0
    assert scout.t_s > 0
    state = scout.state_dict()
    assert state["sysid"] == 1 and state["mode"] == "STABILIZE" and state["link_ok"]


def test_command_ack_with_retries_and_refusal(link, vehicles):
    v = vehicles(sysid=3, drop_first_commands=2, refuse_command=mav.MAV_CMD_NAV_TAKEOFF)
    (p,) = link.wait_vehicles(1, timeout_s=5)
    assert p.set_mode(4, timeout_s=0.3, retries=3) == mav.MAV_RESULT_ACCEPTED
    sent = [m for m in v.received if m.get_type() == "COMMAND_LONG"]
    assert len(sent) == 3  # two lost, the third acknowledged
    assert [m.confirmation for m in sent] == [0, 1, 2]  # MAVLink's retry counter
    deadline = time.monotonic() + 3
    while p.mode != "GUIDED" and time.monotonic() < deadline:
        time.sleep(0.05)
    assert p.mode == "GUIDED"
    with pytest.raises(CommandError) as err:
        p.takeoff(30.0, timeout_s=0.5)
    assert err.value.result == mav.MAV_RESULT_DENIED


def test_command_never_acknowledged_raises(link, vehicles):
    vehicles(sysid=4, drop_first_commands=100)
    (p,) = link.wait_vehicles(1, timeout_s=5)
    t0 = time.monotonic()
    with pytest.raises(CommandError) as err:
        p.arm(True, retries=2, timeout_s=0.2)
    assert err.value.result is None and time.monotonic() - t0 >= 0.55


def test_mission_upload_survives_lost_messages(link, vehicles):
    v = vehicles(sysid=5, mav_type=mav.MAV_TYPE_FIXED_WING, drop_first_mission_msgs=3)
    (p,) = link.wait_vehicles(1, timeout_s=5)
    items = [MissionItem(seq=0, command=16, frame=0, x=-350000000, y=1490000000)]
    for k in range(1, 6):
        lat, lon, _ = FRAME.to_latlon(50.0 * k, 10.0 * k)
        items.append(MissionItem(seq=len(items), command=16, x=int(lat * 1e7), y=int(lon * 1e7), z=120.0))
        items.append(MissionItem(seq=len(items), command=183, param1=DROP_SERVO_CHANNEL,
                                 param2=DROP_SERVO_PWM_RELEASE))
    p.upload_mission(items, timeout_s=0.3)
    assert [m.seq for m in v.mission] == list(range(len(items)))
    got = [(m.command, m.x, m.y, m.param1, m.param2) for m in v.mission]
    assert got == [(it.command, it.x, it.y, it.param1, it.param2) for it in items]
    assert link.counters["mission_retry"] >= 1


def test_mission_upload_times_out(link, vehicles):
    vehicles(sysid=6, drop_first_mission_msgs=1000)
    (p,) = link.wait_vehicles(1, timeout_s=5)
    with pytest.raises(MissionUploadError):
        p.upload_mission([MissionItem(seq=0, command=16)], retries=2, timeout_s=0.1)


def test_goto_sends_position_target_at_the_enu_point(link, vehicles):
    v = vehicles(sysid=7)
    (p,) = link.wait_vehicles(1, timeout_s=5)
    p.goto(120.0, 80.0, 40.0)
    deadline = time.monotonic() + 2
    while time.monotonic() < deadline and not any(m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT"
                                                   for m in v.received):
        time.sleep(0.02)
    (m,) = [m for m in v.received if m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT"]
    e, n, _ = FRAME.to_enu(m.lat_int * 1e-7, m.lon_int * 1e-7)
    assert (e, n, m.alt) == (pytest.approx(120.0, abs=0.02), pytest.approx(80.0, abs=0.02), 40.0)
    assert m.target_system == 7


def test_heartbeat_loss_detected_and_recovered(link, vehicles):
    v = vehicles(sysid=8)
    (p,) = link.wait_vehicles(1, timeout_s=5)
    assert p.link_ok
    v.silent = True
    deadline = time.monotonic() + 5
    while p.link_ok and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not p.link_ok and link.counters["heartbeat_lost"] == 1
    v.silent = False
    deadline = time.monotonic() + 3
    while not p.link_ok and time.monotonic() < deadline:
        time.sleep(0.05)
    assert p.link_ok


def test_taps_see_both_directions_and_gcs_heartbeats_reach_vehicles(link, vehicles):
    v = vehicles(sysid=9)
    (p,) = link.wait_vehicles(1, timeout_s=5)
    p.set_message_rate(mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 5.0)
    time.sleep(1.2)
    ins = [a for a in link.taps if a[0] == "in"]
    outs = [a for a in link.taps if a[0] == "out"]
    assert {a[2].get_type() for a in ins} >= {"HEARTBEAT", "GLOBAL_POSITION_INT", "COMMAND_ACK"}
    assert {a[2].get_type() for a in outs} >= {"COMMAND_LONG", "HEARTBEAT"}
    assert any(m.get_type() == "HEARTBEAT" and m.type == mav.MAV_TYPE_GCS for m in v.received)
    # the bytes tapped are the wire bytes: they parse back into the same message
    parser = mav.MAVLink(None)
    for _, _, msg, raw, _ in outs[:5]:
        (back,) = parser.parse_buffer(raw)
        assert back.get_type() == msg.get_type()


def test_forward_mirrors_vehicle_traffic_and_routes_replies(link, vehicles):
    v = vehicles(sysid=10)
    link.wait_vehicles(1, timeout_s=5)
    watcher = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    watcher.bind(("127.0.0.1", 0))
    watcher.settimeout(2.0)
    link.add_forward(f"udp:127.0.0.1:{watcher.getsockname()[1]}")
    data, addr = watcher.recvfrom(65536)
    parser = mav.MAVLink(None)
    msgs = parser.parse_buffer(data)
    assert msgs and msgs[0].get_srcSystem() == 10
    # a command from the watching station (sysid 255, compid 230 as MAVProxy) reaches the vehicle
    other = mav.MAVLink(None, 255, 230)
    cmd = other.command_long_encode(10, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 5, 0, 0, 0, 0, 0)
    watcher.sendto(cmd.pack(other), addr)
    deadline = time.monotonic() + 2
    while v.custom_mode != 5 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert v.custom_mode == 5
    watcher.close()


def test_bad_datagrams_are_counted_not_fatal(link, vehicles):
    vehicles(sysid=11)
    link.wait_vehicles(1, timeout_s=5)
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for payload in (b"\xfd\x09garbage", b"\x00" * 40, bytes(range(256))):
        junk.sendto(payload, ("127.0.0.1", link.local_port))
    junk.close()
    time.sleep(0.3)
    assert link.counters["bad_packet"] >= 1
    n = link.vehicles[11].n_heartbeats
    time.sleep(0.6)
    assert link.vehicles[11].n_heartbeats > n  # still receiving


@pytest.mark.parametrize("url", ["udp:host", "udp:1.2.3.4:notaport", "udp:1.2.3.4:70000"])
def test_bad_urls_raise_link_error(url):
    with pytest.raises(LinkUrlError):
        parse_link_url(url)
    with pytest.raises(LinkError):
        FleetLink(url, FRAME)
