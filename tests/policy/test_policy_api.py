"""Policy API for the ground station, CLI error handling, statistics and the evaluation report."""

import json

import numpy as np
import pytest
from scipy import stats

from contracts.scenario import load_scenario
from policy import PolicyError, load_policy
from policy.api import CHECKPOINT_DIR, DEFAULT_CHECKPOINT
from policy.baselines import CoopGreedy, EpsilonGreedy, Myopic
from policy.discrete_event import FirefightCore
from policy.evaluate import add_stats, evaluate, run_sweep, write_report, write_sweep_report
from policy.evaluate import main as evaluate_main
from policy.stats import compare_groups, holm
from policy.train import main as train_main


def test_specs_build_the_named_policies():
    sc = load_scenario("test")
    assert isinstance(load_policy("myopic", sc), Myopic)
    assert isinstance(load_policy("coop", sc), CoopGreedy)
    assert load_policy("egreedy:0.8", sc).eps == 0.8
    for bad in ("egreedy:x", "egreedy:1.5", "nonsense"):
        with pytest.raises(PolicyError):
            load_policy(bad, sc)


def test_missing_and_corrupt_checkpoints_raise_policy_error_naming_the_path(tmp_path):
    sc = load_scenario("test")
    missing = tmp_path / "nope.pt"
    with pytest.raises(PolicyError, match="nope.pt"):
        load_policy(str(missing), sc)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"\x80\x04 this is not a checkpoint")
    with pytest.raises(PolicyError, match="bad.pt"):
        load_policy(str(bad), sc)


def test_shipped_checkpoint_is_small_and_drives_the_paper_scenario():
    assert DEFAULT_CHECKPOINT.is_file()
    assert sum(p.stat().st_size for p in DEFAULT_CHECKPOINT.parent.glob("*")) <= 20 * 2**20  # all shipped
    sc = load_scenario("paper")
    pol = load_policy("sartsa", sc)
    assert pol.meta["scenario_name"] == "paper" and pol.meta["episodes_done"] >= 1
    core = FirefightCore(sc)
    core.reset(123)
    for _ in range(30):
        a = pol.act(core.observation_input(), np.random.default_rng(0))
        assert 0 <= a <= len(core.tracks)
        core.step(a)
    with pytest.raises(PolicyError, match="cells"):  # the paper checkpoint on the 30 x 30 test map
        load_policy(str(DEFAULT_CHECKPOINT), load_scenario("test"))
    for name in ("demo", "test"):  # every shipped scenario flies "sartsa" from its own checkpoint
        assert load_policy("sartsa", load_scenario(name)).meta["scenario_name"] == name


def test_clis_report_bad_input_without_a_traceback(tmp_path, capsys):
    rc = evaluate_main(["--scenario", "test", "--trials", "3", "--policies", str(tmp_path / "x.pt"),
                        "--report", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "x.pt" in err and "Traceback" not in err
    rc = train_main(["--scenario", "no_such_scenario", "--episodes", "2", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "no_such_scenario" in err and "Traceback" not in err


def test_holm_matches_the_textbook_step_down():
    p = [0.01, 0.04, 0.03, 0.005]
    # sorted: 0.005*4 = 0.02, 0.01*3 = 0.03, 0.03*2 = 0.06, 0.04*1 = 0.04 -> monotone 0.06
    assert holm(p) == pytest.approx([0.03, 0.06, 0.06, 0.02])


def test_compare_groups_finds_a_real_shift_and_not_a_null_one():
    rng = np.random.default_rng(0)
    a, b, c = rng.normal(10, 1, 60), rng.normal(9, 1, 60), rng.normal(10, 1, 60)
    st = compare_groups({"a": list(a), "b": list(b), "c": list(c)}, "a")
    assert st["tukey"]["b"]["p"] < 1e-3 and st["tukey"]["c"]["p"] > 0.01
    assert st["anova"]["p"] == pytest.approx(stats.f_oneway(a, b, c).pvalue)
    assert st["mannwhitney_holm"]["b"]["p_holm"] < 1e-3


def test_paired_comparison_sees_a_shift_that_the_worlds_spread_hides_from_the_unpaired_tests():
    """Worlds differ by a lot (sd 10), the policies by a constant 0.5 with a little noise: only the paired
    tests can see it. The paired t p-value is checked against t = mean / SE from numpy and the t law."""
    rng = np.random.default_rng(1)
    world = rng.normal(50, 10, 40)
    a, b = world + 0.5 + rng.normal(0, 0.3, 40), world + rng.normal(0, 0.3, 40)
    null = world + rng.normal(0, 0.3, 40)
    st = compare_groups({"a": list(a), "b": list(b), "n": list(null)}, "a", paired=True)
    assert st["mannwhitney_holm"]["b"]["p_holm"] > 0.5 and st["tukey"]["b"]["p"] > 0.5  # unpaired: blind
    pb = st["paired"]["b"]
    x = a - b
    t = x.mean() / (x.std(ddof=1) / np.sqrt(len(x)))
    assert pb["diff"] == pytest.approx(x.mean()) and pb["se"] == pytest.approx(x.std(ddof=1) / np.sqrt(40))
    assert pb["p_t"] == pytest.approx(2 * stats.t.sf(abs(t), df=39))
    assert pb["p_t"] < 1e-6 and pb["p_wilcoxon_holm"] < 1e-6
    null_only = compare_groups({"b": list(b), "n": list(null)}, "b", paired=True)["paired"]["n"]
    assert null_only["p_t"] > 0.01 and null_only["p_wilcoxon_holm"] > 0.01
    assert "paired" not in compare_groups({"a": list(a), "b": list(b)}, "a")
    with pytest.raises(ValueError, match="equal group sizes"):
        compare_groups({"a": list(a), "b": list(b[:30])}, "a", paired=True)


def test_evaluation_report_and_json_on_a_small_run(tmp_path):
    sc = load_scenario("test")
    res = evaluate(sc, ["coop", "myopic", "egreedy:0.5"], 4, seed=2, quiet=True)
    add_stats(res, "coop")
    path = write_report(res, tmp_path, "coop", "cmd")
    text = path.read_text()
    assert "Tukey" in text and "Kruskal" in text and "Verdict" in text and (tmp_path / "evaluation_bars.png").is_file()
    assert "Wilcoxon signed-rank" in text
    assert set(res["stats"]["discounted_reward"]["paired"]) == {"myopic", "egreedy:0.5"}
    g = res["policies"]["myopic"]
    assert len(g["per_trial"]["discounted_reward"]) == 4
    assert g["mean"]["discounted_reward"] == pytest.approx(np.mean(g["per_trial"]["discounted_reward"]))
    rc = evaluate_main(["--scenario", "test", "--trials", "3", "--policies", "coop,myopic", "--seed", "1",
                        "--report", str(tmp_path / "r"), "--json", str(tmp_path / "r.json"), "--quiet"])
    assert rc == 0
    data = json.loads((tmp_path / "r.json").read_text())
    assert set(data["policies"]) == {"coop", "myopic"} and data["trials"] == 3


def test_sweep_code_path_runs(tmp_path):
    sw = run_sweep(load_scenario("test"), "fov", trials=2, seed=0, episodes=2, out_dir=tmp_path, quiet=True)
    assert [r["config"] for r in sw["rows"]] == ["FOV 1x1", "FOV 3x3", "FOV 5x5"]
    assert all(r["train_s_per_episode"] > 0 and r["prediction_s_per_episode"] >= 0 for r in sw["rows"])
    # the report goes into a --report directory that does not exist yet (it used to fail there, after the
    # rows had been trained and evaluated)
    path = write_sweep_report(sw, tmp_path / "new" / "report", "python -m policy.evaluate --sweep fov")
    table = [ln for ln in path.read_text().splitlines() if ln.startswith("| FOV")]
    assert [ln.split(" | ")[0] for ln in table] == ["| FOV 1x1", "| FOV 3x3", "| FOV 5x5"]
    for r, ln in zip(sw["rows"], table):  # the paired difference against myopic, from the per-trial values
        d = np.array(r["reward_per_trial"]) - np.array(r["myopic_reward_per_trial"])
        assert r["diff_vs_myopic"] == pytest.approx(d.mean()) and len(d) == 2
        assert r["diff_vs_myopic_se"] == pytest.approx(abs(d[0] - d[1]) / 2)  # sd of two values / sqrt(2)
        assert r["reward_mean"] - r["myopic_reward_mean"] == pytest.approx(r["diff_vs_myopic"])
        assert f"{r['diff_vs_myopic']:+.2f} ({r['diff_vs_myopic_se']:.2f})" in ln


def test_sweep_rows_train_like_a_checkpoint(tmp_path):
    """``--sweep-train-like``: every row's fresh training uses the checkpoint's learner settings (read
    back from each row's own checkpoint), with the sweep's episodes and seed."""
    from policy.api import load_checkpoint
    from policy.evaluate import learner_like

    shipped = load_checkpoint(CHECKPOINT_DIR / "sartsa_paper.pt")[1]["train_config"]
    like = learner_like(str(CHECKPOINT_DIR / "sartsa_paper.pt"))
    sw = run_sweep(load_scenario("test"), "exploration", trials=2, seed=3, episodes=2, out_dir=tmp_path, quiet=True,
                   learner=like)
    assert sw["train_config"]["episodes"] == 2 and sw["credit"] == shipped["credit"]
    for run in sorted((tmp_path / "sweep_exploration").iterdir()):
        tc = load_checkpoint(run / "checkpoint.pt")[1]["train_config"]
        assert (tc["episodes"], tc["seed"], tc["eval_every"]) == (2, 3, 0)
        for k in ("credit", "mask_serviced", "target", "explore_return", "updates_per_episode", "lr", "batch_size"):
            assert tc[k] == shipped[k], k
    assert shipped["mask_serviced"] and shipped["explore_return"]  # the check above is not about defaults
    with pytest.raises(PolicyError, match="nope.pt"):
        learner_like(str(tmp_path / "nope.pt"))


def test_epsilon_greedy_frequencies():
    from policy.encoding import KnownFire, MapSpec, ObservationInput

    fires = tuple(KnownFire(i, 10.0 * i, 5.0, 500.0, 1.0, 0, False) for i in range(4))
    inp = ObservationInput(0.0, MapSpec(10, 10, 10.0), fires, ((0.0, 0.0),), (), 0)
    rng = np.random.default_rng(0)
    acts = np.array([EpsilonGreedy(0.6).act(inp, rng) for _ in range(4000)])
    assert abs((acts > 0).mean() - 0.6) < 0.03
    assert np.all(np.abs(np.bincount(acts[acts > 0], minlength=5)[1:] / (acts > 0).sum() - 0.25) < 0.03)


@pytest.mark.parametrize("arch, train_config, needle", [
    ({"encoder": "landscape-v1"}, {}, "'landscape-v1'"),
    ({"encoder": "coarse-relative-v3", "n_action_features": 10}, {}, "'coarse-relative-v3'"),
    ({"encoder": None}, {}, "'landscape-v1'"),  # round 1 wrote no encoder field: the full-grid one
    ({}, {"credit": "split"}, "'split'"),
    ({}, {"credit": "finder"}, "'finder'"),
])
def test_a_checkpoint_of_a_removed_experiment_is_a_clear_error(tmp_path, arch, train_config, needle):
    import torch

    ck = torch.load(DEFAULT_CHECKPOINT.with_name("sartsa_test.pt"), map_location="cpu", weights_only=True)
    ck["arch"].update(arch)
    if ck["arch"]["encoder"] is None:
        del ck["arch"]["encoder"]
    ck["meta"]["train_config"].update(train_config)
    path = tmp_path / "old.pt"
    torch.save(ck, path)
    with pytest.raises(PolicyError, match="removed") as err:
        load_policy(str(path), load_scenario("test"))
    assert needle in str(err.value) and "old.pt" in str(err.value) and "experiments-round3" in str(err.value)


def test_train_config_has_one_encoder_and_the_two_shipped_credit_modes():
    from policy.sartsa import CREDITS, TrainConfig

    assert CREDITS == ("own", "team") and TrainConfig().credit == "own"
    for gone in ("split", "finder"):
        with pytest.raises(ValueError, match=gone):
            TrainConfig(credit=gone)
    for gone in ("encoder", "guide", "gamma_unit"):
        with pytest.raises(TypeError):
            TrainConfig(**{gone: "x"})


_FIRST_DECISION = r"""
import json, sys
import numba
from contracts.scenario import load_scenario
from policy import load_policy
from policy.encoding import KnownFire, MapSpec, ObservationInput, TankerInfo
import planner.dubins, policy.api, policy.durations, policy.qnet, policy.relative

def compiled():
    mods = (planner.dubins, policy.api, policy.durations, policy.qnet, policy.relative)
    return {f"{m.__name__}.{k}": len(v.signatures) for m in mods
            for k, v in vars(m).items() if isinstance(v, numba.core.registry.CPUDispatcher)}

sc = load_scenario(sys.argv[1])
pol = load_policy("sartsa", sc)
before = compiled()
side = sc.map.width_cells
inp = ObservationInput(12.0, MapSpec(side, sc.map.height_cells, sc.map.cell_size_m),
                       (KnownFire(0, 300.0, 250.0, 120.0, 2.0, 0, False, 0),
                        KnownFire(1, 80.0, 400.0, 60.0, 1.0, 0, True, 3)),
                       ((100.0, 100.0), (200.0, 50.0)),
                       (TankerInfo(-900.0, -300.0, 0.0, 4, heading_rad=0.5, battery_left_s=3000.0),
                        TankerInfo(-500.0, 200.0, 40.0, 2, heading_rad=2.0, battery_left_s=1000.0)), 1)
pol.act(inp, None)
print(json.dumps({"before": before, "after": compiled()}))
"""


@pytest.mark.parametrize("scenario", ["demo", "paper"])
def test_loading_the_shipped_policy_readies_every_kernel_its_first_decision_uses(scenario):
    """The load-time warm-up covers the decision path (encoder, Q kernel, act's one compiled call and, for
    tankers with a pose, the planner's compiled Dubins bound): in a fresh process, the first real decision after
    ``load_policy`` adds no compiled signature to any numba kernel (no compile or cache load
    inside the mission's first decision)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, "-c", _FIRST_DECISION, scenario], cwd=repo, capture_output=True, text=True,
                         env=dict(os.environ, PYTHONPATH=str(repo)), timeout=300)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout.strip().splitlines()[-1])
    grown = {k: (res["before"].get(k, 0), n) for k, n in res["after"].items() if n != res["before"].get(k, 0)}
    assert not grown, grown
    assert any(n > 0 for n in res["before"].values())  # the warm-up did compile or load something
