"""A whole `test` mission: real SITL (JSBSim), MAVLink over UDP, Zenoh, MCAP; checked from outside.

One session-scoped run (``mission_run`` in tests/mission/conftest.py, shared with
test_analyze_flight.py) of ``python -m mission.ground_station --sitl --scenario test`` with
* an outside Zenoh subscriber (``python -m mission.listen``, another process),
* a watching ground station on ``--forward`` (a UDP socket here, parsing with pymavlink),
then the summary, the MCAP (read back by the mcap library), the SITL's own link counters and a
replay of the recorded MAVLink input through a fresh core without any truth.
"""

from __future__ import annotations

import base64
import json
import re
from collections import Counter
from pathlib import Path

from mcap.reader import make_reader

from contracts import topics
from contracts.dialect import mavlink
from contracts.scenario import load_scenario
from mission.actuator import RecordingActuator
from mission.mission_loop import MissionLoop
from mission.planning import PlannerBridge
from policy import load_policy


def _read_mcap(run_dir: Path):
    (path,) = run_dir.glob("*.mcap")
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        msgs = [(ch.topic, sc.name if sc else None, sc.encoding if sc else None, json.loads(m.data))
                for sc, ch, m in reader.iter_messages(log_time_order=False)]
    return summary, msgs


def test_mission_flies_to_the_end_with_a_sane_summary(mission_run):
    r = mission_run
    assert r["rc"] == 0, r["stderr"][-2000:]
    assert "Traceback" not in r["stderr"]
    s = json.loads((r["tmp"] / "summary.json").read_text())
    assert s["finished"] and s["reason"].startswith("all fires out")
    assert s["fires_total"] == 2 and s["fires_out"] == 2
    assert 0 < s["time_to_find_all_s"] <= s["time_to_extinguish_all_s"] <= s["t"] + 1.0
    assert s["sorties"] >= 1 and s["drops"] >= 1
    assert 0.0 < s["discounted_reward"] <= 100.0
    assert 0.0 <= s["drop_accuracy"] <= 1.0
    assert s["decision_latency_p50_ms"] <= s["decision_latency_p99_ms"]
    assert "mission summary" in r["stdout"] and "time to extinguish all" in r["stdout"]
    assert (r["dir"] / "scenario.toml").is_file()
    assert load_scenario(r["dir"] / "scenario.toml") == load_scenario("test")
    assert re.fullmatch(r"test-myopic-s1-\d{8}T\d{6}Z", r["dir"].name)


def test_mcap_has_summary_location_fix_per_vehicle_and_all_topics(mission_run):
    summary, msgs = _read_mcap(mission_run["dir"])
    assert summary is not None and summary.statistics.message_count == len(msgs)
    assert summary.chunk_indexes
    by_topic = Counter(t for t, *_ in msgs)
    fixes = {t for t, name, enc, _ in msgs if name == "foxglove.LocationFix" and enc == "jsonschema"}
    assert fixes == {topics.topic_location(1), topics.topic_location(2)}
    for t in (topics.TOPIC_TRACKS, topics.TOPIC_DECISION, topics.topic_tasks(2), topics.TOPIC_SUMMARY,
              topics.TOPIC_TRUTH_FIRES, topics.TOPIC_TRUTH_EVENTS, topics.topic_vehicle_state(1),
              topics.topic_mavlink("in", 1), topics.topic_mavlink("out", 2)):
        assert by_topic[t] > 0, t
    # tracks carry covariances; decisions carry T_UB/TEB for dispatches; drops carry their point
    tracks = [p for t, _, _, p in msgs if t == topics.TOPIC_TRACKS and p["tracks"]]
    assert tracks and len(tracks[-1]["tracks"][0]["cov_en_m2"]) == 4
    dispatch = [p for t, _, _, p in msgs if t == topics.TOPIC_DECISION and p.get("tanker") is not None]
    assert dispatch and all(p["t_ub_s"] > 0 and len(p["teb"]) == p["n_points"] >= 1 for p in dispatch)
    drops = [p for t, _, _, p in msgs if t == topics.topic_tasks(2) and p["status"] == "drop"]
    assert drops and all({"drop_e_m", "drop_n_m", "heading_deg"} <= set(p) for p in drops)
    # vehicle state at >= 2 Hz per vehicle (sim time)
    s = json.loads((mission_run["tmp"] / "summary.json").read_text())
    for sysid in (1, 2):
        assert by_topic[topics.topic_vehicle_state(sysid)] >= 2.0 * (s["t"] - 30.0)


def test_mavlink_counts_match_both_ends(mission_run):
    """In: what the watching station got forwarded (every vehicle datagram). Out: what the SITL's
    vehicles counted as received (their own counters, printed at exit)."""
    _, msgs = _read_mcap(mission_run["dir"])
    rec_in, rec_out = Counter(), Counter()
    for t, _, _, p in msgs:
        if t.startswith("/mavlink/in/"):
            rec_in[(p["sysid"], p["type"])] += 1
        elif t.startswith("/mavlink/out/"):
            rec_out[p["sysid"]] += 1
    fwd = mission_run["forwarded"]
    assert sum(rec_in.values()) > 1000
    assert rec_in == fwd
    log = (mission_run["dir"] / "sitl.log").read_text()
    done = json.loads(log.split("SITL done: ", 1)[1].splitlines()[0])
    assert {int(k): v["rx_messages"] for k, v in done["links"].items()} == dict(rec_out)
    assert rec_in[(1, "FIRE_DETECTION")] > 0


def test_outside_subscriber_sees_every_key(mission_run):
    keys = Counter(json.loads(ln)["key"] for ln in mission_run["listen"] if ln.strip())
    want = [topics.key_vehicle_state(1), topics.key_vehicle_state(2), topics.KEY_TRACKS, topics.KEY_DECISION,
            topics.key_tasks(2), topics.KEY_SUMMARY, topics.KEY_TRUTH_FIRES, topics.KEY_TRUTH_EVENTS]
    missing = [k for k in want if keys[k] == 0]
    assert not missing, (missing, keys)
    summary = [json.loads(ln)["value"] for ln in mission_run["listen"] if '"firefight/summary"' in ln]
    assert summary[-1]["fires_out"] == 2


def test_decisions_replay_identically_without_truth(mission_run):
    """Feed the recorded vehicle messages (no truth at all) to a fresh core: same decisions."""
    _, msgs = _read_mcap(mission_run["dir"])
    sc = load_scenario(mission_run["dir"] / "scenario.toml")
    live = [p for t, _, _, p in msgs if t == topics.TOPIC_DECISION]
    replayed = []
    core = MissionLoop(sc, load_policy("myopic", sc), RecordingActuator(),
                       lambda k, p: replayed.append(p) if k == topics.KEY_DECISION else None,
                       seed=1, planner=PlannerBridge(sc))
    parser = mavlink.MAVLink(None)
    for t, _, _, p in msgs:
        if t.startswith("/mavlink/in/"):
            (m,) = parser.parse_buffer(base64.b64decode(p["raw_b64"]))
            core.feed(p["sysid"], m)
    def key(d):
        return (round(d["t"], 3), d["scout"], d["action"], d["track_id"], d["tanker"], d["n_points"], d["stage"])

    assert len(live) >= 3
    n = len(live)
    assert [key(d) for d in replayed[:n]] == [key(d) for d in live]


def test_tanker_whose_heartbeat_is_lost_gets_no_task_and_is_reported(mission_run):
    """Replay the recorded vehicle messages, but the tanker falls silent after its first sortie
    for 300 s of sim time: the core reports it lost ~HEARTBEAT_TIMEOUT_S after its last
    heartbeat, dispatches nothing to it while lost (the live run did), and reports it back."""
    from mission.vehicle_state import HEARTBEAT_TIMEOUT_S

    _, msgs = _read_mcap(mission_run["dir"])
    sc = load_scenario(mission_run["dir"] / "scenario.toml")
    live = [p for t, _, _, p in msgs if t == topics.TOPIC_DECISION and p.get("stage") == "dispatch"]
    tanker = next(p["tanker"] for p in live if p["tanker"] is not None)
    done = [p for t, _, _, p in msgs if t == topics.topic_tasks(tanker) and p["status"] == "done"]
    silent_from = done[0]["t"] + 1.0
    silent_to = silent_from + 300.0
    assert any(p["tanker"] == tanker and silent_from + HEARTBEAT_TIMEOUT_S + 1 < p["t"] < silent_to for p in live)
    out = []
    core = MissionLoop(sc, load_policy("myopic", sc), RecordingActuator(), lambda k, p: out.append((k, p)),
                       seed=1, planner=PlannerBridge(sc))
    parser = mavlink.MAVLink(None)
    for t, _, _, p in msgs:
        if t.startswith("/mavlink/in/"):
            (m,) = parser.parse_buffer(base64.b64decode(p["raw_b64"]))
            if p["sysid"] == tanker and silent_from <= core.t_s < silent_to:
                continue  # the tanker's radio is out
            core.feed(p["sysid"], m)
    links = [p for k, p in out if k == topics.KEY_LINK and p["sysid"] == tanker]
    assert [p["status"] for p in links][:2] == ["lost", "back"]
    lost_t, back_t = links[0]["t"], links[1]["t"]
    assert silent_from - 1.5 <= links[0]["since_t"] < silent_from  # its last heartbeat
    assert HEARTBEAT_TIMEOUT_S < lost_t - links[0]["since_t"] <= HEARTBEAT_TIMEOUT_S + 1.0
    assert silent_to <= back_t <= silent_to + 2.0
    replayed = [p for k, p in out if k == topics.KEY_DECISION and p.get("stage") == "dispatch"]
    assert not any(p["tanker"] == tanker for p in replayed if lost_t <= p["t"] < back_t)
    assert core.stats.links_lost >= 1
