"""Why the drops of flown runs missed: ``python -m benchmarks.flown_misses LOGS/RUN-ID/ ...``.

For every drop of each run (the ``drop`` task records of the MCAP log) a hit is what the summary
counts (mission/score.py): a referee ``drop`` event naming a spot within 1 s of the release. For
each miss, from the referee's truth in the same log:

* the targeted fire: the truth spot nearest the drop point's aim at dispatch (within 80 m);
* ``target_out_s``: how long before the release that spot had gone out (its ``out`` event), and
  by which earlier drop (``killed_by``: task id of the drop at that time), if it had;
* ``team_knew_s``: how long before the release its track had left the team's ``/tracks``
  (the ground station believed it out), if it had;
* ``fire_vs_footprint_m``: the nearest live fire relative to the estimated footprint centre,
  along / across the footprint (its half length and width are the scenario's), and the split
  ``fire_vs_aim_m`` (planning: where the fire was against the planned aim) and
  ``footprint_vs_aim_m`` (flight: where the retardant went against the aim).

``flown_demo --log-dir DIR`` keeps the runs' logs for this. Prints one JSON line per miss and
a count per cause.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import Counter
from pathlib import Path


def _frame(de: float, dn: float, heading_rad: float) -> tuple[float, float]:
    ue, un = math.sin(heading_rad), math.cos(heading_rad)
    return de * ue + dn * un, -de * un + dn * ue


def _fires_at(snaps: list, t: float) -> list[tuple[int, float, float]]:
    best = None
    for ts, p in snaps:
        if ts > t:
            break
        best = (ts, p)
    if best is None:
        return []
    ts, p = best
    return [(f["id"], f["e_m"] + f.get("ve_m_s", 0.0) * (t - ts), f["n_m"] + f.get("vn_m_s", 0.0) * (t - ts))
            for f in p.get("fires", [])]


def _nearest(e: float, n: float, fires: list, within_m: float = math.inf):
    best = min(fires, key=lambda f: math.hypot(f[1] - e, f[2] - n), default=None)
    return best if best is not None and math.hypot(best[1] - e, best[2] - n) <= within_m else None


def drop_misses(run_dir: str | Path) -> tuple[int, list[dict]]:
    """(drops, one dict per missed drop) of one run's log."""
    from mission.logread import read_run
    from mission.score import drop_hit

    log = read_run(run_dir)
    snaps = log.topic("/truth/fires")
    events = [p for _, p in log.topic("/truth/events")]
    out_t = {e["spot_id"]: float(e["t"]) for e in events if e.get("kind") == "out"}
    drops = [(t, p) for t, p in log.tasks() if p.get("status") == "drop"]
    tracks = log.topic("/tracks")
    misses = []
    for t, p in drops:
        if drop_hit(events, t):  # the summary's hit rule
            continue
        pt = p["points"][p["drops_done"] - 1]
        rel_t = float(p.get("release_t_s", t))
        target = _nearest(pt["e_m"], pt["n_m"], _fires_at(snaps, float(p["dispatched_t"])), 80.0)
        row = {"run": Path(log.run_dir).name, "t": round(t, 1), "tanker": p["tanker"], "task_id": p["task_id"],
               "track_ids": pt.get("track_ids"), "target_spot": None if target is None else target[0],
               "target_out_s": None, "killed_by": None, "team_knew_s": None}
        if target is not None and target[0] in out_t and out_t[target[0]] <= rel_t:
            t_out = out_t[target[0]]
            row["target_out_s"] = round(rel_t - t_out, 1)
            row["killed_by"] = next((q["task_id"] for tq, q in drops if abs(tq - t_out) <= 1.0), None)
        ids = set(pt.get("track_ids", ()))
        last = max((tt for tt, q in tracks if tt <= t and any(x.get("id") in ids for x in q.get("tracks", []))),
                   default=None)
        if last is not None and last < t - 1.5:  # /tracks is published once a second
            row["team_knew_s"] = round(t - last, 1)
        live = _fires_at(snaps, rel_t)
        fe, fn = p.get("footprint_e_m"), p.get("footprint_n_m")
        if fe is not None and live:
            fh = math.radians(p.get("footprint_heading_deg", 0.0))
            nf = _nearest(fe, fn, live)
            row["fire_vs_footprint_m"] = [round(x, 1) for x in _frame(nf[1] - fe, nf[2] - fn, fh)]
            na = _nearest(pt["e_m"], pt["n_m"], live)
            ae, an, ah = pt["e_m"], pt["n_m"], pt["heading_rad"]
            row["fire_vs_aim_m"] = [round(x, 1) for x in _frame(na[1] - ae, na[2] - an, ah)]
            row["footprint_vs_aim_m"] = [round(x, 1) for x in _frame(fe - ae, fn - an, ah)]
        row["cause"] = ("target out before the drop" if row["target_out_s"] is not None
                        else "no fire near the aim at dispatch" if target is None else "footprint off the fire")
        misses.append(row)
    return len(drops), misses


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.flown_misses", description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="run directories (logs/<run-id>/) or .mcap files")
    args = ap.parse_args(argv)
    n_drops, causes = 0, Counter()
    for run in args.runs:
        n, misses = drop_misses(run)
        n_drops += n
        for m in misses:
            causes[m["cause"]] += 1
            print(json.dumps(m))
    print(f"{n_drops} drops, {sum(causes.values())} missed: " + ", ".join(f"{k} {v}" for k, v in causes.most_common()),
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
