"""``python -m sitl`` as a child process: errors, readiness, several ground stations, nobody
listening yet, garbage on a vehicle's port, clean shutdown on SIGINT/SIGTERM."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mavclient import Client, free_port

from contracts.dialect import mavlink as mav
from contracts.vehicle import CopterMode

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.timeout(120)


def _run(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "sitl", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.parametrize("args, needle", [
    (["--scenario", "no_such_scenario"], "no_such_scenario"),
    (["--mavlink-out", "tcp:127.0.0.1:5760"], "udp:HOST:PORT"),
    (["--mavlink-out", "udp:127.0.0.1:99999"], "1..65535"),
    (["--speedup", "fast"], "--speedup"),
    (["--base-port", "80"], "--base-port"),
    (["--zenoh-connect", "localhost7447"], "tcp/HOST:PORT"),
])
def test_bad_input_one_clear_message_no_traceback(args, needle):
    r = _run(*args)
    assert r.returncode == 2
    assert needle in r.stderr and "Traceback" not in r.stderr + r.stdout


def test_port_in_use_is_a_clear_error():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        taken = s.getsockname()[1]
        if not 1025 <= taken - 1 <= 65000:
            pytest.skip("OS chose a port outside the --base-port range")
        r = _run("--scenario", "test", "--base-port", str(taken - 1), "--no-zenoh")  # sysid 1 wants `taken`
    assert r.returncode == 2 and "--base-port 0" in r.stderr and "Traceback" not in r.stderr


def test_bad_scenario_field_names_the_field(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\n[scouts]\ncount = -1\n')
    r = _run("--scenario", str(bad))
    assert r.returncode == 2 and "count" in r.stderr and "Traceback" not in r.stderr


def test_max_sim_time_as_fast_as_it_goes():
    r = _run("--scenario", "test", "--speedup", "0.0", "--max-sim-time", "5", "--no-zenoh", "--base-port", "0",
             "--mavlink-out", f"udp:127.0.0.1:{free_port()}")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout.split("SITL done: ", 1)[1])
    assert summary["sim_time_s"] == pytest.approx(5.0) and summary["real_time_factor"] > 1.0


def _start(tmp_path, *extra):
    ready = tmp_path / "ready.json"
    proc = subprocess.Popen([sys.executable, "-m", "sitl", "--scenario", "test", "--base-port", "0", "--no-zenoh",
                             "--ready-file", str(ready), *extra], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    t_end = time.monotonic() + 60
    while not ready.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < t_end
        time.sleep(0.05)
    return proc, json.loads(ready.read_text())


def test_two_ground_stations_nobody_listening_first_then_sigint(tmp_path):
    p1, p2 = free_port(), free_port()
    proc, info = _start(tmp_path, "--speedup", "2", "--mavlink-out", f"udp:127.0.0.1:{p1}",
                        "--mavlink-out", f"udp:127.0.0.1:{p2}")
    try:
        assert [v["sysid"] for v in info["vehicles"]] == [1, 2]
        assert [v["kind"] for v in info["vehicles"]] == ["scout", "tanker"]
        time.sleep(1.5)  # the vehicles send into the void (ICMP port unreachable) for a while
        assert proc.poll() is None
        a, b = Client(p1), Client(p2, sysid=250)
        try:
            assert a.wait_heartbeat(1) and b.wait_heartbeat(1) and a.wait_heartbeat(2) and b.wait_heartbeat(2)
            # a reply goes to the one who asked, telemetry to both
            assert a.set_mode(1, CopterMode.GUIDED).result == mav.MAV_RESULT_ACCEPTED
            assert b.recv("HEARTBEAT", 3.0, src=1, cond=lambda m: m.custom_mode == CopterMode.GUIDED)
        finally:
            a.close()
            b.close()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert out.startswith("SITL ready") and "SITL done" in out and "Traceback" not in err
    summary = json.loads(out.split("SITL done: ", 1)[1])
    assert summary["links"]["1"]["rx_messages"] > 0
    assert summary["real_time_factor"] <= 2.05  # paced: never faster than --speedup 2 (slower only under load)


def test_garbage_on_a_vehicle_port_is_counted_and_the_scout_flies_on(tmp_path):
    port = free_port()
    proc, info = _start(tmp_path, "--speedup", "4", "--mavlink-out", f"udp:127.0.0.1:{port}")
    cl = Client(port)
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    scout_port = info["vehicles"][0]["port"]
    try:
        assert cl.wait_heartbeat(1)
        assert cl.set_mode(1, CopterMode.GUIDED).result == mav.MAV_RESULT_ACCEPTED
        assert cl.command(1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mav.MAV_RESULT_ACCEPTED
        assert cl.command(1, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 20.0).result == mav.MAV_RESULT_ACCEPTED
        n_junk = 0
        t_end = time.monotonic() + 20
        climbed = None
        while climbed is None and time.monotonic() < t_end:
            for blob in (b"\xfd\x30" + bytes(60), bytes(range(200)), b"\xfe" * 300, b"GET / HTTP/1.0\r\n\r\n"):
                junk.sendto(blob, ("127.0.0.1", scout_port))
                n_junk += 1
            climbed = cl.recv("GLOBAL_POSITION_INT", 0.05, src=1, cond=lambda m: m.relative_alt > 18_000)
        assert climbed is not None, "the scout stopped flying under garbage"
        st = cl.recv("STATUSTEXT", 15.0, src=1, cond=lambda m: "malformed" in m.text)
        assert st is not None
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
    finally:
        cl.close()
        junk.close()
        proc.kill()
    assert proc.returncode == 0
    summary = json.loads(out.split("SITL done: ", 1)[1])
    # every junk datagram counted (loopback UDP does not lose them at this rate)
    assert summary["links"]["1"]["rx_malformed"] >= 0.95 * n_junk
    assert "link sysid 1" in err and "rx_malformed" in err  # logged at exit
