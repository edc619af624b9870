"""The report's figures (matplotlib, Agg backend: no display needed), one function per figure.

Each function takes the decoded log (and what ``metrics`` derived from it), writes one PNG and
returns its path. Figures never raise on an empty topic: they say "no data" on the canvas.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Ellipse, Polygon, Rectangle  # noqa: E402

from contracts import topics  # noqa: E402
from mission.analyze.metrics import (  # noqa: E402
    TruthIndex,
    discounted_reward_curve,
    drop_table,
    service_table,
)
from mission.logread import RunLog  # noqa: E402

__all__ = ["map_figure", "timeline_figure", "estimator_figure", "service_figure", "reward_figure",
           "compare_figures"]

_DPI = 110


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=_DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def _no_data(ax, what: str) -> None:
    ax.text(0.5, 0.5, f"no {what} in this log", ha="center", va="center", transform=ax.transAxes)


def _cov_ellipse(e, n, cov, k=3.0, **kw) -> Ellipse:
    c = np.asarray(cov, dtype=float).reshape(2, 2)
    vals, vecs = np.linalg.eigh(0.5 * (c + c.T))
    vals = np.clip(vals, 0.0, None)
    angle = math.degrees(math.atan2(vecs[1, 1], vecs[0, 1]))
    return Ellipse((e, n), 2 * k * math.sqrt(vals[1]), 2 * k * math.sqrt(vals[0]), angle=angle, **kw)


def map_figure(log: RunLog, truth: TruthIndex, path: Path) -> Path:
    """Fire truth over time, tracks with 3-sigma ellipses, vehicle paths, drops with footprints."""
    fig, ax = plt.subplots(figsize=(8, 7))
    sc = log.scenario
    if sc is not None:
        ax.add_patch(Rectangle((0, 0), sc.map.width_m, sc.map.height_m, fill=False, ls="--", color="grey",
                               label="map"))
        ax.plot(sc.site.airbase_e_m, sc.site.airbase_n_m, "k^", ms=9, label="airbase")
    pts = [(t, f["e_m"], f["n_m"]) for t, s in truth.snaps for f in s.get("fires", [])]
    if pts:
        a = np.array(pts)
        sca = ax.scatter(a[:, 1], a[:, 2], c=a[:, 0], cmap="autumn_r", s=14, marker="o", label="fire truth",
                         zorder=3, edgecolors="none")
        fig.colorbar(sca, ax=ax, label="sim time (s)", shrink=0.7)
    for sysid, recs in log.vehicle_states().items():
        xy = np.array([[s["e_m"], s["n_m"]] for _, s in recs])
        kind = recs[0][1].get("kind", "?")
        ax.plot(xy[:, 0], xy[:, 1], lw=0.8, ls="-" if kind == "scout" else "-.", label=f"{kind} {sysid}")
    tracks = log.topic(topics.TOPIC_TRACKS)
    stride = max(len(tracks) // 12, 1)  # a dozen snapshots keep the map readable
    for k, (_, msg) in enumerate(tracks[::stride]):
        for tr in msg.get("tracks", []):
            if tr.get("confirmed"):
                ax.add_patch(_cov_ellipse(tr["e_m"], tr["n_m"], tr["cov_en_m2"], fill=False, color="tab:blue",
                                          lw=0.8, label="track 3-sigma" if k == 0 else None))
                ax.plot(tr["e_m"], tr["n_m"], "b+", ms=5)
    drops = drop_table(log, truth)
    length = sc.tankers.drop_length_m if sc else 120.0
    width = sc.tankers.drop_width_m if sc else 40.0
    for i, d in enumerate(drops):
        h = math.radians(d["heading_deg"])
        ua, uc = np.array([math.sin(h), math.cos(h)]), np.array([math.cos(h), -math.sin(h)])
        c = np.array([d["e_m"], d["n_m"]])
        corners = [c + sa * ua * length / 2 + sc_ * uc * width / 2 for sa, sc_ in ((1, 1), (1, -1), (-1, -1), (-1, 1))]
        ax.add_patch(Polygon(corners, closed=True, alpha=0.25, color="tab:green" if d["referee_hit"] else "tab:red",
                             label="drop footprint" if i == 0 else None))
        ax.plot(*c, "kx", ms=7)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("Fires, tracks, vehicles and drops")
    ax.legend(loc="upper left", fontsize=7, framealpha=0.8)
    return _save(fig, path)


def _mode_intervals(recs) -> list[tuple[float, float, str]]:
    out = []
    for (t, s), nxt in zip(recs, recs[1:] + [None]):
        t1 = nxt[0] if nxt else t
        if out and out[-1][2] == s.get("mode"):
            out[-1] = (out[-1][0], t1, out[-1][2])
        else:
            out.append((t, t1, str(s.get("mode"))))
    return out


def timeline_figure(log: RunLog, path: Path) -> Path:
    """Per vehicle: flight-mode bands, tasks (dispatch -> done), drops and scout decisions."""
    states = log.vehicle_states()
    fig, ax = plt.subplots(figsize=(10, 1.0 + 0.7 * max(len(states), 1)))
    if not states:
        _no_data(ax, "vehicle states")
        return _save(fig, path)
    modes = sorted({str(s.get("mode")) for recs in states.values() for _, s in recs})
    cmap = plt.get_cmap("Pastel1", max(len(modes), 3))
    colour = {m: cmap(i) for i, m in enumerate(modes)}
    row = {sysid: i for i, sysid in enumerate(states)}
    for sysid, recs in states.items():
        for t0, t1, mode in _mode_intervals(recs):
            ax.broken_barh([(t0, max(t1 - t0, 1e-3))], (row[sysid] - 0.4, 0.8), color=colour[mode])
    open_tasks: dict = {}
    for t, task in log.tasks():
        key = (task["tanker"], task["task_id"])
        open_tasks.setdefault(key, t)
        y = row.get(task["tanker"])
        if y is None:
            continue
        if task.get("status") in ("done", "aborted"):
            t0 = open_tasks[key]
            ax.broken_barh([(t0, max(t - t0, 1e-3))], (y - 0.15, 0.3), facecolor="none", edgecolor="k", hatch="//")
        if task.get("status") == "drop":
            ax.plot(t, y, "rv", ms=8)
    for t, d in log.topic(topics.TOPIC_DECISION):
        y = row.get(d.get("scout"))
        if y is not None:
            ax.plot(t, y + 0.3, "k^" if d.get("action") == "exploit" else "k.", ms=6 if d.get("action") == "exploit"
                    else 4)
    ax.set_yticks(list(row.values()), [f"{states[s][0][1].get('kind', '?')} {s}" for s in row])
    ax.set_xlabel("sim time (s)")
    handles = [Rectangle((0, 0), 1, 1, color=colour[m]) for m in modes]
    ax.legend(handles, modes, loc="upper right", fontsize=7, ncol=min(len(modes), 6), title="mode",
              title_fontsize=7)
    ax.set_title("Timeline: modes (bands), tasks (hatched), drops (red), decisions (^ exploit, . explore)")
    return _save(fig, path)


def estimator_figure(errors: list[dict], path: Path) -> Path:
    """Track position error against truth over time, with the filter's own 3-sigma band."""
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for ax, axis in zip(axes, ("e", "n")):
        if not errors:
            _no_data(ax, "matched confirmed tracks")
            continue
        for tid in sorted({r["track_id"] for r in errors}):
            rows = [r for r in errors if r["track_id"] == tid]
            t = np.array([r["t"] for r in rows])
            e = np.array([r[f"err_{axis}_m"] for r in rows])
            s3 = 3 * np.array([r[f"sigma_{axis}_m"] for r in rows])
            (line,) = ax.plot(t, e, lw=1.0, label=f"track {tid}")
            ax.fill_between(t, -s3, s3, color=line.get_color(), alpha=0.15)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(f"{'east' if axis == 'e' else 'north'} error (m)")
    axes[0].set_title("Tracker error vs truth (lines) and filter 3-sigma (bands)")
    axes[-1].set_xlabel("sim time (s)")
    if errors:
        axes[0].legend(fontsize=7, ncol=4)
    return _save(fig, path)


def service_figure(log: RunLog, path: Path) -> Path:
    """T_UB predicted at dispatch against actual service time; TEB values at dispatch against E."""
    rows = [r for r in service_table(log) if r["t_ub_s"] is not None and r["service_time_s"] is not None]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
    if rows:
        pred = np.array([r["t_ub_s"] for r in rows])
        act = np.array([r["service_time_s"] for r in rows])
        ok = act <= pred
        ax1.scatter(pred[ok], act[ok], c="tab:green", label="covered")
        ax1.scatter(pred[~ok], act[~ok], c="tab:red", marker="x", label="T_UB exceeded")
        hi = float(max(pred.max(), act.max())) * 1.1
        ax1.plot([0, hi], [0, hi], "k--", lw=0.8, label="service = T_UB")
        ax1.set_xlim(0, hi)
        ax1.set_ylim(0, hi)
        ax1.legend(fontsize=8)
    else:
        _no_data(ax1, "finished tasks")
    ax1.set_xlabel("T_UB predicted at dispatch (s)")
    ax1.set_ylabel("actual service time (s)")
    ax1.set_title("Service-time bound coverage")
    tebs = [float(v) for r in rows for v in r["teb"] if v is not None]
    if tebs:
        n_bins = min(max(len(tebs) // 2, 5), 30)
        lo, hi = min(tebs), max(tebs)
        # TEB spans decades (a fresh track vs a well-observed one): bin log10 of it. (A log-scaled
        # axis does the same but costs seconds of tick layout.)
        as_log = lo > 0 and hi / lo > 100
        ax2.hist(np.log10(tebs) if as_log else tebs, bins=n_bins, color="tab:blue", alpha=0.8)
        if log.scenario is not None:
            e_m2 = log.scenario.mission.teb_radius_m ** 2
            ax2.axvline(math.log10(e_m2) if as_log else e_m2, color="r", ls="--", label="E = radius^2")
            ax2.legend(fontsize=8)
        ax2.set_xlabel("log10 TEB at dispatch (m^2)" if as_log else "TEB at dispatch (m^2)")
    else:
        _no_data(ax2, "TEB values")
    ax2.set_ylabel("points")
    ax2.set_title("Tracking-error bound at dispatch")
    return _save(fig, path)


def reward_figure(log: RunLog, truth: TruthIndex, path: Path) -> Path:
    """Fires alive over time and the cumulative discounted reward."""
    fig, ax = plt.subplots(figsize=(9, 4))
    ts = sorted(set(truth.ignite_t.values()) | set(truth.out_t.values()))
    if ts:
        end = log.status.last_log_time_s or ts[-1]
        grid = sorted(set(ts) | {end})
        ax.step(grid, [len(truth.alive_at(t)) for t in grid], where="post", color="tab:red", label="fires alive")
        ax.set_ylabel("fires alive")
        ax2 = ax.twinx()
        curve = [(0.0, 0.0)] + discounted_reward_curve(log, truth) + [(end, None)]
        xs = [t for t, _ in curve]
        ys = [r for _, r in curve[:-1]] + [curve[-2][1]]
        ax2.step(xs, ys, where="post", color="tab:blue", label="discounted reward")
        ax2.set_ylabel("cumulative discounted reward")
        ax.legend(loc="upper left", fontsize=8)
        ax2.legend(loc="upper right", fontsize=8)
    else:
        _no_data(ax, "truth events")
    ax.set_xlabel("sim time (s)")
    ax.set_title("Fires alive and reward")
    return _save(fig, path)


def compare_figures(runs: list[tuple[str, RunLog, dict]], out_dir: Path) -> list[Path]:
    """Side-by-side bars of the headline metrics and the reward curves of several runs."""
    keys = [("discounted_reward", "discounted reward"), ("time_to_find_all_s", "time to find all (s)"),
            ("time_to_extinguish_all_s", "time to extinguish all (s)"), ("sorties", "sorties"),
            ("t_ub_coverage", "T_UB coverage"), ("decision_latency_p50_ms", "decision latency p50 (ms)")]
    fig, axes = plt.subplots(2, 3, figsize=(12, 6))
    names = [n for n, _, _ in runs]
    for ax, (key, label) in zip(axes.ravel(), keys):
        vals = [m.get(key) for _, _, m in runs]
        ax.bar(range(len(runs)), [v if v is not None else 0.0 for v in vals], color=plt.get_cmap("tab10").colors)
        for i, v in enumerate(vals):
            ax.text(i, v or 0.0, "n/a" if v is None else f"{v:.3g}", ha="center", va="bottom", fontsize=8)
        ax.set_xticks(range(len(runs)), names, rotation=20, fontsize=7)
        ax.set_title(label, fontsize=9)
    fig.tight_layout()
    paths = [_save(fig, out_dir / "compare_metrics.png")]
    fig, ax = plt.subplots(figsize=(9, 4))
    for name, log, _ in runs:
        curve = [(0.0, 0.0)] + discounted_reward_curve(log, TruthIndex(log))
        ax.step([t for t, _ in curve], [r for _, r in curve], where="post", label=name)
    ax.set_xlabel("sim time (s)")
    ax.set_ylabel("cumulative discounted reward")
    ax.legend(fontsize=8)
    ax.set_title("Reward over time")
    paths.append(_save(fig, out_dir / "compare_reward.png"))
    return paths
