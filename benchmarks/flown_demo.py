"""The flown mission's planner figures over seeds: ``python -m benchmarks.flown_demo [--seeds 1-5]``.

Flies ``python -m mission.ground_station --sitl --scenario demo --seed S`` for each seed (the shipped
scenario and policy, the SITL's own truth through the referee) and prints one Markdown row per
seed plus the pooled figures: T_UB coverage (share of finished sorties whose service time stayed
within their T_UB), drops per sortie and drop accuracy (share of drops whose footprint held a live
fire), as the mission summary reports them. Used for issue 13's before/after table in
docs/PLANNER.md; takes about a minute of wall time per seed on a 2-core machine.

``--zenoh-listen ENDPOINT`` is passed to each ground station (default: the ground station's
``tcp/127.0.0.1:7447``; give another port on a shared machine), ``--log-dir DIR`` keeps the runs'
logs (MCAP, for ``python -m mission.analyze``; default: a temporary directory, deleted), and
``--during-service explore|hold`` is the ground station's (default: its own, explore).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from policy.dispatch import DURING_SERVICE


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-", 1)
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def fly(seed: int, scenario: str, workdir: Path, extra: tuple[str, ...] = (), log_dir: Path | None = None) -> dict:
    out = workdir / f"summary-{seed}.json"
    cmd = [sys.executable, "-m", "mission.ground_station", "--sitl", "--scenario", scenario, "--seed", str(seed),
           "--log-dir", str(log_dir or workdir / "logs"), "--summary-json", str(out), *extra]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    if r.returncode != 0:
        raise RuntimeError(f"seed {seed}: exit {r.returncode}: {r.stderr[-800:]}")
    return json.loads(out.read_text())


def table(rows: list[dict]) -> str:
    lines = ["| seed | fires out | time to extinguish all (s) | sorties | drops | drops/sortie | T_UB coverage | "
             "drop accuracy |", "|---|---|---|---|---|---|---|---|"]
    for d in rows:
        lines.append(f"| {d['seed']} | {d['fires_out']}/{d['fires_total']} | {d['time_to_extinguish_all_s']} | "
                     f"{d['sorties']} | {d['drops']} | {d['drops'] / max(d['sorties'], 1):.2f} | "
                     f"{_f(d['t_ub_coverage'])} | {_f(d['drop_accuracy'])} |")
    sorties = sum(d["sorties"] for d in rows)
    drops = sum(d["drops"] for d in rows)
    # (coverage, the sorties it counts: finished, with a drop; older summaries: all sorties) per run
    cov_n = [(d["t_ub_coverage"], d.get("t_ub_sorties", d["sorties"])) for d in rows if d["t_ub_coverage"] is not None]
    n_cov = sum(n for _, n in cov_n)
    coverage = sum(c * n for c, n in cov_n) / max(n_cov, 1)
    acc = [d["drop_accuracy"] * d["drops"] for d in rows if d["drop_accuracy"] is not None]
    lines.append(f"| all | {sum(d['fires_out'] for d in rows)}/{sum(d['fires_total'] for d in rows)} | | {sorties} | "
                 f"{drops} | {drops / max(sorties, 1):.2f} | {coverage:.3f} (sortie-weighted) | "
                 f"{sum(acc) / max(drops, 1):.3f} (drop-weighted) |")
    return "\n".join(lines)


def _f(x) -> str:
    return "n/a" if x is None else f"{x:.3f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.flown_demo", description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1-5")
    ap.add_argument("--scenario", default="demo")
    ap.add_argument("--json", default=None, help="also write the summaries here")
    ap.add_argument("--zenoh-listen", default=None, metavar="ENDPOINT",
                    help="each ground station's --zenoh-listen (default its own, tcp/127.0.0.1:7447)")
    ap.add_argument("--log-dir", default=None, help="keep the runs' logs here (default: a temporary directory)")
    ap.add_argument("--during-service", choices=DURING_SERVICE, default=None,
                    help="the ground station's --during-service (default its own)")
    ap.add_argument("--policy", default=None, help="the ground station's --policy (default its own, sartsa)")
    args = ap.parse_args(argv)
    extra: tuple[str, ...] = ()
    if args.policy:
        extra += ("--policy", args.policy)
    if args.zenoh_listen:
        extra += ("--zenoh-listen", args.zenoh_listen)
    if args.during_service:
        extra += ("--during-service", args.during_service)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for s in _seeds(args.seeds):
            rows.append(fly(s, args.scenario, Path(tmp), extra, Path(args.log_dir) if args.log_dir else None))
            print(f"seed {s}: done", file=sys.stderr)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
