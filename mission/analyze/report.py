"""Write the self-contained Markdown report of one run (and of a comparison of several).

``out_dir/report.md`` links ``out_dir/figures/*.png``; ``metrics.json`` holds the same numbers
at full precision; with ``csv=True`` the tables go to ``out_dir/csv/`` (pandas-readable).
Every number in the report is computed by :mod:`mission.analyze.metrics` from the raw messages;
the SUMMARY message the ground station wrote is shown beside it only for comparison.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from contracts import topics
from mission.analyze import figures
from mission.analyze.metrics import METRICS, TruthIndex, compute_metrics, service_table, track_errors
from mission.logread import RunLog

__all__ = ["Report", "build_report", "build_comparison", "write_csv", "fmt", "run_label", "vehicle_table",
           "DECISION_ROWS_MAX"]

DECISION_ROWS_MAX = 300  # the full decision log is in csv/decisions.csv


@dataclass
class Report:
    path: Path
    metrics: dict
    figures: list[Path] = field(default_factory=list)
    csv_files: list[Path] = field(default_factory=list)


def fmt(v) -> str:
    """How a number appears in the report: ints as ints, floats to 6 significant digits."""
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return f"{float(v):.6g}"


def _table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(c if isinstance(c, str) else fmt(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def run_label(log: RunLog) -> dict:
    """Scenario, policy and seed of a run, from the summary message or else the decisions."""
    summ = log.topic(topics.TOPIC_SUMMARY)
    s = summ[-1][1] if summ else {}
    dec = log.topic(topics.TOPIC_DECISION)
    return {"run": log.mcap_path.stem,
            "scenario": s.get("scenario") or (log.scenario.name if log.scenario is not None else "?"),
            "policy": s.get("policy") or (dec[0][1].get("policy") if dec else "?"),
            "seed": s.get("seed") if s.get("seed") is not None else (log.scenario.seed if log.scenario else "?")}


def vehicle_table(log: RunLog) -> list[list]:
    """Per vehicle: kind, state samples, distance flown (m), tasks, drops, decisions."""
    tasks, drops, decisions = {}, {}, {}
    for _, x in log.tasks():
        if x.get("status") != "planned":  # dispatched, as the sorties metric counts
            tasks.setdefault(x["tanker"], set()).add(x["task_id"])
        if x.get("status") == "drop":
            drops[x["tanker"]] = drops.get(x["tanker"], 0) + 1
    for _, d in log.topic(topics.TOPIC_DECISION):
        decisions[d.get("scout")] = decisions.get(d.get("scout"), 0) + 1
    rows = []
    for sysid, recs in log.vehicle_states().items():
        xy = np.array([[s["e_m"], s["n_m"]] for _, s in recs])
        dist = float(np.hypot(*np.diff(xy, axis=0).T).sum()) if len(xy) > 1 else 0.0
        rows.append([sysid, str(recs[0][1].get("kind", "?")), len(recs), dist, len(tasks.get(sysid, ())),
                     drops.get(sysid, 0), decisions.get(sysid, 0)])
    return rows


def _why(d: dict) -> str:
    if d.get("stage") == "dispatch":
        cut = f"; cut: {d['cut_reason']}" if d.get("cut_reason") else ""
        if d.get("tanker") is None:
            return f"planner: no feasible plan{cut}"
        teb = ", ".join(f"{v:.3g}" for v in d.get("teb") or [])
        return f"planner: {d.get('n_points')} point(s), TEB [{teb}] m^2{cut}"
    if d.get("cut_reason"):
        return f"cut: {d['cut_reason']}"
    q = d.get("q_values")
    if q:
        order = sorted(q, reverse=True)
        gap = f", next {order[1]:.3g}" if len(order) > 1 else ""
        return f"best Q {order[0]:.3g}{gap} of {d.get('n_options')}"
    return f"{d.get('policy', '?')} rule, {d.get('n_options')} options"


def _decision_rows(log: RunLog) -> list[list]:
    rows = []
    for t, d in log.topic(topics.TOPIC_DECISION)[:DECISION_ROWS_MAX]:
        rows.append([t, d.get("scout"), str(d.get("policy")), str(d.get("stage", "choose")), str(d.get("action")),
                     d.get("track_id"),
                     d.get("tanker"), d.get("t_ub_s"), d.get("guarantee"), d.get("latency_ms"), _why(d)])
    return rows


def _summary_section(log: RunLog, m: dict) -> str:
    summ = log.topic(topics.TOPIC_SUMMARY)
    rec = summ[-1][1] if summ else {}
    rows = [[s.label, m.get(s.key), s.unit, rec.get(s.key) if s.key in rec else "-"] for s in METRICS]
    return _table(["metric", "value", "unit", "recorded summary"], rows)


def _header(log: RunLog) -> list[str]:
    st, lab = log.status, run_label(log)
    lines = [f"# Mission report: {lab['run']}", "",
             f"- scenario **{lab['scenario']}**, policy **{lab['policy']}**, seed **{lab['seed']}**",
             f"- log `{log.mcap_path}` ({st.size_bytes / 1e6:.2f} MB, {st.n_messages} messages, "
             f"{st.n_chunks} chunks); {log.scenario_note}"]
    if st.truncated:
        lines += ["", f"> **Truncated log.** {st.detail}. The analysis covers the log up to "
                      f"**t = {fmt(st.last_log_time_s)} s** (the last completely recorded instant); "
                      "anything after that is missing, so metrics that need the end of the mission "
                      "are computed over the part that exists."]
    if st.n_undecodable:
        lines.append(f"- {st.n_undecodable} messages were not valid JSON or lacked fields the analysis "
                     "needs; they were skipped")
    return lines


def build_report(log: RunLog, out_dir: str | Path, csv: bool = False,
                 step: Callable[[str], None] | None = None) -> Report:
    """Compute the metrics, draw the figures and write ``out_dir/report.md``."""
    out = Path(out_dir)
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    step = step or (lambda _what: None)
    step("metrics")
    m = compute_metrics(log)
    truth = TruthIndex(log)
    errors = track_errors(log, truth)
    figs = []
    for name, fn in [("map", lambda p: figures.map_figure(log, truth, p)),
                     ("timeline", lambda p: figures.timeline_figure(log, p)),
                     ("estimator_error", lambda p: figures.estimator_figure(errors, p)),
                     ("service_times", lambda p: figures.service_figure(log, p)),
                     ("reward", lambda p: figures.reward_figure(log, truth, p))]:
        step(f"figure {name}")
        figs.append(fn(fig_dir / f"{name}.png"))
    svc = [[r["tanker"], r["task_id"], r["t"], r["t_ub_s"], r["service_time_s"],
            "yes" if (r["t_ub_s"] is not None and r["service_time_s"] is not None
                      and r["service_time_s"] <= r["t_ub_s"]) else "no",
            ", ".join(fmt(v) for v in r["teb"])] for r in service_table(log)]
    n_dec = len(log.topic(topics.TOPIC_DECISION))
    text = _header(log) + [
        "", "## Summary", "", "Recomputed from the raw messages (definitions: docs/ANALYSIS.md).", "",
        _summary_section(log, m), "",
        "## Map", "", "![map](figures/map.png)", "",
        "## Per-vehicle timeline", "", "![timeline](figures/timeline.png)", "",
        _table(["sysid", "kind", "state samples", "distance flown (m)", "tasks", "drops", "decisions"],
               vehicle_table(log)), "",
        "## Estimator error against truth", "", "![estimator error](figures/estimator_error.png)", "",
        "## Service-time bounds (T_UB) and TEB at dispatch", "", "![service times](figures/service_times.png)", "",
        _table(["tanker", "task", "done at (s)", "T_UB (s)", "service (s)", "covered", "TEB (m^2)"], svc), "",
        "## Fires and reward", "", "![reward](figures/reward.png)", "",
        "## Decision log", "",
        f"{n_dec} decision messages" + (f" (first {DECISION_ROWS_MAX} shown; all in csv/decisions.csv)"
                                         if n_dec > DECISION_ROWS_MAX else "") + ".", "",
        _table(["t (s)", "scout", "policy", "stage", "action", "track", "tanker", "T_UB (s)", "guarantee",
                "latency (ms)", "why"], _decision_rows(log)), "",
        "## Log contents", "",
        _table(["topic", "messages"], [[f"`{k}`", v] for k, v in sorted(log.status.topics.items())]), ""]
    path = out / "report.md"
    path.write_text("\n".join(text))
    meta = {"run": run_label(log), "truncated": log.status.truncated, "truncation_detail": log.status.detail,
            "last_log_time_s": log.status.last_log_time_s, "metrics": m}
    (out / "metrics.json").write_text(json.dumps(meta, indent=2, default=str))
    rep = Report(path, m, figs)
    if csv:
        step("csv")
        rep.csv_files = write_csv(log, out / "csv")
    return rep


def _flat(v):
    return json.dumps(v) if isinstance(v, (list, dict)) else v


def write_csv(log: RunLog, out_dir: str | Path) -> list[Path]:
    """vehicle_states.csv, tracks.csv (one row per track per message), decisions.csv, tasks.csv."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    states = [s for recs in log.vehicle_states().values() for _, s in recs]
    tracks = []
    for t, msg in log.topic(topics.TOPIC_TRACKS):
        for tr in msg.get("tracks", []):
            row = {"t": t, **{k: v for k, v in tr.items() if k != "cov_en_m2"}}
            c = tr.get("cov_en_m2") or [None] * 4
            row.update(cov_ee_m2=c[0], cov_en_m2=c[1], cov_ne_m2=c[2], cov_nn_m2=c[3])
            tracks.append(row)
    decisions = [{k: _flat(v) for k, v in d.items()} for _, d in log.topic(topics.TOPIC_DECISION)]
    tasks = [{k: _flat(v) for k, v in x.items()} for _, x in log.tasks()]
    paths = []
    for name, rows, sort in [("vehicle_states", states, ["t", "sysid"]), ("tracks", tracks, ["t", "id"]),
                             ("decisions", decisions, ["t"]), ("tasks", tasks, ["t"])]:
        df = pd.DataFrame(rows)
        if len(df):
            df = df.sort_values([c for c in sort if c in df.columns], kind="stable")
        p = out / f"{name}.csv"
        df.to_csv(p, index=False)
        paths.append(p)
    return paths


def build_comparison(logs: list[RunLog], out_dir: str | Path,
                     step: Callable[[str], None] | None = None) -> Report:
    """The same metrics side by side for several runs, with bar and reward-curve plots."""
    out = Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    step = step or (lambda _what: None)
    runs = []
    for log in logs:
        step(f"metrics {log.mcap_path.stem}")
        runs.append((log.mcap_path.stem, log, compute_metrics(log)))
    step("figures")
    figs = figures.compare_figures(runs, out / "figures")
    labels = [run_label(log) for log in logs]
    header = ["metric", "unit"] + [r[0] for r in runs]
    rows = [["scenario", ""] + [str(lb["scenario"]) for lb in labels],
            ["policy", ""] + [str(lb["policy"]) for lb in labels],
            ["seed", ""] + [str(lb["seed"]) for lb in labels]]
    rows += [[s.label, s.unit] + [m.get(s.key) for _, _, m in runs] for s in METRICS]
    notes = [f"- `{log.mcap_path.stem}` is truncated: {log.status.detail}; analysed up to t = "
             f"{fmt(log.status.last_log_time_s)} s" for log in logs if log.status.truncated]
    if len({(str(lb["scenario"]), str(lb["seed"])) for lb in labels}) > 1:
        notes.append("- **The runs differ in scenario or seed**: their fires differ, so the numbers are not a "
                     "like-for-like comparison of the policies.")
    text = ["# Comparison: " + " vs ".join(r[0] for r in runs), "", *notes, "",
            "Each column recomputed from that run's raw messages (definitions: docs/ANALYSIS.md).", "",
            _table(header, rows), "", "![metrics](figures/compare_metrics.png)", "",
            "![reward](figures/compare_reward.png)", ""]
    path = out / "compare.md"
    path.write_text("\n".join(text))
    (out / "metrics.json").write_text(json.dumps({r[0]: r[2] for r in runs}, indent=2, default=str))
    return Report(path, {r[0]: r[2] for r in runs}, figs)
