"""mission.analyze on a log the real ground station wrote while flying the `test` scenario in the SITL.

``python -m mission.ground_station --sitl`` flies JSBSim vehicles over MAVLink; its recorder writes
the log. The report's numbers are checked against an independent recomputation from the raw
messages (tests/mission/test_analyze.py: mcap's reader, pandas, truth-snapshot brute force) and,
where the definitions coincide, against the SUMMARY the ground station computed online. The
default suite analyses the session's whole `test` mission (``mission_run``, tests/mission/conftest.py,
also checked by test_ground_station_e2e.py) instead of flying its own; the slow test flies another
one (seed 2).
"""

from __future__ import annotations

import importlib.util
import json
import math
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader
from test_analyze import (
    _cut_copy,
    assert_not_blank,
    assert_summary_matches,
    md_tables,
    raw_records,
    reference,
)

from contracts.scenario import load_scenario
from mission.analyze.__main__ import main as analyze_main

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.skipif(importlib.util.find_spec("mission.ground_station") is None,
                                reason="the ground station (mission.ground_station) is not there yet")

#: SUMMARY fields that mean the same thing as the analysis' own (mission/score.py vs metrics.py).
SAME_DEFINITION = ["fires_total", "fires_out", "time_to_find_all_s", "time_to_extinguish_all_s", "discounted_reward",
                   "sorties", "drops", "t_ub_coverage", "drop_accuracy", "decision_latency_p50_ms",
                   "decision_latency_p99_ms"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def fly(log_dir: Path, max_sim_time_s: float | None, seed: int = 1) -> Path:
    cmd = [sys.executable, "-m", "mission.ground_station", "--sitl", "--scenario", "test", "--policy", "myopic",
           "--seed", str(seed), "--speedup", "30", "--log-dir", str(log_dir),
           "--zenoh-listen", f"tcp/127.0.0.1:{_free_port()}"]
    if max_sim_time_s is not None:
        cmd += ["--max-sim-time", str(max_sim_time_s)]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    (run_dir,) = [p for p in log_dir.iterdir() if p.is_dir()]
    return run_dir


def check_flight_report(run_dir: Path, out: Path) -> dict:
    assert analyze_main([str(run_dir), "--out", str(out), "--csv", "--no-progress"]) == 0
    (mcap_path,) = run_dir.glob("*.mcap")
    sc = load_scenario(run_dir / "scenario.toml")
    recs = raw_records(mcap_path)
    assert recs.get("/truth/fires") and recs.get("/vehicle/1/state"), "the flight recorded no truth or states"
    ref = reference(recs, sc, truth_from="snapshots")
    text = (out / "report.md").read_text()
    assert_summary_matches(text, ref)
    for p in (out / "figures").glob("*.png"):
        assert_not_blank(p)
    m = json.loads((out / "metrics.json").read_text())["metrics"]
    summary = recs["/summary"][-1][1]
    for k in SAME_DEFINITION:
        a, b = m[k], summary.get(k)
        assert (a is None) == (b is None) and (a is None or math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9)), \
            f"{k}: analysis {a} vs ground station summary {b}"
    rows = {r[0]: r[3] for r in md_tables(text)["Summary"][1:]}
    assert rows["sorties"] == str(summary["sorties"])  # the recorded value is shown beside ours
    return ref


def test_flight_report_equals_recomputation_and_the_ground_stations_summary(tmp_path, mission_run):
    run_dir = mission_run["dir"]  # a whole mission: past the first drop (about 290 s)
    ref = check_flight_report(run_dir, tmp_path / "report")
    assert ref["decisions"] > 0 and ref["sorties"] > 0
    # A copy cut mid-chunk of the real recorder's file: reported as truncated, numbers over what remains.
    (mcap_path,) = run_dir.glob("*.mcap")
    with open(mcap_path, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    k = len(chunks) * 2 // 3
    bad = _cut_copy(mcap_path, tmp_path / "cut", chunks[k].chunk_start_offset + chunks[k].chunk_length // 2)
    out = tmp_path / "cut-report"
    assert analyze_main([str(bad.parent), "--out", str(out), "--no-progress"]) == 0
    meta = json.loads((out / "metrics.json").read_text())
    end = meta["last_log_time_s"]
    assert meta["truncated"] and end < ref["end_t_s"]
    text = (out / "report.md").read_text()
    assert "Truncated log" in text
    sc = load_scenario(run_dir / "scenario.toml")
    assert_summary_matches(text, reference(raw_records(mcap_path, t_max=end), sc, truth_from="snapshots"))


@pytest.mark.slow
def test_full_flight_report(tmp_path):
    run_dir = fly(tmp_path / "logs", max_sim_time_s=None, seed=2)
    ref = check_flight_report(run_dir, tmp_path / "report")
    assert ref["sorties"] > 0
