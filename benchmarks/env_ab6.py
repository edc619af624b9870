"""Sixth speed round (branch ``env-speed``): the discrete-event environment, old tree against this one.

    PYTHONPATH=. python benchmarks/env_ab6.py c7d3f15 [EPISODES] [TRAIN_ROUNDS]

The old revision is unpacked with ``git archive`` into a temporary directory. Environment: both
trees are imported side by side in this process and fly masked myopic on the same world seeds,
alternating which goes first; the metrics must be equal and the medians are compared. Training:
``TRAIN_ROUNDS`` alternating subprocesses per tree, each training 6 episodes with the shipped
``sartsa_paper.pt`` settings after a 500-transition warm-up (``train_s_per_episode``).
"""

import importlib
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PKGS = ("contracts", "policy", "planner", "models", "estimators", "mission", "sitl", "benchmarks")
TRAIN = """
import dataclasses, tempfile
from pathlib import Path
from contracts.scenario import load_scenario
from policy.api import load_checkpoint, shipped_checkpoint
from policy.sartsa import TrainConfig
from policy.train import train
sc = load_scenario("paper")
tc = load_checkpoint(shipped_checkpoint(sc))[1]["train_config"]
names = {f.name for f in dataclasses.fields(TrainConfig)}
cfg = TrainConfig(**{k: v for k, v in tc.items() if k in names})
cfg = dataclasses.replace(cfg, episodes=6, warmup_transitions=500, eval_every=0)
with tempfile.TemporaryDirectory() as d:
    print(train(sc, cfg, Path(d), quiet=True, checkpoint_every=10**9)["train_s_per_episode"])
"""


def unpack(rev: str, into: Path) -> None:
    tar = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True, capture_output=True).stdout
    with tarfile.open(fileobj=BytesIO(tar)) as t:
        t.extractall(into, filter="data")


def load(root: Path):
    for k in list(sys.modules):
        if k.split(".")[0] in PKGS:
            del sys.modules[k]
    sys.path.insert(0, str(root))
    try:
        mods = [importlib.import_module(m) for m in
                ("contracts.scenario", "policy.discrete_event", "policy.baselines", "policy.rollout")]
    finally:
        sys.path.remove(str(root))
    assert mods[1].__file__.startswith(str(root)), mods[1].__file__
    return mods


def env_ab(old: Path, scenario: str, n: int) -> None:
    sides = {}
    for name, root in (("old", old), ("new", ROOT)):
        sc_mod, de, bl, ro = load(root)
        core = de.FirefightCore(sc_mod.load_scenario(scenario))
        ro.run_policy_episode(core, 30_000_000, bl.MaskedMyopic(), np.random.default_rng(0))  # warm-up
        sides[name] = (core, bl.MaskedMyopic(), ro.run_policy_episode)
    ts, same = {"old": [], "new": []}, True
    for k in range(n):
        res = {}
        for name in (("old", "new") if k % 2 == 0 else ("new", "old")):
            core, pol, run = sides[name]
            t0 = time.perf_counter()
            m, _ = run(core, 30_000_100 + k, pol, np.random.default_rng(k))
            ts[name].append(time.perf_counter() - t0)
            res[name] = tuple(m.__dict__.values())
        same &= res["old"] == res["new"]
    mo, mn = statistics.median(ts["old"]), statistics.median(ts["new"])
    paired = statistics.median(a / b for a, b in zip(ts["old"], ts["new"]))
    print(f"{scenario}, myopic-masked, {n} paired episodes: metrics identical {same}; median s/episode old "
          f"{mo:.4f} new {mn:.4f}; ratio of medians {mo / mn:.3f}, median paired ratio {paired:.3f}", flush=True)


def train_ab(old: Path, rounds: int) -> None:
    ts = {"old": [], "new": []}
    for _ in range(rounds):
        for name, root in (("old", old), ("new", ROOT)):
            env = {**os.environ, "PYTHONPATH": "."}
            out = subprocess.run([sys.executable, "-c", TRAIN], cwd=root, env=env, check=True, capture_output=True,
                                 text=True).stdout
            ts[name].append(float(out.split()[-1]))
    mo, mn = statistics.median(ts["old"]), statistics.median(ts["new"])
    print(f"training as shipped, {rounds} alternating rounds: median s/episode old {mo:.4f} new {mn:.4f}; "
          f"ratio {mo / mn:.3f} (old {ts['old']}, new {ts['new']})", flush=True)


def main(argv: list[str]) -> int:
    rev = argv[0]
    n = int(argv[1]) if len(argv) > 1 else 40
    rounds = int(argv[2]) if len(argv) > 2 else 5
    with tempfile.TemporaryDirectory() as d:
        old = Path(d)
        unpack(rev, old)
        env_ab(old, "paper", n)
        env_ab(old, "demo", max(n // 2, 1))
        train_ab(old, rounds)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
