"""The shipped checkpoints evaluate exactly as they did before the experiments were removed.

The numbers below are the ``per_trial`` values of ``--json F``, measured at git tag
``experiments-round3`` (main before issue 12 step 5, the state docs/results reproduce from) in a
detached worktree of that tag::

    git worktree add --detach /tmp/tag experiments-round3 && cd /tmp/tag
    python -m policy.evaluate --scenario paper --trials 2 --seed 1 --policies sartsa,myopic,coop,egreedy:0.5 \\
        --report /tmp/r --json paper.json      # likewise demo and test with --trials 3

After the removal they are reproduced bit for bit, also after issue 13 set the shipped process
noise to zero (the environment's track spread reads ``estimator.q_pos_m2_s``): on these trials no
decision changed (a third paper trial does change: sartsa's 3-trial mean moves 67.2459 -> 67.1935);
the tolerance only allows for another
machine's last-bit float differences (one changed decision moves them by far more).

Issue 14 renamed that scenario ``paper_v1`` (with ``sartsa_paper_v1.pt``) and made the planner's
dispatch the environment's default; these numbers are the v1 environment's
(``policy.discrete_event.LEGACY_ENV``: point-mass dispatch, scout held until T_UB). It also
retrained the demo checkpoint in the current environment: the tag's demo checkpoint is now
``sartsa_demo_v1.pt`` (the same file, renamed; docs/results/demo/, scout_battery/ and
training_demo_v1/ were made with it) and keeps the tag's numbers; the new ``sartsa_demo.pt`` is
pinned separately (:data:`SHIPPED_DEMO`), in the environment it was trained in.
"""

import pytest

from contracts.scenario import load_scenario
from policy.api import CHECKPOINT_DIR
from policy.discrete_event import LEGACY_ENV, EnvConfig
from policy.evaluate import evaluate

METRICS = ("discounted_reward", "t_find_all_s", "t_extinguish_all_s")
TRIALS = {"paper_v1": 2, "demo": 3, "test": 3}
AT_TAG = {
    "paper_v1": {  # 2 trials (the scenario was called "paper" then)
        "sartsa": {
            "discounted_reward": [67.99381566267427, 67.54584115935502],
            "t_find_all_s": [11734.717265993142, 11694.112282332208],
            "t_extinguish_all_s": [11797.506960609735, 15342.461350636502],
        },
        "myopic": {
            "discounted_reward": [69.37333067416787, 68.72817784711768],
            "t_find_all_s": [11538.652466955267, 11178.061893108143],
            "t_extinguish_all_s": [11600.95942798408, 11203.062716795966],
        },
        "coop": {
            "discounted_reward": [69.3120737736074, 68.0764149185851],
            "t_find_all_s": [11674.583936674506, 11108.943874354236],
            "t_extinguish_all_s": [11736.422594323507, 11154.095582212396],
        },
        "egreedy:0.5": {
            "discounted_reward": [63.07421401227518, 60.96492086293302],
            "t_find_all_s": [13553.396910161397, 11311.25538002776],
            "t_extinguish_all_s": [14076.115116497696, 18337.72036440399],
        },
    },
    "demo": {  # 3 trials
        "sartsa": {
            "discounted_reward": [79.1466883146706, 76.92907668032178, 80.73865511012629],
            "t_find_all_s": [326.40495496777294, 290.6157194287951, 259.8158020255546],
            "t_extinguish_all_s": [360.0468060158234, 329.51813213272675, 307.8099306412397],
        },
        "myopic": {
            "discounted_reward": [79.1466883146706, 76.97000353975429, 79.9839272788309],
            "t_find_all_s": [326.40495496777294, 290.59557290628095, 260.33466261470517],
            "t_extinguish_all_s": [360.0468060158234, 329.48794634695446, 331.72460526295765],
        },
    },
    "test": {  # 3 trials
        "sartsa": {
            "discounted_reward": [80.91191961137433, 85.66107932100249, 87.51480233702765],
            "t_find_all_s": [211.7031130053434, 178.98137211540575, 132.55024360201037],
            "t_extinguish_all_s": [211.7031130053434, 201.32995155642055, 155.10075916822095],
        },
        "myopic": {
            "discounted_reward": [80.91191961137433, 85.66107932100249, 87.51480233702765],
            "t_find_all_s": [211.7031130053434, 178.98137211540575, 132.55024360201037],
            "t_extinguish_all_s": [211.7031130053434, 201.32995155642055, 155.10075916822095],
        },
    },
}


#: The tag's checkpoint where the shipped name now holds another one (spec at the tag -> today's).
RENAMED = {("demo", "sartsa"): str(CHECKPOINT_DIR / "sartsa_demo_v1.pt")}

#: ``policy/checkpoints/sartsa_demo.pt`` retrained under issue 14's decision flow
#: (docs/results/training_demo/): the planner's dispatch, the scout free during service
#: (``EnvConfig()``), 3 trials, seed 1, measured when it was shipped (same trials as above;
#: myopic for the same worlds in this environment).
SHIPPED_DEMO = {
    "sartsa": {
        "discounted_reward": [58.8238707130962, 52.632002883953035, 57.406263853105635],
        "t_find_all_s": [865.0744360139671, 430.62408671345065, 448.6060958772334],
        "t_extinguish_all_s": [1135.8536605394593, 1215.2847214455032, 1091.4586900551872],
    },
    "myopic": {
        "discounted_reward": [58.04188621848649, 48.8309199585529, 59.22246192331389],
        "t_find_all_s": [933.096755838736, 1138.5029410747068, 606.8247894869667],
        "t_extinguish_all_s": [1233.7500804419587, 1438.415575856917, 921.0282385539424],
    },
}


@pytest.mark.parametrize("name", sorted(AT_TAG))
def test_shipped_checkpoints_and_baselines_give_the_tags_evaluation_numbers(name):
    specs = {spec: RENAMED.get((name, spec), spec) for spec in AT_TAG[name]}
    res = evaluate(load_scenario(name), list(specs.values()), TRIALS[name], seed=1, quiet=True, env=LEGACY_ENV)
    assert res["world_seeds"][0] == 20_001_000  # EVAL_SEED_BASE + 1000 * seed, as at the tag
    for spec, now in specs.items():
        got = res["policies"][now]["per_trial"]
        for m in METRICS:
            assert got[m] == pytest.approx(AT_TAG[name][spec][m], rel=1e-9, abs=1e-9), (name, spec, m)


def test_the_retrained_demo_checkpoint_evaluates_as_when_it_was_shipped():
    assert EnvConfig() == EnvConfig(dispatch="planner", during_service="explore")
    res = evaluate(load_scenario("demo"), list(SHIPPED_DEMO), 3, seed=1, quiet=True, env=EnvConfig())
    for spec, want in SHIPPED_DEMO.items():
        got = res["policies"][spec]["per_trial"]
        for m in METRICS:
            assert got[m] == pytest.approx(want[m], rel=1e-9, abs=1e-9), (spec, m)
