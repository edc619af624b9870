"""Fly a one-decision look-ahead over masked myopic, paired with masked myopic (PREREGISTRATION_LOOKAHEAD.md).

    PYTHONPATH=. python docs/results/issue14/headroom/lookahead.py --worlds 0:3 --out logs/issue14/headroom/look0.json

At every decision with more than one allowed option, the look-ahead takes each allowed option in
``REPS`` copies of the environment (common random numbers, as ``rollout_data.py``), lets masked myopic
fly each copy to the end, and takes the option with the best mean discounted reward. The copies
hold the world's truth, undiscovered fires included, so this policy is clairvoyant: an optimistic
figure for what any one-step improvement of masked myopic that sees only its observation can gain.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from rollout_data import REPS, allowed_options, branch  # noqa: E402

from contracts.scenario import load_scenario  # noqa: E402
from policy.baselines import MaskedMyopic  # noqa: E402
from policy.discrete_event import FirefightCore  # noqa: E402

WORLD_SEED_BASE = 60_000_000  # fresh worlds: not the rollout data's, training's or evaluation's


def episode(sc, seed: int, look: bool) -> dict:
    pol = MaskedMyopic()
    rng = np.random.default_rng(0)
    core = FirefightCore(sc)
    core.reset(seed)
    n = changed = 0
    while not core.done:
        inp = core.observation_input()
        a = base = pol.act(inp, rng)
        opts = allowed_options(inp)
        if look and len(opts) > 1:
            g = [np.mean([branch(core, o, seed, n, r, pol, rng) for r in range(REPS)]) for o in opts]
            a = opts[int(np.argmax(g))]
            changed += a != base
        core.step(a)
        n += 1
    m = core.metrics()
    return {"discounted_reward": m.discounted_reward, "t_find_all_s": m.t_find_all_s,
            "t_extinguish_all_s": m.t_extinguish_all_s, "decisions": n, "changed": changed}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--worlds", required=True)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    k0, k1 = map(int, args.worlds.split(":"))
    sc = load_scenario("paper")
    rows = []
    for k in range(k0, k1):
        t0 = time.perf_counter()
        base = episode(sc, WORLD_SEED_BASE + k, look=False)
        la = episode(sc, WORLD_SEED_BASE + k, look=True)
        rows.append({"world": k, "myopic_masked": base, "lookahead": la, "wall_s": time.perf_counter() - t0})
        print(f"world {k}: masked myopic {base['discounted_reward']:.2f}, look-ahead {la['discounted_reward']:.2f} "
              f"({la['changed']} of {la['decisions']} decisions changed), {rows[-1]['wall_s']:.0f} s", flush=True)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
