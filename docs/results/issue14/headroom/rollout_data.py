"""Paired rollouts of every option on masked myopic's own states (issue 14; PREREGISTRATION.md here).

    PYTHONPATH=. python docs/results/issue14/headroom/rollout_data.py --worlds 0:40 \
        --out logs/issue14/headroom/part0.pkl

Masked myopic (``myopic-masked``, the strongest policy measured on ``paper``) flies world
``WORLD_SEED_BASE + k``. Every ``EVERY``-th of its decisions (offset ``k % EVERY``) with more than one
allowed option (explore, or a fire without a drop in flight) is a *sampled state*. There, for every
allowed option ``a`` and replicate ``r < REPS``, a deep copy of the environment takes ``a`` and then
masked myopic flies it to the end; the episode's discounted reward (from t = 0, the evaluation's
metric) is ``G[a, r]``. All options of one replicate share the environment's random streams from the
branch on (common random numbers: the copy's observation/detection RNG is reseeded with
``(world, decision, r)`` and the world's drop/spotting seed with ``(world, r)``, the same for every
option), so ``G[a, r] - G[base, r]`` is a low-variance sample of option ``a``'s advantage over masked
myopic's own choice in that state. Nothing here reads a learner.

Output: a pickle of ``{"states": [...], "meta": {...}}``; each state holds its world seed, decision
index, ``ObservationInput``, options, masked myopic's choice and ``G``.
"""

import argparse
import copy
import pickle
import time
from pathlib import Path

import numpy as np

from contracts.scenario import load_scenario
from policy.baselines import MaskedMyopic
from policy.discrete_event import FirefightCore

WORLD_SEED_BASE = 50_000_000  # disjoint from training (10_000_000 + ...) and evaluation (20_000_000 + ...) worlds
EVERY = 15
REPS = 4


def allowed_options(inp) -> list[int]:
    """Explore (0) and every fire without a drop in flight (the options ``policy.baselines.MaskedMyopic`` allows)."""
    return [0] + [i for i, f in enumerate(inp.fires, start=1) if not f.being_serviced]


def finish(core: FirefightCore, pol, rng) -> float:
    while not core.done:
        core.step(pol.act(core.observation_input(), rng))
    return core.metrics().discounted_reward


def branch(core: FirefightCore, action: int, world_seed: int, decision: int, r: int, pol, rng) -> float:
    c = copy.deepcopy(core)
    c.rng = np.random.default_rng([world_seed, 7_001, decision, r])
    c.world.seed = (world_seed * 16 + r) % (2**62)
    c.step(action)
    return finish(c, pol, rng)


def world_states(sc, k: int) -> list[dict]:
    pol = MaskedMyopic()
    rng = np.random.default_rng(0)  # unused by masked myopic (deterministic); the Policy interface needs one
    core = FirefightCore(sc)
    seed = WORLD_SEED_BASE + k
    core.reset(seed)
    out, n = [], 0
    while not core.done:
        inp = core.observation_input()
        base = pol.act(inp, rng)
        if n % EVERY == k % EVERY:
            opts = allowed_options(inp)
            if len(opts) > 1:
                g = np.array([[branch(core, a, seed, n, r, pol, rng) for r in range(REPS)] for a in opts])
                out.append({"world_seed": seed, "world": k, "decision": n, "t_s": core.t, "inp": inp,
                            "options": opts, "base": base, "G": g})
        core.step(base)
        n += 1
    final = core.metrics().discounted_reward
    for s in out:
        s["episode_decisions"] = n
        s["episode_reward"] = final
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--worlds", required=True, help="K0:K1, the world indices k (seed WORLD_SEED_BASE + k)")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    k0, k1 = map(int, args.worlds.split(":"))
    sc = load_scenario(args.scenario)
    states, t0 = [], time.perf_counter()
    for k in range(k0, k1):
        states += world_states(sc, k)
        print(f"world {k}: {len(states)} states, {time.perf_counter() - t0:.0f} s", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"scenario": args.scenario, "worlds": [k0, k1], "every": EVERY, "reps": REPS,
            "world_seed_base": WORLD_SEED_BASE, "wall_s": time.perf_counter() - t0}
    args.out.write_bytes(pickle.dumps({"states": states, "meta": meta}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
