"""``python -m sitl.worldrun``: advance the fire world alone and print how it evolves.

Useful to look at a scenario's fire behaviour without flying anything.
"""

from __future__ import annotations

import argparse
import sys

from contracts.scenario import ScenarioError, load_scenario
from models.world import FireWorld

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl.worldrun", description=__doc__)
    ap.add_argument("--scenario", default="demo", help="shipped name or TOML path")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--duration-s", type=float, default=1800.0)
    ap.add_argument("--step-s", type=float, default=60.0)
    args = ap.parse_args(argv)
    try:
        sc = load_scenario(args.scenario)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    world = FireWorld(sc, seed=args.seed)
    print(f"scenario {sc.name} seed {world.seed} terrain {world.terrain_id}: "
          f"{sc.map.width_m:.0f} m x {sc.map.height_m:.0f} m, {world.n_alive} spots")
    t = 0.0
    while t < args.duration_s:
        t = min(t + args.step_s, args.duration_s)
        events = world.advance_to(t)
        inten = world.intensities()
        born = sum(e.kind == "ignite" for e in events)
        out = sum(e.kind == "out" for e in events)
        mean_i = float(inten.mean()) if len(inten) else 0.0
        print(f"t={t:7.0f} s  alive={world.n_alive:4d}  born={born:3d}  out={out:3d}  "
              f"mean I={mean_i:8.1f} kW/m  burnt cells={int(world.burnt.sum())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
