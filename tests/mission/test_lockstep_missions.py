"""Whole `test` missions in lockstep (real JSBSim SITL child, MAVLink over UDP, Zenoh, MCAP): the
result does not depend on the pace, and two runs with the same seed are the same.

Compared: the summary (``--summary-json``) and every record of the MCAP log except the raw
MAVLink topics, each without :data:`mission.lockstep.WALL_CLOCK_FIELDS` (decision latencies and
their percentiles measure the machine, not the mission). ``/mavlink/*`` holds the link itself,
which also carries the ground station's 1 Hz wall-clock GCS heartbeats and the order in which the
vehicles' answers to commands sent from several threads arrived; the mission does not read the
former and handles the latter in the lockstep gate's order (tests/mission/test_lockstep.py).

Default suite: two max-speed runs cut at 300 s of sim time (a first sortie and its drop), and
8x against max cut at 80 s; one more 300 s run with ``--during-service hold`` against the first
(the scout after its hand-over: free by default, as in the learning environment). Slow: the full
mission at 1x, 20x and max.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

from mission.lockstep import without_wall_clock

PY = sys.executable
pytestmark = pytest.mark.timeout(900)


def _summary_and_records(out: Path) -> tuple[dict, dict[str, list]]:
    """The run's summary and its MCAP records by topic, without wall-clock fields (no raw /mavlink/*)."""
    summary = json.loads((out / "summary.json").read_text())
    (path,) = out.glob("*/*.mcap")
    records: dict[str, list] = {}
    with open(path, "rb") as f:
        for _, ch, m in make_reader(f).iter_messages(log_time_order=False):
            if not ch.topic.startswith("/mavlink/"):
                records.setdefault(ch.topic, []).append(without_wall_clock(json.loads(m.data)))
    return summary, records


def _free_tcp() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _fly(tmp: Path, name: str, speedup: str, *extra: str, timeout: float = 300) -> tuple[dict, dict]:
    out = tmp / name
    cmd = [PY, "-m", "mission.ground_station", "--sitl", "--scenario", "test", "--seed", "1", "--speedup", speedup,
           "--log-dir", str(out), "--zenoh-listen", f"tcp/127.0.0.1:{_free_tcp()}",
           "--summary-json", str(out / "summary.json"), *extra]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "Traceback" not in r.stderr and "warning" not in r.stderr, r.stderr[-2000:]
    return _summary_and_records(out)


def _assert_same(a: tuple[dict, dict], b: tuple[dict, dict]) -> None:
    (sa, ra), (sb, rb) = a, b
    assert without_wall_clock(sa) == without_wall_clock(sb)
    assert sorted(ra) == sorted(rb)
    for topic in ra:
        assert ra[topic] == rb[topic], topic


def _sane(summary: dict, records: dict, t_s: float) -> None:
    """A run that did something: lockstep on, no wait timed out, decisions made and logged."""
    lock = summary["lockstep"]
    assert lock["truth_late"] == 0 and lock["commands_late"] == 0
    assert lock["batches"] >= round(t_s / 0.1)
    assert summary["t"] == pytest.approx(t_s, abs=0.2)
    assert summary["decisions"] >= 3 and len(records["/decision"]) >= 3
    assert records["/truth/fires"] and records["/tracks"]


@pytest.fixture(scope="module")
def max300(tmp_path_factory):
    """One max-speed run cut at 300 s (default ``--during-service``, explore), read by two tests."""
    return _fly(tmp_path_factory.mktemp("lockstep300"), "a", "max", "--max-sim-time", "300")


def test_two_max_speed_runs_with_the_same_seed_are_identical(tmp_path, max300):
    a = max300
    b = _fly(tmp_path, "b", "max", "--max-sim-time", "300")
    _sane(*a, 300.0)
    assert a[0]["sorties"] >= 1 and a[0]["drops"] >= 1 and a[0]["time_to_find_all_s"] is not None
    _assert_same(a, b)


def _after_handover(records: dict) -> list[tuple[dict, dict, list[dict]]]:
    """Per dispatch of the run: (its "dispatch" decision, its task's "done" record or None, the
    dispatching scout's "choose" decisions after it, in order)."""
    decisions = records["/decision"]
    out = []
    for d in (d for d in decisions if d["stage"] == "dispatch" and d["tanker"] is not None):
        task = [p for p in records[f"/tasks/{d['tanker']}"] if p["dispatched_t"] == d["t"]]
        done = next((p for p in task if p["status"] == "done"), None)
        later = [c for c in decisions if c["stage"] == "choose" and c["scout"] == d["scout"] and c["t"] >= d["t"]
                 and decisions.index(c) > decisions.index(d)]
        out.append((d, done, later))
    return out


def test_the_scout_is_free_after_its_hand_over_by_default_and_held_with_during_service_hold(tmp_path, max300):
    """Explore (default, the learning environment's ``--during-service``): the scout that handed a
    fire over makes its next choice at the hand-over, before the sortie's first drop and long
    before its T_UB has elapsed. Hold: no choice while the tanker serves; the next one only after
    the sortie is done and the scout has observed the fire once more (``observe_time_s``)."""
    from contracts.scenario import load_scenario

    observe_s = load_scenario("test").scouts.observe_time_s
    explore, hold = max300, _fly(tmp_path, "hold", "max", "--max-sim-time", "300", "--during-service", "hold")
    assert explore[0]["during_service"] == "explore" and hold[0]["during_service"] == "hold"
    _sane(*hold, 300.0)
    # the same mission up to the first hand-over: the choice is the only difference
    n = next(i for i, d in enumerate(explore[1]["/decision"]) if d["stage"] == "dispatch") + 1
    assert hold[1]["/decision"][:n] == explore[1]["/decision"][:n]
    runs = {name: _after_handover(rec) for name, (_, rec) in (("explore", explore), ("hold", hold))}
    assert runs["explore"] and runs["hold"]
    for d, _done, later in runs["explore"]:
        assert later, d  # it was given a new task
        assert later[0]["t"] == d["t"] < d["t"] + d["t_ub_s"]  # at the hand-over itself
    d, done, later = runs["explore"][0]
    assert done is not None and later[0]["t"] < done["t"]  # before the tanker had served the fire
    for d, done, later in runs["hold"]:
        assert done is not None, d  # the first sortie ends inside 300 s
        assert all(c["t"] >= done["t"] + observe_s for c in later), (d, done, later)
    d, done, later = runs["hold"][0]
    assert later and later[0]["t"] >= d["t"] + d["t_ub_s"]  # on this seed: after the T_UB, too


@pytest.fixture(scope="module")
def max80(tmp_path_factory):
    """One max-speed run cut at 80 s, the reference of the next two tests."""
    return _fly(tmp_path_factory.mktemp("lockstep"), "max", "max", "--max-sim-time", "80")


def test_max_speed_gives_the_same_mission_as_8x(tmp_path, max80):
    fast = max80
    slow = _fly(tmp_path, "x8", "8", "--max-sim-time", "80")
    _sane(*fast, 80.0)
    _assert_same(fast, slow)


@pytest.mark.slow
def test_full_mission_is_the_same_at_1x_20x_and_max(tmp_path):
    runs = {sp: _fly(tmp_path, f"x{sp}", sp, timeout=1800) for sp in ("max", "20", "1")}
    s = runs["max"][0]
    assert s["finished"] and s["reason"].startswith("all fires out") and s["fires_out"] == s["fires_total"] == 2
    _sane(*runs["max"], s["t"])
    _assert_same(runs["max"], runs["20"])
    _assert_same(runs["max"], runs["1"])


def test_outside_lockstep_sitl_started_first_flies_the_same_mission(tmp_path, max80):
    """``python -m sitl --lockstep`` started by someone else (it waits at t = 0, re-sending its
    markers), then the ground station with ``--mavlink ... --lockstep``: the same mission as
    with ``--sitl``."""
    ref = max80
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        udp = s.getsockname()[1]
    zport = _free_tcp()
    sitl = subprocess.Popen([PY, "-m", "sitl", "--scenario", "test", "--seed", "1", "--speedup", "max", "--lockstep",
                             "--base-port", "0", "--mavlink-out", f"udp:127.0.0.1:{udp}",
                             "--zenoh-connect", f"tcp/127.0.0.1:{zport}"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert "SITL ready" in sitl.stdout.readline()
        out = tmp_path / "outside"
        r = subprocess.run([PY, "-m", "mission.ground_station", "--mavlink", f"udpin:127.0.0.1:{udp}", "--lockstep",
                            "--scenario", "test", "--seed", "1", "--max-sim-time", "80", "--log-dir", str(out),
                            "--zenoh-listen", f"tcp/127.0.0.1:{zport}", "--summary-json", str(out / "summary.json")],
                           capture_output=True, text=True, timeout=300)
    finally:
        sitl.send_signal(2)
        rest = sitl.communicate(timeout=30)[0]
    assert r.returncode == 0, r.stderr[-2000:]
    done = json.loads(rest.split("SITL done: ", 1)[1].splitlines()[0])
    assert done["lockstep"]["timed_out"] is False and done["lockstep"]["quanta"] >= 800
    assert done["sim_time_s"] <= 80.0 + 0.1  # it never ran ahead of the ground station
    _assert_same(ref, _summary_and_records(out))


def test_lockstep_ground_station_against_a_free_running_sitl_is_one_clear_error(tmp_path):
    """``--lockstep`` here but not on the outside SITL: a start error naming the fix, exit 1, no hang."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        udp = s.getsockname()[1]
    sitl = subprocess.Popen([PY, "-m", "sitl", "--scenario", "test", "--speedup", "1", "--base-port", "0",
                             "--no-zenoh", "--mavlink-out", f"udp:127.0.0.1:{udp}"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert "SITL ready" in sitl.stdout.readline()
        r = subprocess.run([PY, "-m", "mission.ground_station", "--mavlink", f"udpin:127.0.0.1:{udp}", "--lockstep",
                            "--scenario", "test", "--log-dir", str(tmp_path), "--zenoh-listen",
                            f"tcp/127.0.0.1:{_free_tcp()}"], capture_output=True, text=True, timeout=120)
    finally:
        sitl.send_signal(2)
        sitl.communicate(timeout=30)
    assert r.returncode == 1
    assert "no LOCKSTEP markers: start the SITL with --lockstep" in r.stderr
    assert "Traceback" not in r.stderr
