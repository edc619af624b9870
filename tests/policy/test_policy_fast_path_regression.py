"""The compiled acting path changes no result (issue 14, prediction/training speed).

Acting and training use the compiled encoder (``policy.relative.FastEncoderV2``, with the
planner's T_UB column from ``policy.durations.planner_bound_nb`` inside its kernel). A second
computation: the same episodes with the readable encoders (``policy.sartsa.featurize_reference``:
``policy.relative`` + ``policy.encoding`` + ``policy.durations.planner_service_bounds``, numpy).
Same seed: the same action sequence, Q values, episode metrics, and, for a short training run,
the same metrics rows and the same weights, bit for bit.
"""

import csv
import dataclasses
from pathlib import Path

import numpy as np
import torch

import policy.sartsa as sartsa
from contracts.scenario import load_scenario
from policy.api import load_policy
from policy.discrete_event import FirefightCore
from policy.train import train


def _greedy_episode(core, seed, q_of):
    core.reset(seed)
    actions, qs = [], []
    while not core.done:
        q = q_of(core.observation_input())
        a = int(np.argmax(q))
        actions.append(a)
        qs.append(q)
        core.step(a)
    return actions, qs, core.metrics()


def test_greedy_paper_episode_is_the_same_with_the_readable_encoders():
    sc = load_scenario("paper")
    pol = load_policy("sartsa", sc)
    core = FirefightCore(sc)

    def reference(inp):
        f = sartsa.featurize_reference(inp, pol.team, pol.net.pool_cells, pol.explore_return)
        return pol._q.q_all(f.obs_index, f.obs_value, f.g, f.cells, f.f)

    fast = _greedy_episode(core, 30_000_007, pol.q_values)
    ref = _greedy_episode(core, 30_000_007, reference)
    assert fast[0] == ref[0]  # the action sequence
    assert len(fast[0]) > 200 and len(set(fast[0])) > 3  # a real episode with exploits
    assert all(np.array_equal(a, b) for a, b in zip(fast[1], ref[1]))
    assert fast[2] == ref[2]  # every metric, exactly
    assert dataclasses.asdict(fast[2])["n_drops"] > 0


def _train_rows_and_weights(tmp: Path, sc):
    cfg = sartsa.TrainConfig(episodes=3, warmup_transitions=200, updates_per_episode=4, eval_every=0, seed=4)
    train(sc, cfg, tmp, quiet=True, checkpoint_every=10**9)
    with open(tmp / "metrics.csv") as fh:
        rows = [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]
    return rows, torch.load(tmp / "checkpoint.pt", weights_only=True)["state_dict"]


def test_short_training_run_is_the_same_with_the_readable_encoders(tmp_path, monkeypatch):
    sc = load_scenario("paper")
    fast_rows, fast_w = _train_rows_and_weights(tmp_path / "fast", sc)
    monkeypatch.setattr(sartsa.Learner, "featurize",
                        lambda self, inp, team: sartsa.featurize_reference(inp, team, self.net.pool_cells))
    ref_rows, ref_w = _train_rows_and_weights(tmp_path / "ref", sc)
    assert fast_rows == ref_rows
    assert any(r["loss"] for r in fast_rows)  # replay updates happened
    assert fast_w.keys() == ref_w.keys()
    assert all(torch.equal(fast_w[k], ref_w[k]) for k in fast_w)


def test_a_map_of_the_same_cell_count_but_another_shape_is_still_refused_when_its_inputs_do_not_fit():
    """The index check is skipped only where no index can reach the net's input count."""
    import pytest

    from policy.api import PolicyError
    from policy.encoding import KnownFire, MapSpec, ObservationInput, TankerInfo

    sc = load_scenario("paper")
    pol = load_policy("sartsa", sc)
    tankers = (TankerInfo(0.0, 0.0, 0.0, 2, 0.5, 3000.0),)
    long_thin = MapSpec(10_000, 1, 10.0)  # the same 10 000 cells in one row: far more coarse inputs
    far = ObservationInput(0.0, long_thin, (KnownFire(0, 99_000.0, 5.0, 800.0, 3.0, 0, False),), ((99_500.0, 5.0),),
                           tankers, 0)
    with pytest.raises(PolicyError, match="needs more"):
        pol.q_values(far)
    tall = MapSpec(50, 200, 10.0)  # fewer coarse inputs than the net has: never refused
    inp = ObservationInput(0.0, tall, (KnownFire(0, 450.0, 1900.0, 800.0, 3.0, 0, False),), ((5.0, 5.0),), tankers, 0)
    assert pol.q_values(inp).shape == (2,)
