"""The ground station CLI: clear errors for bad input, a clean stop on Ctrl-C with the SITL child."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time

import pytest
from mcap.reader import make_reader

from mission.ground_station import run_id_for

PY = sys.executable


def _gs(*args, timeout=60):
    return subprocess.run([PY, "-m", "mission.ground_station", *args], capture_output=True, text=True,
                          timeout=timeout)


#: Runs the ground station with every simulator module made unimportable, and lists at exit any
#: simulator module that got loaded anyway (a caught ImportError must not hide one).
_NO_SIMULATOR = """
import atexit, runpy, sys
SIM = ("sitl", "models.world", "policy.env", "policy.discrete_event")
def _is_sim(name):
    return any(name == s or name.startswith(s + ".") for s in SIM)
class NoSimulator:
    def find_spec(self, name, path=None, target=None):
        if _is_sim(name):
            raise ImportError(f"the ground station imported simulator module {name}")
sys.meta_path.insert(0, NoSimulator())
atexit.register(lambda: print("SIM-MODULES " + ",".join(sorted(m for m in sys.modules if _is_sim(m))),
                              file=sys.stderr))
sys.argv = ["mission.ground_station", *sys.argv[1:]]
runpy.run_module("mission.ground_station", run_name="__main__", alter_sys=True)
"""


def _gs_without_simulator(*args, timeout=60):
    return subprocess.run([PY, "-c", _NO_SIMULATOR, *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("args, needle", [
    (["--sitl", "--scenario", "no_such_scenario"], "no_such_scenario"),
    (["--sitl", "--scenario", "test", "--policy", "egreedy:3"], "egreedy"),
    (["--sitl", "--scenario", "test", "--policy", "/nonexistent/ckpt.pt"], "ckpt.pt"),
    (["--scenario", "test", "--mavlink", "udp:localhost:notaport"], "notaport"),
    (["--scenario", "test", "--forward", "udp:nohost"], "nohost"),
    (["--sitl", "--scenario", "test", "--max-sim-time", "-5"], "max-sim-time"),
])
def test_bad_input_is_one_clear_line_and_exit_2(args, needle, tmp_path):
    r = _gs(*args, "--log-dir", str(tmp_path))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and needle in r.stderr
    assert len(r.stderr.strip().splitlines()) <= 2  # (a warning may precede the error)


def test_busy_zenoh_endpoint_is_a_clear_error(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = _gs("--sitl", "--scenario", "test", "--policy", "myopic", "--log-dir", str(tmp_path),
                "--zenoh-listen", f"tcp/127.0.0.1:{port}")
    assert r.returncode == 2 and "Traceback" not in r.stderr and "Zenoh" in r.stderr


def test_zenoh_port_0_resolves_to_the_bound_port_so_truth_arrives(tmp_path):
    """``--zenoh-listen tcp/127.0.0.1:0``: the SITL child is told the real port, so the referee's
    truth reaches the recorder (it was told port 0 and no truth arrived)."""
    summary = tmp_path / "s.json"
    r = _gs("--sitl", "--scenario", "test", "--policy", "myopic", "--log-dir", str(tmp_path), "--max-sim-time", "40",
            "--zenoh-listen", "tcp/127.0.0.1:0", "--summary-json", str(summary), timeout=120)
    assert r.returncode == 0, r.stderr
    assert json.loads(summary.read_text())["truth_samples"] > 0


def test_bad_zenoh_host_with_port_0_is_a_clear_error(tmp_path):
    r = _gs("--sitl", "--scenario", "test", "--policy", "myopic", "--log-dir", str(tmp_path),
            "--zenoh-listen", "tcp/no.such.host.invalid:0")
    assert r.returncode == 2 and "Traceback" not in r.stderr and "Zenoh" in r.stderr


def test_run_id_carries_scenario_policy_seed_and_time():
    import datetime as dt

    when = dt.datetime(2026, 1, 2, 3, 4, 5, tzinfo=dt.UTC)
    assert run_id_for("demo", "egreedy:0.8", 7, when) == "demo-egreedy-0.8-s7-20260102T030405Z"


def _flying_ground_station(tmp_path, tcp_port) -> tuple[subprocess.Popen, str]:
    """A ``--sitl`` ground station on the ``test`` scenario, once its mission is flying; and its first line."""
    p = subprocess.Popen([PY, "-m", "mission.ground_station", "--sitl", "--scenario", "test", "--policy", "myopic",
                          "--speedup", "5", "--log-dir", str(tmp_path), "--zenoh-listen", f"tcp/127.0.0.1:{tcp_port}"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = p.stdout.readline()
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # wait until the mission is flying
        line = p.stdout.readline()
        if "1:GUIDED" in line or "1:LOITER" in line:
            break
    return p, first


def _assert_stopped_cleanly(tmp_path, reason: str) -> None:
    """The SITL child stopped cleanly and the log is complete, its last summary saying ``reason``."""
    (run_dir,) = tmp_path.iterdir()
    assert "SITL done" in (run_dir / "sitl.log").read_text()  # the child stopped cleanly
    (mcap_path,) = run_dir.glob("*.mcap")
    with open(mcap_path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        summaries = [json.loads(m.data) for _, ch, m in reader.iter_messages(topics=["/summary"])]
    assert summaries and summaries[-1]["reason"] == reason and not summaries[-1]["finished"]


def test_ctrl_c_stops_the_sitl_child_and_leaves_a_complete_log(tmp_path, tcp_port):
    p, first = _flying_ground_station(tmp_path, tcp_port)
    assert first.startswith("run ")
    p.send_signal(signal.SIGINT)
    # The claim is a clean stop with a complete log, not its speed: under a loaded 2-core machine
    # the shutdown (SITL child, Zenoh, MCAP close) once took over 30 s.
    out, err = p.communicate(timeout=90)
    assert p.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in out
    _assert_stopped_cleanly(tmp_path, "interrupted")


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_sigterm_stops_as_cleanly_as_ctrl_c_even_when_repeated(tmp_path, tcp_port):
    """``kill``/``systemctl stop``/``docker stop`` send SIGTERM: the same clean stop as a Ctrl-C (the
    SITL child stopped, the log closed with its summary), exit 143. A second SIGTERM during the
    cleanup (as a supervisor may send) does not cut it short."""
    p, _ = _flying_ground_station(tmp_path, tcp_port)
    p.send_signal(signal.SIGTERM)
    time.sleep(0.3)
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=90)
    assert p.returncode == 143, err
    assert "Traceback" not in err and "terminated (SIGTERM)" in out
    _assert_stopped_cleanly(tmp_path, "terminated (SIGTERM)")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="watches /proc/PID/maps")
def test_ctrl_c_while_the_ground_station_is_still_importing_ends_quietly(tmp_path, tcp_port):
    """A Ctrl-C in the first seconds, while torch and the rest load, is answered like one later:
    exit 130 and one line, no traceback. The signal goes the moment torch's library is mapped, so
    it lands inside the module's imports (not before them, not after)."""
    from pathlib import Path

    p = subprocess.Popen([PY, "-m", "mission.ground_station", "--sitl", "--scenario", "test",
                          "--log-dir", str(tmp_path), "--zenoh-listen", f"tcp/127.0.0.1:{tcp_port}"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    maps = Path(f"/proc/{p.pid}/maps")
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline and p.poll() is None and "libtorch" not in maps.read_text():
            time.sleep(0.002)
        assert p.poll() is None, "the ground station ended before torch loaded"
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err
    assert "Traceback" not in err and "interrupted while starting" in err, err
    assert not any(tmp_path.iterdir())  # nothing was started, so nothing to clean up


def _outside_sitl(speedup: str, *extra: str):
    """``python -m sitl --scenario test`` started by someone else, sending MAVLink to a free UDP port."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        udp = s.getsockname()[1]
    sitl = subprocess.Popen([PY, "-m", "sitl", "--scenario", "test", "--speedup", speedup, "--base-port", "0",
                             "--mavlink-out", f"udp:127.0.0.1:{udp}", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    return sitl, udp


def test_mavlink_url_flies_vehicles_that_are_already_up(tmp_path, tcp_port):
    """Without --sitl: the SITL is started by someone else; we join with --mavlink and fly, with
    the shipped learned policy and no simulator module importable in the ground station."""
    # A free-running SITL's clock runs while the ground station starts (imports, policy load): at 20x
    # a loaded CI machine once let it reach t = 373 s before we joined, past --max-sim-time. At 4x
    # the join happens early enough that the team is still to fly most of the 240 s.
    sitl, udp = _outside_sitl("4", "--zenoh-connect", f"tcp/127.0.0.1:{tcp_port}")
    try:
        assert "SITL ready" in sitl.stdout.readline()
        r = _gs_without_simulator("--mavlink", f"udpin:127.0.0.1:{udp}", "--scenario", "test", "--policy", "sartsa",
                "--max-sim-time", "240", "--log-dir", str(tmp_path), "--zenoh-listen", f"tcp/127.0.0.1:{tcp_port}",
                "--summary-json", str(tmp_path / "s.json"), timeout=150)
    finally:
        sitl.send_signal(signal.SIGINT)
        sitl.wait(20)
    assert r.returncode == 0, r.stderr[-1500:]
    assert "SIM-MODULES \n" in r.stderr or r.stderr.rstrip().endswith("SIM-MODULES"), r.stderr[-800:]
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["reason"] in ("max sim time",) or s["reason"].startswith("all fires out")
    assert s["decisions"] >= 2 and s["t"] >= 240.0


@pytest.mark.slow
def test_without_any_truth_the_team_finishes_on_its_own_belief(tmp_path, tcp_port):
    """SITL without a referee channel: nothing to score, but the mission still ends because the
    team's own picture (no track left after a full sweep) says every fire is out, and the SITL's
    own count agrees."""
    sitl, udp = _outside_sitl("30", "--no-zenoh")
    try:
        assert "SITL ready" in sitl.stdout.readline()
        r = _gs("--mavlink", f"udpin:127.0.0.1:{udp}", "--scenario", "test", "--policy", "myopic",
                "--max-sim-time", "1700", "--log-dir", str(tmp_path), "--zenoh-listen", f"tcp/127.0.0.1:{tcp_port}",
                "--summary-json", str(tmp_path / "s.json"), timeout=200)
    finally:
        sitl.send_signal(signal.SIGINT)
        rest = sitl.communicate(timeout=30)[0]
    assert r.returncode == 0, r.stderr[-1500:]
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["reason"] == "all fires out (team's belief)" and s["truth_samples"] == 0
    done = json.loads(rest.split("SITL done: ", 1)[1].splitlines()[0])
    assert done["fires_out"] == done["fires_born"] == 2
