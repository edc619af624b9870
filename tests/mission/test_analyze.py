"""mission.analyze on a recorded short mission: every reported number against an independent recomputation.

The log is written by the ground station's recorder (mission.recorder) from a scripted team over
a real FireWorld (tests/mission/synthlog.py). The reference numbers here are computed a second,
brute-force way: messages read back with mcap's own indexed reader, tables with pandas, fire
positions and drop hits from a fresh FireWorld that replays the recorded drops (the world's
retardant draws are keyed by spot and drop number, so the replay is exact), and, for the
complete log, the original world object itself.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.image import imread
from mcap.reader import make_reader
from synthlog import write_synthetic_run

from contracts import topics
from contracts.scenario import load_scenario
from mission.analyze.__main__ import main as analyze_main
from mission.analyze.metrics import METRICS, compute_metrics
from mission.logread import LogError, read_run
from models.world import DropFootprint, FireWorld

REPO = Path(__file__).resolve().parents[2]


# ---------------------------------------------------------------- independent reference
def raw_records(mcap_path: Path, t_max: float | None = None) -> dict[str, list[tuple[float, dict]]]:
    out: dict[str, list] = {}
    with open(mcap_path, "rb") as f:
        for _schema, channel, msg in make_reader(f).iter_messages(log_time_order=True):
            t = msg.log_time / 1e9
            if t_max is None or t <= t_max + 1e-12:
                out.setdefault(channel.topic, []).append((t, json.loads(msg.data)))
    return out


_COLUMNS = ["_t", "kind", "spot_id", "detail", "intensity_kw_m", "status", "tanker", "task_id", "points", "t_ub_s",
            "service_time_s", "drop_e_m", "drop_n_m", "heading_deg", "action", "latency_ms"]


def frame(recs: dict, prefix: str) -> pd.DataFrame:
    rows = [dict(p, _t=t) for topic, rs in recs.items() if topic.startswith(prefix) for t, p in rs]
    df = pd.DataFrame(rows, columns=None if rows else _COLUMNS)
    return df.sort_values("_t", kind="stable") if rows else df


def lam_max(c) -> float:
    a, b, d = c[0], 0.5 * (c[1] + c[2]), c[3]
    return (a + d) / 2 + math.sqrt(((a - d) / 2) ** 2 + b * b)


def _match_tracks(tracks, ids, xy, sc, found: set, errs: list) -> None:
    """Confirmed tracks near a true fire mark it found and add (error e, error n, std e, std n)."""
    for tr in tracks:
        if not tr["confirmed"] or not len(ids):
            continue
        dist = np.hypot(*(xy - [tr["e_m"], tr["n_m"]]).T)
        k = int(np.argmin(dist))
        if dist[k] <= max(sc.mission.teb_radius_m, 3 * math.sqrt(lam_max(tr["cov_en_m2"]))):
            found.add(int(ids[k]))
            c = tr["cov_en_m2"]
            errs.append((tr["e_m"] - xy[k, 0], tr["n_m"] - xy[k, 1], math.sqrt(c[0]), math.sqrt(c[3])))


def reference_reward(ev: pd.DataFrame, sc) -> float:
    """The paper's reward (docs/PAPER.md) from the truth event table, in closed form per spot:
    an initial spot is worth 100 I0 / sum(initial I0); the j-th child (0-based) spotted by p takes
    ``b(p) q^j (1 - q)``, q = 1 / (1 + f); a spot put out by retardant (detail "retardant") at t
    with n children by then earns ``b q^n gamma^t``; burn-outs earn nothing."""
    q, g = 1.0 / (1.0 + sc.fire.spotting_intensity_fraction), sc.mission.gamma_per_s
    ign = ev[ev.kind == "ignite"].drop_duplicates("spot_id")
    outs = ev[ev.kind == "out"].drop_duplicates("spot_id")
    parent = {int(s): int(d.split(":")[1]) if d.startswith("spotting:") else -1
              for s, d in zip(ign.spot_id, ign.detail)}
    born = dict(zip(ign.spot_id.astype(int), ign._t))
    i0 = {s: i for s, i, p in zip(ign.spot_id.astype(int), ign.intensity_kw_m, parent.values()) if p < 0}
    kids = {p: [s for s in parent if parent[s] == p] for p in set(parent.values())}  # in ignite order

    def b(s):
        p = parent[s]
        return 100 * i0[s] / sum(i0.values()) if p < 0 else b(p) * q ** kids[p].index(s) * (1 - q)
    return float(sum(b(s) * q ** sum(born[c] <= t for c in kids.get(s, [])) * g**t
                     for s, t, d in zip(outs.spot_id.astype(int), outs._t, outs.detail) if d == "retardant"))


def reference(recs: dict, sc, truth_from: str = "world") -> dict:
    """Every summary metric, recomputed without mission.analyze.

    ``truth_from="world"`` takes fire positions from a FireWorld replaying the recorded drops
    (exact for a scripted log, whose drops are the world's); ``"snapshots"`` from the recorded
    truth snapshots (a flown log: the SITL's own release differs from what the ground station saw).
    """
    ev = frame(recs, "/truth/events")
    ign = ev[ev.kind == "ignite"].drop_duplicates("spot_id")
    out = ev[ev.kind == "out"].drop_duplicates("spot_id")
    all_out = ev[ev.kind == "all_out"]
    m = {"fires_total": len(ign), "fires_out": len(out)}
    if len(all_out):
        m["time_to_extinguish_all_s"] = float(all_out._t.iloc[0])
    elif len(ign) and set(ign.spot_id) <= set(out.spot_id):
        m["time_to_extinguish_all_s"] = float(out._t.max())
    else:
        m["time_to_extinguish_all_s"] = None
    m["discounted_reward"] = reference_reward(ev, sc)
    tasks = frame(recs, "/tasks/")
    m["sorties"] = len(tasks[tasks.status != "planned"][["tanker", "task_id"]].drop_duplicates())
    done = tasks[tasks.status == "done"]
    m["tasks_done"] = len(done)
    m["t_ub_coverage"] = float((done.service_time_s <= done.t_ub_s).mean()) if len(done) else None
    first = tasks[tasks.status.isin(["uploaded", "flying"])].drop_duplicates(["tanker", "task_id"])
    tebs = [p["teb"] for pts in first.points for p in pts]
    m["teb_ok_fraction"] = float(np.mean([v <= sc.mission.teb_radius_m**2 for v in tebs])) if tebs else None
    all_dec = frame(recs, "/decision")
    stage = all_dec["stage"] if "stage" in all_dec else pd.Series("choose", index=all_dec.index)
    dec = all_dec[stage.fillna("choose") != "dispatch"]
    plan = all_dec[stage == "dispatch"]
    m["planner_dispatches"] = len(plan)
    m["planning_latency_p50_ms"] = float(plan.latency_ms.quantile(0.5)) if len(plan) else None
    m["decisions"] = len(dec)
    m["exploit_decisions"] = int((dec.action == "exploit").sum())
    m["decision_latency_p50_ms"] = float(dec.latency_ms.quantile(0.5)) if len(dec) else None
    m["decision_latency_p99_ms"] = float(dec.latency_ms.quantile(0.99)) if len(dec) else None
    m.update(_world_replay(recs, sc, tasks) if truth_from == "world" else _snapshot_replay(recs, sc, tasks))
    hit_t = ev[(ev.kind == "drop") & ev.spot_id.notna()]._t.to_numpy()
    referee = [bool(np.any(np.abs(hit_t - t) <= 1.0)) for t in tasks[tasks.status == "drop"]._t]
    m["drop_accuracy"] = float(np.mean(referee)) if referee and len(ev) else None
    found = ev[ev.kind == "all_found"]
    m["time_to_find_all_s"] = float(found._t.iloc[0]) if len(found) else m["time_to_find_all_recomputed_s"]
    m["end_t_s"] = max(rs[-1][0] for rs in recs.values())
    return m


def _world_replay(recs: dict, sc, tasks: pd.DataFrame) -> dict:
    """Drop hits, find time and tracker errors from a FireWorld replaying the recorded drops."""
    w = FireWorld(sc)
    drops = tasks[tasks.status == "drop"].sort_values("_t", kind="stable")
    scout_states = [(t, s) for topic, rs in recs.items() if topic.endswith("/state") for t, s in rs
                    if s["kind"] == "scout"]
    track_msgs = recs.get("/tracks", [])
    ev = frame(recs, "/truth/events")
    times = sorted({t for t, _ in scout_states} | {t for t, _ in track_msgs} | set(ev[ev.kind == "out"]._t))
    by_t_states: dict = {}
    for t, s in scout_states:
        by_t_states.setdefault(t, []).append(s)
    by_t_tracks = dict(track_msgs)
    r_fp = math.tan(math.radians(sc.scouts.camera_half_angle_deg))
    hits, misses, found, t_find, errs = [], [], set(), None, []
    di = 0
    for t in times:
        while di < len(drops) and drops._t.iloc[di] <= t:
            d = drops.iloc[di]
            w.advance_to(d._t)
            _ids, xy = w.positions()
            misses.append(float(np.min(np.hypot(*(xy - [d.drop_e_m, d.drop_n_m]).T))) if len(xy) else None)
            res = w.apply_drop(DropFootprint(d.drop_e_m, d.drop_n_m, math.radians(d.heading_deg),
                                             sc.tankers.drop_length_m, sc.tankers.drop_width_m))
            hits.append(len(res.hit_ids) > 0)
            di += 1
        w.advance_to(t)
        ids, xy = w.positions()
        for s in by_t_states.get(t, []):
            found |= {int(i) for i, q in zip(ids, xy) if np.hypot(*(q - [s["e_m"], s["n_m"]])) <= s["u_m"] * r_fp}
        _match_tracks((by_t_tracks.get(t) or {}).get("tracks", []), ids, xy, sc, found, errs)
        if t_find is None and set(int(i) for i in ids) <= found:
            t_find = t
    e = np.array(errs).reshape(-1, 4)
    return {"drops": len(hits), "drop_footprint_hit_fraction": float(np.mean(hits)) if hits else None,
            "drop_miss_median_m": float(np.median([x for x in misses if x is not None])) if hits else None,
            "time_to_find_all_recomputed_s": t_find,
            "track_rmse_m": float(np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2))) if len(e) else None,
            "track_3sigma_fraction": float(np.mean(np.abs(e[:, :2]) <= 3 * e[:, 2:])) if len(e) else None}


class Snapshots:
    """Truth positions at any time from the recorded TRUTH_FIRES (vectorised lookup)."""

    def __init__(self, recs: dict):
        snaps = recs.get("/truth/fires", [])
        self.t = np.array([t for t, _ in snaps])
        self.fires = [pd.DataFrame(p["fires"], columns=["id", "e_m", "n_m", "ve_m_s", "vn_m_s"]) for _, p in snaps]
        ev = frame(recs, "/truth/events")
        self.out_t = dict(zip(ev[ev.kind == "out"].drop_duplicates("spot_id").spot_id,
                              ev[ev.kind == "out"].drop_duplicates("spot_id")._t))

    def at(self, t: float, strictly_before: bool = False) -> tuple[np.ndarray, np.ndarray]:
        k = int(np.searchsorted(self.t, t, side="left" if strictly_before else "right")) - 1
        if k < 0:
            return np.zeros(0, int), np.zeros((0, 2))
        f = self.fires[k]
        out = np.array([self.out_t.get(i, np.inf) for i in f.id])
        keep = (out >= t) if strictly_before else (out > t)
        f = f[keep]
        dt = t - self.t[k]
        return f.id.to_numpy(), np.column_stack([f.e_m + f.ve_m_s * dt, f.n_m + f.vn_m_s * dt])


def _snapshot_replay(recs: dict, sc, tasks: pd.DataFrame) -> dict:
    """The geometric metrics brute force from the truth snapshots (for a flown log)."""
    snap = Snapshots(recs)
    drops = tasks[tasks.status == "drop"]
    L, W = sc.tankers.drop_length_m, sc.tankers.drop_width_m
    hits, misses = [], []
    for _, d in drops.iterrows():
        _ids, xy = snap.at(d._t, strictly_before=True)
        if "footprint_e_m" in d and pd.notna(d.footprint_e_m):  # logs that record the footprint centre
            h, centre = math.radians(d.footprint_heading_deg), [d.footprint_e_m, d.footprint_n_m]
        else:
            h, centre = math.radians(d.heading_deg), [d.drop_e_m, d.drop_n_m]
        rel = xy - centre
        along = rel @ [math.sin(h), math.cos(h)]
        across = rel @ [math.cos(h), -math.sin(h)]
        hits.append(bool(np.any((np.abs(along) <= L / 2) & (np.abs(across) <= W / 2))))
        if len(xy):
            misses.append(float(np.min(np.hypot(*rel.T))))
    ev = frame(recs, "/truth/events")
    ign = ev[ev.kind == "ignite"].drop_duplicates("spot_id")
    scout_states = [(t, s) for topic, rs in recs.items() if topic.endswith("/state") for t, s in rs
                    if s["kind"] == "scout"]
    track_msgs = recs.get("/tracks", [])
    items = sorted([(t, 0, s) for t, s in scout_states] + [(t, 1, m) for t, m in track_msgs]
                   + [(t, 2, None) for t in snap.out_t.values()], key=lambda x: (x[0], x[1]))
    r_fp = math.tan(math.radians(sc.scouts.camera_half_angle_deg))
    found, t_find, errs = set(), None, []
    for t, kind, obj in items:
        ids, xy = snap.at(t)
        if kind == 0 and len(ids):
            near = np.hypot(*(xy - [obj["e_m"], obj["n_m"]]).T) <= obj["u_m"] * r_fp
            found |= set(ids[near].tolist())
        elif kind == 1:
            _match_tracks(obj["tracks"], ids, xy, sc, found, errs)
        alive = {int(i) for i, ti in zip(ign.spot_id, ign._t) if ti <= t and snap.out_t.get(i, np.inf) > t}
        if t_find is None and len(ign) and alive <= found:
            t_find = t
    e = np.array(errs).reshape(-1, 4)
    return {"drops": len(hits), "drop_footprint_hit_fraction": float(np.mean(hits)) if hits else None,
            "drop_miss_median_m": float(np.median(misses)) if misses else None,
            "time_to_find_all_recomputed_s": t_find,
            "track_rmse_m": float(np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2))) if len(e) else None,
            "track_3sigma_fraction": float(np.mean(np.abs(e[:, :2]) <= 3 * e[:, 2:])) if len(e) else None}


# ---------------------------------------------------------------- report parsing
def md_tables(text: str) -> dict[str, list[list[str]]]:
    """Markdown tables by the heading of their section: rows of cell strings (header row first)."""
    tables, section, cur = {}, "", None
    for line in text.splitlines():
        if line.startswith("#"):
            section, cur = line.lstrip("# ").strip(), None
        elif line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if set("".join(cells)) <= set("-"):
                continue
            if cur is None:
                cur = tables.setdefault(section, [])
            cur.append(cells)
        else:
            cur = None
    return tables


def close(cell: str, want) -> bool:
    if want is None:
        return cell == "n/a"
    return math.isclose(float(cell), float(want), rel_tol=6e-6, abs_tol=1e-9)  # 6 significant digits


def assert_summary_matches(report_md: str, ref: dict) -> None:
    rows = {r[0]: r[1] for r in md_tables(report_md)["Summary"][1:]}
    assert [s.label for s in METRICS] == list(rows)
    for s in METRICS:
        assert close(rows[s.label], ref[s.key]), f"{s.key}: report {rows[s.label]} vs reference {ref[s.key]}"


def assert_not_blank(png: Path) -> None:
    assert png.is_file() and png.stat().st_size > 10_000, png
    img = imread(png)[..., :3]
    colours = np.unique((img.reshape(-1, 3) * 255).astype(np.uint8), axis=0)
    assert img.std() > 0.03 and len(colours) > 50, f"{png.name} looks blank ({len(colours)} colours)"


# ---------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def run(tmp_path_factory):
    res = write_synthetic_run(tmp_path_factory.mktemp("logs"), "test", chunk_size=16 * 1024)
    assert res.world.all_out() and res.drops >= 2  # the mission is worth analysing
    return res


@pytest.fixture(scope="module")
def report(run, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    assert analyze_main([str(run.run_dir), "--out", str(out), "--csv", "--no-progress"]) == 0
    return out


# ---------------------------------------------------------------- tests
def test_every_summary_number_equals_independent_recomputation(run, report):
    ref = reference(raw_records(run.mcap_path), run.scenario)
    assert_summary_matches((report / "report.md").read_text(), ref)
    # The same numbers at full precision in metrics.json.
    m = json.loads((report / "metrics.json").read_text())["metrics"]
    for k, v in ref.items():
        assert (m[k] is None) == (v is None) and (v is None or math.isclose(m[k], v, rel_tol=1e-9)), k


def test_snapshot_reference_agrees_with_world_reference(run):
    """The two reference paths agree on a scripted log (so the flight test's reference is sound)."""
    recs = raw_records(run.mcap_path)
    a, b = reference(recs, run.scenario), reference(recs, run.scenario, truth_from="snapshots")
    for k in a:
        assert (a[k] is None) == (b[k] is None) and (a[k] is None or math.isclose(a[k], b[k], rel_tol=1e-6)), k


def test_numbers_agree_with_the_world_itself(run, report):
    """Complete log: the truth-derived metrics equal what the FireWorld object recorded."""
    m = json.loads((report / "metrics.json").read_text())["metrics"]
    outs = [e for e in run.world.events if e.kind == "out"]
    assert m["fires_total"] == run.world.n_born and m["fires_out"] == run.world.n_out == len(outs)
    assert m["time_to_extinguish_all_s"] == pytest.approx(max(e.t_s for e in outs))
    # no spotting in `test`: each retardant kill earns its I0 share of the initial spots (docs/PAPER.md)
    assert all(e.detail == "initial" for e in run.world.events if e.kind == "ignite")
    i0 = {s: run.world.initial_intensity(s) for s in range(run.world.n_born)}
    g = run.scenario.mission.gamma_per_s
    want = sum(100 * i0[e.spot_id] / sum(i0.values()) * g**e.t_s for e in outs if e.detail == "retardant")
    assert m["discounted_reward"] == pytest.approx(want, rel=1e-9)
    assert m["sorties"] == run.dispatches and m["drops"] == run.drops
    assert m["time_to_find_all_s"] is not None and m["time_to_find_all_s"] <= m["time_to_extinguish_all_s"]


def test_tables_in_the_report_equal_the_raw_messages(run, report):
    recs = raw_records(run.mcap_path)
    tables = md_tables((report / "report.md").read_text())
    tasks = frame(recs, "/tasks/")
    states = frame(recs, "/vehicle/")
    states = states[states.get("sysid").notna()] if "sysid" in states else states
    vrows = tables["Per-vehicle timeline"][1:]
    assert len(vrows) == states.sysid.nunique()
    for row in vrows:
        s = states[states.sysid == int(row[0])]
        dist = float(np.hypot(np.diff(s.e_m), np.diff(s.n_m)).sum())
        assert row[1] == s.kind.iloc[0] and int(row[2]) == len(s) and close(row[3], dist)
        mine = tasks[tasks.tanker == int(row[0])]
        assert int(row[4]) == mine[mine.status != "planned"].task_id.nunique()
        assert int(row[5]) == (mine.status == "drop").sum()
        assert int(row[6]) == sum(d["scout"] == int(row[0]) for _, d in recs["/decision"])
    done = tasks[tasks.status == "done"]
    srows = tables["Service-time bounds (T_UB) and TEB at dispatch"][1:]
    assert len(srows) == len(done) > 0
    for row, (_, d) in zip(srows, done.iterrows()):
        assert int(row[0]) == d.tanker and int(row[1]) == d.task_id and close(row[2], d._t)
        assert close(row[3], d.t_ub_s) and close(row[4], d.service_time_s)
        assert row[5] == ("yes" if d.service_time_s <= d.t_ub_s else "no")
    drows = tables["Decision log"][1:]
    dec = recs["/decision"]
    assert len(drows) == len(dec)
    for row, (t, d) in zip(drows, dec):
        assert close(row[0], t) and int(row[1]) == d["scout"] and row[4] == d["action"]
        assert row[3] == d.get("stage", "choose") and close(row[9], d["latency_ms"])
    with open(run.mcap_path, "rb") as f:
        summ = make_reader(f).get_summary()
    counts = {summ.channels[c].topic: n for c, n in summ.statistics.channel_message_counts.items()}
    assert {r[0].strip("`"): int(r[1]) for r in tables["Log contents"][1:]} == counts


def test_figures_exist_and_are_not_blank(report):
    names = {"map", "timeline", "estimator_error", "service_times", "reward"}
    assert {p.stem for p in (report / "figures").glob("*.png")} == names
    text = (report / "report.md").read_text()
    for n in names:
        assert f"(figures/{n}.png)" in text
        assert_not_blank(report / "figures" / f"{n}.png")


def test_csv_tables_are_pandas_readable_and_complete(run, report):
    recs = raw_records(run.mcap_path)
    vs = pd.read_csv(report / "csv" / "vehicle_states.csv")
    assert len(vs) == sum(len(v) for k, v in recs.items() if k.endswith("/state"))
    assert {"t", "sysid", "kind", "mode", "e_m", "n_m", "battery_pct"} <= set(vs.columns)
    tr = pd.read_csv(report / "csv" / "tracks.csv")
    assert len(tr) == sum(len(p["tracks"]) for _, p in recs["/tracks"])
    assert {"cov_ee_m2", "cov_nn_m2", "confirmed"} <= set(tr.columns)
    dec = pd.read_csv(report / "csv" / "decisions.csv")
    assert list(dec.latency_ms) == pytest.approx([p["latency_ms"] for _, p in recs["/decision"]])
    n_tasks = sum(len(v) for k, v in recs.items() if k.startswith("/tasks/"))
    assert len(pd.read_csv(report / "csv" / "tasks.csv")) == n_tasks


def _cut_copy(src: Path, dst_dir: Path, offset: int) -> Path:
    dst_dir.mkdir(parents=True, exist_ok=True)
    shutil.copy(src.parent / "scenario.toml", dst_dir / "scenario.toml")
    dst = dst_dir / src.name
    dst.write_bytes(src.read_bytes()[:offset])
    return dst


def test_truncated_copy_cut_mid_chunk_reports_where_it_ends(run, tmp_path):
    with open(run.mcap_path, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 4
    k = len(chunks) * 3 // 5
    cut = chunks[k].chunk_start_offset + chunks[k].chunk_length // 2
    bad = _cut_copy(run.mcap_path, tmp_path / "cut", cut)
    out = tmp_path / "report"
    assert analyze_main([str(bad.parent), "--out", str(out), "--no-progress"]) == 0
    meta = json.loads((out / "metrics.json").read_text())
    end = meta["last_log_time_s"]
    assert meta["truncated"] and f"ends at byte {cut}" in meta["truncation_detail"]
    assert "CHUNK record" in meta["truncation_detail"]
    assert chunks[k - 1].message_start_time / 1e9 <= end <= chunks[k].message_end_time / 1e9
    text = (out / "report.md").read_text()
    assert "Truncated log" in text and f"t = {end:.6g} s" in text
    # The truncated report's numbers are those of the complete log restricted to what remains.
    assert_summary_matches(text, reference(raw_records(run.mcap_path, t_max=end), run.scenario))


def test_truncated_single_chunk_is_salvaged_up_to_the_cut(tmp_path):
    """One big chunk cut in half: the decodable half of it is analysed, not dropped."""
    res = write_synthetic_run(tmp_path / "logs", "test", chunk_size=8 * 1024 * 1024)
    with open(res.mcap_path, "rb") as f:
        (chunk,) = make_reader(f).get_summary().chunk_indexes
    bad = _cut_copy(res.mcap_path, tmp_path / "cut", chunk.chunk_start_offset + chunk.chunk_length // 2)
    log = read_run(bad.parent)
    assert log.status.truncated and log.status.salvaged_partial_chunk and log.status.n_chunks == 0
    full_end = chunk.message_end_time / 1e9
    assert 0.2 * full_end < log.status.last_log_time_s < 0.8 * full_end
    out = tmp_path / "report"
    assert analyze_main([str(bad.parent), "--out", str(out), "--no-progress"]) == 0
    assert_summary_matches((out / "report.md").read_text(),
                           reference(raw_records(res.mcap_path, t_max=log.status.last_log_time_s), res.scenario))


def test_compare_two_policies_side_by_side(run, tmp_path):
    other = write_synthetic_run(run.run_dir.parent, "test", policy="nearest", seed=run.world.seed,
                                run_id="test-nearest")
    out = tmp_path / "cmp"
    assert analyze_main(["--compare", str(run.run_dir), str(other.run_dir), "--out", str(out), "--no-progress"]) == 0
    rows = {r[0]: r[2:] for r in md_tables((out / "compare.md").read_text())["Comparison: "
                                                                            f"{run.run_dir.name} vs test-nearest"][1:]}
    assert rows["policy"] == ["myopic", "nearest"]
    for i, res in enumerate((run, other)):
        ref = reference(raw_records(res.mcap_path), res.scenario)
        for s in METRICS:
            assert close(rows[s.label][i], ref[s.key]), (res.policy, s.key)
    for p in ("compare_metrics.png", "compare_reward.png"):
        assert_not_blank(out / "figures" / p)
    assert "differ in scenario or seed" not in (out / "compare.md").read_text()


def _file(d: Path, data: bytes) -> Path:
    (d / "x.mcap").write_bytes(data)
    return d


def _foreign_mcap(d: Path) -> Path:
    """A valid MCAP from some other program (a ROS 2 camera bag)."""
    from mcap.writer import Writer

    with open(d / "bag.mcap", "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("sensor_msgs/msg/Image", "ros2msg", b"uint32 height")
        cid = w.register_channel("/camera/image_raw", "cdr", sid)
        w.add_message(cid, log_time=1, publish_time=1, data=b"\0" * 16)
        w.finish()
    return d


@pytest.mark.parametrize("make, message", [
    (_foreign_mcap, "not a firefight mission log"),
    (lambda d: d / "nope", "no such file or directory"),
    (lambda d: d, "no .mcap file"),
    (lambda d: _file(d, b"\x89PNG\r\n\x1a\n" + b"\0" * 100), "not an MCAP file"),
    (lambda d: _file(d, b""), "empty file"),
    (lambda d: _file(d, b"\x89MCA"), "truncated inside the MCAP magic"),
])
def test_clear_errors_for_missing_foreign_and_empty_logs(tmp_path, capsys, make, message):
    target = make(tmp_path)
    assert analyze_main([str(target), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and "Traceback" not in err
    with pytest.raises(LogError, match=re.escape(message)):
        read_run(target)


def test_cli_subprocess_on_a_log_without_its_summary(run, tmp_path):
    cut = _cut_copy(run.mcap_path, tmp_path / "cut", run.mcap_path.stat().st_size - 100)  # summary cut off
    ok = subprocess.run([sys.executable, "-m", "mission.analyze", str(cut.parent), "--out", str(tmp_path / "r")],
                        cwd=REPO, capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert "truncated" in ok.stderr and "wrote" in ok.stdout
    assert "\x1b[" not in ok.stderr  # not a TTY: no progress bar escape codes


@pytest.mark.skipif(shutil.which("script") is None, reason="needs util-linux `script` for a pseudo-terminal")
def test_progress_bar_on_a_terminal(run, tmp_path):
    """On a TTY the long steps show a rich progress bar (on stderr, so stdout stays parseable)."""
    cmd = f"{sys.executable} -m mission.analyze {run.run_dir} --out {tmp_path / 'r'}"
    typescript = tmp_path / "typescript"
    proc = subprocess.run(["script", "-qec", cmd, str(typescript)], cwd=REPO, capture_output=True, timeout=120)
    assert proc.returncode == 0
    assert b"\x1b[" in typescript.read_bytes() and (tmp_path / "r" / "report.md").is_file()


@pytest.mark.parametrize("compression, chunked", [("zstd", True), ("lz4", True), ("none", True), ("none", False)])
def test_reader_handles_every_chunk_layout_like_mcaps_own_reader(tmp_path, compression, chunked):
    """Compressed, uncompressed and unchunked files, complete and cut: same messages as mcap's reader."""
    from mcap.writer import CompressionType, Writer

    path = tmp_path / "x.mcap"
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=4096, compression=CompressionType[compression.upper()], use_chunking=chunked)
        w.start()
        sid = w.register_schema("firefight.Tracks", "jsonschema", b"{}")
        cids = [w.register_channel(t, "json", sid) for t in ("/tracks", "/decision", "/mavlink/in/1")]
        for i in range(600):
            t_ns = i * 250_000_000
            payload = {"t": i / 4, "i": i, "tracks": [], "action": "explore"}
            w.add_message(cids[i % 3], log_time=t_ns, publish_time=t_ns, data=json.dumps(payload).encode())
        w.finish()
    want = {k: v for k, v in raw_records(path).items() if not k.startswith("/mavlink/")}
    log = read_run(path)
    assert log.records == want and not log.status.truncated and log.status.topics["/mavlink/in/1"] == 200
    cut = path.read_bytes()[: path.stat().st_size * 3 // 5]
    (tmp_path / "cut").mkdir()
    (tmp_path / "cut" / "x.mcap").write_bytes(cut)
    part = read_run(tmp_path / "cut")
    end = part.status.last_log_time_s
    assert part.status.truncated and 0 < end < 150
    assert part.records == {k: [r for r in v if r[0] <= end] for k, v in want.items()}


def test_corrupt_chunk_in_the_middle_is_analysed_up_to_it(run, tmp_path):
    with open(run.mcap_path, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    k = len(chunks) // 2
    data = bytearray(run.mcap_path.read_bytes())
    mid = chunks[k].chunk_start_offset + chunks[k].chunk_length - 200
    data[mid:mid + 100] = bytes(100)  # zeros over compressed data: zstd rejects it
    (tmp_path / "x.mcap").write_bytes(bytes(data))
    log = read_run(tmp_path / "x.mcap")
    assert log.status.truncated and "corrupt chunk" in log.status.detail
    assert chunks[k - 1].message_start_time / 1e9 <= log.status.last_log_time_s < chunks[k].message_start_time / 1e9


def test_malformed_payloads_are_dropped_and_counted(tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "x.mcap"
    good_state = {"t": 1.0, "sysid": 1, "kind": "scout", "e_m": 1.0, "n_m": 2.0, "u_m": 40.0}
    payloads = [("/vehicle/1/state", good_state), ("/vehicle/1/state", {**good_state, "e_m": None}),
                ("/tracks", {"t": 1.0, "tracks": [{"id": 1, "e_m": 0.0, "n_m": 0.0, "cov_en_m2": [1, 0]}]}),
                ("/truth/fires", {"t": 1.0, "fires": [{"id": 0}]}), ("/decision", b"not json"),
                ("/tasks/2", {"t": 1.0, "tanker": 2, "task_id": 0, "status": "drop"})]
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        chans = {}
        for i, (topic, p) in enumerate(payloads):
            cid = chans.setdefault(topic, w.register_channel(topic, "json", sid))
            w.add_message(cid, log_time=i, publish_time=i, data=p if isinstance(p, bytes) else json.dumps(p).encode())
        w.finish()
    log = read_run(path)
    assert log.status.n_undecodable == 5 and log.vehicle_states()[1] == [(0.0, good_state)]
    out = tmp_path / "r"
    assert analyze_main([str(path), "--out", str(out), "--no-progress"]) == 0
    assert "5 messages were not valid JSON or lacked fields" in (out / "report.md").read_text()


# ---------------------------------------------------------------- one reward everywhere
def _scorer_replay(recs: dict, sc) -> float:
    """The ground station's summary code (mission.score.Scorer) fed the recorded truth messages."""
    from mission.score import Scorer

    scorer = Scorer(sc)
    msgs = sorted(((t, k, p) for topic, k in ((topics.TOPIC_TRUTH_FIRES, topics.KEY_TRUTH_FIRES),
                                              (topics.TOPIC_TRUTH_EVENTS, topics.KEY_TRUTH_EVENTS))
                   for t, p in recs.get(topic, [])), key=lambda x: x[0])
    for _, key, p in msgs:
        scorer.on_truth(key, p)
    return scorer.discounted_reward()


def _old_summary_reward(ev: pd.DataFrame, sc) -> float:
    """The summary's definition before models.reward: every out, weighted over all spots born."""
    ign, outs = ev[ev.kind == "ignite"].drop_duplicates("spot_id"), ev[ev.kind == "out"].drop_duplicates("spot_id")
    i0 = dict(zip(ign.spot_id, ign.intensity_kw_m))
    g = sc.mission.gamma_per_s
    return float(sum(100 * i0[s] / sum(i0.values()) * g**t for s, t in zip(outs.spot_id, outs._t)))


def test_one_reward_on_a_log_with_burn_outs_and_spotted_children(tmp_path):
    """Summary code, mission.analyze, models.reward (on the world's events, as the env feeds it) and
    the closed-form reference give one number where the old copies disagreed."""
    from models.reward import RewardRule, discounted_reward, from_world_event, truth_history

    sc = load_scenario("test", **{"fire.spotting_rate_per_s": 1e-2, "fire.decay_lambda": 0.05})
    res = write_synthetic_run(tmp_path / "logs", sc, seed=1)
    causes = [e.detail.split(":")[0] for e in res.world.events if e.kind != "drop"]
    assert {"decay", "retardant", "spotting"} <= set(causes)
    recs = raw_records(res.mcap_path)
    ev = frame(recs, "/truth/events")
    rule = RewardRule.from_scenario(sc)
    want = reference_reward(ev, sc)
    assert 0 < want < 100
    assert discounted_reward([from_world_event(e) for e in res.world.events], rule) == pytest.approx(want, rel=1e-12)
    assert discounted_reward(truth_history(p for _, p in recs["/truth/events"]), rule) == pytest.approx(want, rel=1e-12)
    assert compute_metrics(read_run(res.run_dir))["discounted_reward"] == pytest.approx(want, rel=1e-12)
    assert _scorer_replay(recs, sc) == pytest.approx(want, rel=1e-12)
    assert abs(_old_summary_reward(ev, sc) - want) > 1.0  # the log tells the old and the new rule apart


def test_one_reward_on_the_flown_mission(mission_run):
    """The session's SITL `test` mission: the live summary's discounted reward, mission.analyze's
    recomputation from the MCAP, models.reward on the truth event list, the summary code replayed
    on the recorded truth and the closed-form reference are one number."""
    from models.reward import RewardRule, discounted_reward, truth_history

    run_dir = mission_run["dir"]
    (mcap_path,) = run_dir.glob("*.mcap")
    sc = load_scenario(run_dir / "scenario.toml")
    recs = raw_records(mcap_path)
    live = json.loads((mission_run["tmp"] / "summary.json").read_text())["discounted_reward"]
    assert recs["/summary"][-1][1]["discounted_reward"] == live
    truth = [p for _, p in recs["/truth/events"]]
    assert sum(p["kind"] == "ignite" for p in truth) == sc.fire.n_initial  # the whole history was recorded
    assert 0 < live <= 100
    assert discounted_reward(truth_history(truth), RewardRule.from_scenario(sc)) == pytest.approx(live, rel=1e-12)
    assert compute_metrics(read_run(run_dir))["discounted_reward"] == pytest.approx(live, rel=1e-12)
    assert _scorer_replay(recs, sc) == pytest.approx(live, rel=1e-12)
    assert reference_reward(frame(recs, "/truth/events"), sc) == pytest.approx(live, rel=1e-12)
