"""Evaluate policies (paper Sec. VI-B, Fig. 8, Fig. 9, Tables II-III).

    python -m policy.evaluate --scenario paper --trials 100 \
        --policies sartsa,myopic,coop,egreedy:0,egreedy:0.2,egreedy:0.4,egreedy:0.6,egreedy:0.8,egreedy:1 \
        --seed 1 --report docs/results --json docs/results/evaluation.json
    python -m policy.evaluate --scenario paper --sweep fov --trials 20 --sweep-episodes 300 --report DIR
    python -m policy.evaluate --scenario paper --all-figures --trials 100 --sweep-episodes 600 --report DIR
    ... --workers 2               # the trials (or sweep rows) on a local Ray instance; same numbers
    ... --ray-address ADDR        # on an existing Ray cluster

Trial ``k`` runs every policy on the same world seed ``EVAL_SEED_BASE + 1000 * seed + k``
(terrain = world seed mod n_terrains, so 100 trials visit each of the 10 terrains 10 times);
training seeds never overlap with these. Metrics per trial: discounted cumulative reward (of
100), time to find all initial firespots, time to extinguish every spot (both censored at the
episode limit when not reached; the report counts censored trials).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from contracts.scenario import ScenarioError, load_scenario

from .api import PolicyError, load_policy, shipped_checkpoint
from .discrete_event import EnvConfig, EpisodeMetrics, FirefightCore
from .dispatch import DURING_SERVICE
from .parallel import ParallelError, SerialExecutor, add_cli_args, make_executor
from .rollout import run_policy_episode
from .sartsa import CREDITS, TrainConfig
from .stats import compare_groups, paired_mean_se

__all__ = ["EVAL_SEED_BASE", "METRICS", "evaluate", "run_trials", "write_report", "run_sweep", "main", "SWEEPS"]

EVAL_SEED_BASE = 20_000_000
METRICS = (("discounted_reward", "discounted reward (of 100)", "higher"),
           ("t_find_all_s", "time to find all fires [s]", "lower"),
           ("t_extinguish_all_s", "time to extinguish all [s]", "lower"))
SWEEPS = {
    "scalability": [  # (label, overrides): agents = scouts + tankers
        (f"{na} agents, {nf} fires", {"scouts.count": ns, "tankers.count": nt, "fire.n_initial": nf})
        for na, ns, nt in ((5, 3, 2), (8, 5, 3), (11, 7, 4)) for nf in (10, 30, 50)
    ],
    "fov": [(f"FOV {f}x{f}", {"scouts.fov_cells": f}) for f in (1, 3, 5)],
    "exploration": [(p, {"mission.exploration_pattern": p}) for p in ("horizontal", "diagonal", "spiral")],
}


def _progress(quiet: bool):
    if quiet:
        return None
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())


def _policy_key(scenario, spec: str, env: EnvConfig | None = None):
    """What a cached policy depends on: the scenario, the spec, (for a checkpoint file) its version, the env."""
    p = Path(spec.strip())
    stamp = (p.stat().st_mtime_ns, p.stat().st_size) if spec.strip().endswith(".pt") and p.is_file() else None
    return repr(scenario), spec, stamp, repr(env or EnvConfig())


_POLICY_CACHE: dict = {}  # per process: (scenario, spec, file version) -> (policy, core); a Ray worker keeps its own


def _policy_and_core(scenario, spec: str, env: EnvConfig | None = None):
    key = _policy_key(scenario, spec, env)
    hit = _POLICY_CACHE.get(key)
    if hit is None:
        if len(_POLICY_CACHE) >= 16:
            _POLICY_CACHE.clear()
        hit = _POLICY_CACHE[key] = (load_policy(spec, scenario), FirefightCore(scenario, env))
    return hit


def run_trials(job: tuple) -> list[tuple[EpisodeMetrics, float, float]]:
    """One job of trials: ``(scenario, spec, seed, [(k, world_seed), ...], env)`` -> [(metrics, policy s, wall s)].

    Pure in the sense that matters: trial k's world seed and policy RNG (``[seed, k, 99]``) are its own,
    so the numbers do not depend on the process, the chunking or the trials run before.
    """
    scenario, spec, seed, trials, env = job
    pol, core = _policy_and_core(scenario, spec, env)
    out = []
    for k, ws in trials:
        rng = np.random.default_rng([seed, k, 99])
        t0 = time.perf_counter()
        m, tp = run_policy_episode(core, ws, pol, rng)
        out.append((m, tp, time.perf_counter() - t0))
    return out


def _chunks(items: list, n: int) -> list[list]:
    size = max(math.ceil(len(items) / max(n, 1)), 1)
    return [items[i:i + size] for i in range(0, len(items), size)]


def evaluate(scenario, specs: list[str], trials: int, seed: int, quiet: bool = False, executor=None,
             env: EnvConfig | None = None) -> dict:
    """Run every policy on the same ``trials`` worlds; per-policy per-trial values and timings.

    ``env``: the environment (default ``EnvConfig()``: the planner's dispatch; the paper_v1
    results need ``policy.discrete_event.LEGACY_ENV``).

    ``executor`` (`policy.parallel`): where the trials run; default serial in this process. Distributed,
    each worker gets chunks of one policy's trials (a policy is loaded once per worker and policy).
    """
    for s in specs:  # fail fast, before any job is sent (cached: a process that evaluates again does not reload)
        _policy_and_core(scenario, s, env)
    seeds = [EVAL_SEED_BASE + 1000 * seed + k for k in range(trials)]
    out = {"scenario": scenario.name, "trials": trials, "seed": seed, "world_seeds": seeds, "policies": {}}
    n_workers = getattr(executor, "workers", 1)
    jobs, owner = [], []
    for spec in specs:
        for ch in _chunks(list(enumerate(seeds)), 1 if n_workers <= 1 else 4 * n_workers):
            jobs.append((scenario, spec, seed, ch, env))
            owner.append(spec)
    prog = _progress(quiet)
    if prog:
        prog.start()
    try:
        tasks = {spec: prog.add_task(f"{spec:>14}", total=trials) for spec in specs} if prog else {}

        def done(i: int) -> None:
            if prog:
                prog.update(tasks[owner[i]], advance=len(jobs[i][3]))

        results = (executor.map if executor is not None else SerialExecutor().map)(run_trials, jobs, done)
    finally:
        if prog:
            prog.stop()
    for spec in specs:
        per = [r for o, rs in zip(owner, results) if o == spec for r in rs]  # jobs are in trial order
        vals = {key: [float(getattr(m, key)) for m, _, _ in per] for key, _, _ in METRICS}
        out["policies"][spec] = {
            "per_trial": vals,
            "mean": {k: float(np.mean(v)) for k, v in vals.items()},
            "std": {k: float(np.std(v, ddof=1)) if len(v) > 1 else 0.0 for k, v in vals.items()},
            "se": {k: float(np.std(v, ddof=1) / math.sqrt(len(v))) if len(v) > 1 else 0.0 for k, v in vals.items()},
            "censored": {"t_find_all_s": sum(not m.found_all for m, _, _ in per),
                         "t_extinguish_all_s": sum(not m.extinguished_all for m, _, _ in per)},
            "prediction_s_per_episode": sum(tp for _, tp, _ in per) / trials,
            "episode_wall_s": sum(w for _, _, w in per) / trials,
        }
    return out


def _fmt_p(p: float) -> str:
    if p is None or (isinstance(p, float) and math.isnan(p)):
        return "n/a"
    return "< 1e-6" if p < 1e-6 else f"{p:.2g}"


def best_egreedy(res: dict) -> str | None:
    eg = [s for s in res["policies"] if s.startswith("egreedy:")]
    return max(eg, key=lambda s: res["policies"][s]["mean"]["discounted_reward"]) if eg else None


def verdict(res: dict, reference: str, opponents: list[str], alpha: float = 1e-3) -> list[dict]:
    """Does ``reference`` beat each opponent on each metric (right direction, Tukey AND Holm-MWU p < alpha)?"""
    rows = []
    for key, _, better in METRICS:
        st = res["stats"][key]
        for opp in opponents:
            d = res["policies"][reference]["mean"][key] - res["policies"][opp]["mean"][key]
            right = d > 0 if better == "higher" else d < 0
            pt = st["tukey"].get(opp, {}).get("p", float("nan"))
            pm = st["mannwhitney_holm"].get(opp, {}).get("p_holm", float("nan"))
            rows.append({"metric": key, "opponent": opp, "diff": d, "right_direction": bool(right), "p_tukey": pt,
                         "p_mwu_holm": pm, "beats": bool(right and pt < alpha and pm < alpha)})
    return rows


def add_stats(res: dict, reference: str) -> None:
    groups = res["policies"]
    res["stats"] = {key: compare_groups({s: g["per_trial"][key] for s, g in groups.items()}, reference, paired=True)
                    for key, _, _ in METRICS}


def bar_plot(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(res["policies"])
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for ax, (key, label, better) in zip(axes, METRICS):
        mu = [res["policies"][n]["mean"][key] for n in names]
        sd = [res["policies"][n]["std"][key] for n in names]
        baselines = ("myopic", "myopic-masked", "coop")
        colors = ["C3" if n == "sartsa" else ("C1" if n in baselines else "C0") for n in names]
        ax.bar(range(len(names)), mu, yerr=sd, color=colors, capsize=3)
        ax.set_xticks(range(len(names)), names, rotation=45, ha="right", fontsize=8)
        ax.set_title(f"{label} ({better} is better)", fontsize=9)
    fig.suptitle(f"{res['scenario']}: mean +- std over {res['trials']} trials (cf. paper Fig. 8)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_report(res: dict, out_dir: Path, reference: str = "sartsa", command: str = "") -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    bar_plot(res, out_dir / "evaluation_bars.png")
    L = [f"# Policy evaluation: {res['scenario']}, {res['trials']} trials (seed {res['seed']})", ""]
    if command:
        L += ["Regenerate with:", "", "```", command, "```", ""]
    L += ["Every policy runs on the same world seeds (paired trials). Mean +- std (SE) per metric; "
          "times are censored at the episode limit when not reached (counts in the last columns).", "",
          "| policy | discounted reward | SE | time to find all [s] | SE | time to extinguish all [s] | SE "
          "| not all found | not all out | prediction [s/ep] | episode wall [s/ep] |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for n, g in res["policies"].items():
        m, s, se, c = g["mean"], g["std"], g["se"], g["censored"]
        L.append(f"| {n} | {m['discounted_reward']:.2f} +- {s['discounted_reward']:.2f} "
                 f"| {se['discounted_reward']:.2f} "
                 f"| {m['t_find_all_s']:.0f} +- {s['t_find_all_s']:.0f} | {se['t_find_all_s']:.0f} "
                 f"| {m['t_extinguish_all_s']:.0f} +- {s['t_extinguish_all_s']:.0f} | {se['t_extinguish_all_s']:.0f} "
                 f"| {c['t_find_all_s']} | {c['t_extinguish_all_s']} | {g['prediction_s_per_episode']:.4f} "
                 f"| {g['episode_wall_s']:.3f} |")
    L += ["", "![bars](evaluation_bars.png)", ""]
    if reference in res["policies"] and "stats" in res:
        L += _stats_section(res, reference)
    path = out_dir / "EVALUATION.md"
    path.write_text("\n".join(L) + "\n")
    return path


def _stats_section(res: dict, reference: str) -> list[str]:
    L = ["## Statistics", "",
         "Omnibus over all policies; post-hoc = the reference policy against each other one "
         "(Tukey HSD; Mann-Whitney U with Holm correction as the Kruskal-Wallis post-hoc).", ""]
    for key, label, _ in METRICS:
        st = res["stats"][key]
        sw = ", ".join(f"{n} {_fmt_p(v['p'])}" for n, v in st["shapiro"].items())
        L += [f"### {label}", "",
              f"- Shapiro-Wilk p per group: {sw}",
              f"- Levene: p = {_fmt_p(st['levene']['p'])}",
              f"- one-way ANOVA: F = {st['anova']['F']:.2f}, p = {_fmt_p(st['anova']['p'])}",
              f"- Kruskal-Wallis: H = {st['kruskal']['H']:.2f}, p = {_fmt_p(st['kruskal']['p'])}", "",
              f"| {reference} vs | mean difference | Tukey p | Mann-Whitney p (Holm) |", "|---|---|---|---|"]
        for n, v in st["tukey"].items():
            mw = st["mannwhitney_holm"].get(n, {})
            L.append(f"| {n} | {v['diff']:+.2f} | {_fmt_p(v['p'])} | {_fmt_p(mw.get('p_holm'))} |")
        L.append("")
        if st.get("paired"):
            L += ["Paired over the same worlds (the claim check below keeps the unpaired tests):", "",
                  f"| {reference} - | paired mean difference (SE) | paired t p | Wilcoxon signed-rank p (Holm) |",
                  "|---|---|---|---|"]
            for n, v in st["paired"].items():
                L.append(f"| {n} | {v['diff']:+.2f} ({v['se']:.2f}) | {_fmt_p(v['p_t'])} "
                         f"| {_fmt_p(v['p_wilcoxon_holm'])} |")
            L.append("")
    beg = best_egreedy(res)
    opps = [o for o in (beg, "myopic", "coop") if o and o in res["policies"] and o != reference]
    rows = verdict(res, reference, opps)
    L += ["## Claim check (paper: MA-SARTSA beats the best epsilon-greedy and myopic on all three metrics, "
          "p < 0.001)", "", f"Best epsilon-greedy by mean discounted reward: **{beg}**.", "",
          "| metric | opponent | difference | right direction | Tukey p | MWU-Holm p | beats (p < 0.001) |",
          "|---|---|---|---|---|---|---|"]
    for r in rows:
        L.append(f"| {r['metric']} | {r['opponent']} | {r['diff']:+.2f} | {'yes' if r['right_direction'] else 'no'} "
                 f"| {_fmt_p(r['p_tukey'])} | {_fmt_p(r['p_mwu_holm'])} | {'**yes**' if r['beats'] else 'no'} |")
    paper_opps = [o for o in (beg, "myopic") if o]
    ok = all(r["beats"] for r in rows if r["opponent"] in paper_opps)
    L += ["", f"**Verdict: the paper's claim is {'REPRODUCED' if ok else 'NOT reproduced'}** "
          f"against {', '.join(paper_opps)} on this scenario.", ""]
    res["verdict"] = {"rows": rows, "claim_reproduced": ok}
    return L


# ---------------------------------------------------------------------------------------- sweeps
def sweep_row(job: tuple) -> dict:
    """One sweep configuration: train a fresh MA-SARTSA, evaluate it against myopic (serially, in this process)."""
    from .train import train

    sc, label, ov, run_dir, cfg, trials, seed, quiet, env = job
    if not quiet:
        print(f"{label}: training {cfg.episodes} episodes", flush=True)
    summary = train(sc, cfg, run_dir, env_cfg=env, quiet=quiet, checkpoint_every=max(cfg.episodes, 1))
    ck = str(run_dir / "checkpoint.pt")
    res = evaluate(sc, [ck, "myopic"], trials, seed, quiet=quiet, env=env)
    sp, my = res["policies"][ck], res["policies"]["myopic"]
    return {"config": label, "overrides": ov, "reward_mean": sp["mean"]["discounted_reward"],
            "reward_std": sp["std"]["discounted_reward"],
            "myopic_reward_mean": my["mean"]["discounted_reward"],
            **vs_myopic(sp, my),
            "train_s_per_episode": summary["train_s_per_episode"],
            "prediction_s_per_episode": sp["prediction_s_per_episode"],
            "t_extinguish_mean_s": sp["mean"]["t_extinguish_all_s"]}


def vs_myopic(learner: dict, myopic: dict) -> dict:
    """A sweep row's per-trial rewards of the learner and of myopic (``evaluate``'s per-policy results on
    the same worlds) and their paired difference."""
    a, b = learner["per_trial"]["discounted_reward"], myopic["per_trial"]["discounted_reward"]
    diff, se = paired_mean_se(a, b)
    return {"diff_vs_myopic": diff, "diff_vs_myopic_se": se, "reward_per_trial": a, "myopic_reward_per_trial": b}


def sweep_run_dir(work_dir: Path, name: str, label: str) -> Path:
    """Where a sweep row's training run (checkpoint, metrics) goes."""
    return work_dir / f"sweep_{name}" / label.replace(" ", "_").replace(",", "")


def run_sweep(base_scenario, name: str, trials: int, seed: int, episodes: int, out_dir: Path, quiet: bool,
              work_dir: Path | None = None, credit: str | None = None, executor=None,
              env: EnvConfig | None = None, learner: TrainConfig | None = None) -> dict:
    """Train a fresh MA-SARTSA per configuration, then evaluate it; times per episode (Fig. 9, Tab. II/III).

    With a parallel ``executor`` the configurations run side by side (one job each; seeds are the row's own,
    so the numbers equal the serial run's; the per-episode times then include the other jobs' load).
    """
    if name not in SWEEPS:
        raise ValueError(f"unknown sweep {name!r}; choose from {', '.join(SWEEPS)}")
    cfg = dataclasses.replace(learner or TrainConfig(), episodes=episodes, seed=seed, eval_every=0,
                              **({"credit": credit} if credit else {}))
    jobs = []
    for label, ov in SWEEPS[name]:
        run_dir = sweep_run_dir(work_dir or out_dir, name, label)
        jobs.append((base_scenario.replace(**ov), f"[{name}] {label}", ov, run_dir, cfg, trials, seed,
                     quiet or executor is not None and getattr(executor, "workers", 1) > 1, env))
    rows = (executor or SerialExecutor()).map(sweep_row, jobs)
    for r, (label, _) in zip(rows, SWEEPS[name]):
        r["config"] = label
    return {"sweep": name, "trials": trials, "episodes": episodes, "seed": seed, "credit": cfg.credit,
            "train_config": dataclasses.asdict(cfg), "rows": rows}


def learner_like(spec: str) -> TrainConfig:
    """``--sweep-train-like``: the learner settings a checkpoint was trained with (its meta's train_config;
    ``sartsa`` = the shipped one of the scenario), for the sweep's fresh trainings. Episodes, seed and
    evaluation come from the sweep; a field the checkpoint does not record keeps TrainConfig's default."""
    from .api import load_checkpoint

    _, meta = load_checkpoint(spec)
    known = {f.name for f in dataclasses.fields(TrainConfig)}
    tc = {k: v for k, v in meta.get("train_config", {}).items() if k in known}
    return TrainConfig(**tc)


def _learner_line(tc: dict) -> str:
    opts = [f"mask serviced fires: {'yes' if tc.get('mask_serviced') else 'no'}",
            f"target: {tc.get('target', 'sarsa')}",
            f"explore-return feature: {'yes' if tc.get('explore_return') else 'no'}"]
    return (f"Learner of every row: {tc['credit']} credit, {tc['updates_per_episode']} replay updates per episode, "
            + ", ".join(opts) + ".")


def write_sweep_report(sw: dict, out_dir: Path, command: str) -> Path:
    name = sw["sweep"]
    L = [f"# Sweep: {name} ({sw['episodes']} training episodes and {sw['trials']} evaluation trials per row)", "",
         "Regenerate with:", "", "```", command, "```", "",
         "Each row trains a fresh MA-SARTSA for the configuration (fewer episodes than the shipped "
         "policy when the row says so) and evaluates it greedily; myopic on the same worlds for scale.", "",
         *([_learner_line(sw["train_config"]), ""] if "train_config" in sw else []),
         "| configuration | MA-SARTSA reward (mean +- std) | myopic reward | MA-SARTSA - myopic (paired SE) "
         "| time to extinguish [s] | training [s/ep] | prediction [s/ep] |", "|---|---|---|---|---|---|---|"]
    for r in sw["rows"]:
        diff = (f"{r['diff_vs_myopic']:+.2f} ({r['diff_vs_myopic_se']:.2f})" if "diff_vs_myopic" in r
                else "n/a")  # rows written before the paired difference was recorded
        L.append(f"| {r['config']} | {r['reward_mean']:.2f} +- {r['reward_std']:.2f} | {r['myopic_reward_mean']:.2f} "
                 f"| {diff} | {r['t_extinguish_mean_s']:.0f} | {r['train_s_per_episode']:.3f} "
                 f"| {r['prediction_s_per_episode']:.4f} |")
    ref = {"fov": "paper Table II: 69.97 +- 6.12 / 70.38 +- 5.37 / 70.06 +- 7.07; training ~1.8 s/ep, prediction "
                  "0.19-0.36 s/ep",
           "exploration": "paper Table III: 69.97 +- 6.12 / 61.46 +- 7.34 / 68.21 +- 7.95; training ~1.8-1.9 s/ep",
           "scalability": "paper Fig. 9 (bar chart, values not tabulated)"}[name]
    L += ["", f"Published reference: {ref}.", ""]
    out_dir.mkdir(parents=True, exist_ok=True)  # a fresh --report directory: the rows took hours to make
    path = out_dir / f"SWEEP_{name.upper()}.md"
    path.write_text("\n".join(L) + "\n")
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m policy.evaluate", description="Evaluate high-level policies.")
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--policies", default="sartsa,myopic,coop,egreedy:0,egreedy:0.2,egreedy:0.4,egreedy:0.6,"
                                          "egreedy:0.8,egreedy:1")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--report", type=Path, required=True, help="directory for the markdown report and plots")
    ap.add_argument("--json", type=Path, default=None, help="write means, stds and per-trial values here")
    ap.add_argument("--sweep", choices=sorted(SWEEPS), default=None)
    ap.add_argument("--all-figures", action="store_true",
                    help="Fig. 8 (this evaluation) and every sweep (Fig. 9, Tables II/III) in one run, into --report "
                         "(evaluation.json and sweep_<name>.json next to the reports)")
    ap.add_argument("--sweep-episodes", type=int, default=300, help="training episodes per sweep configuration")
    ap.add_argument("--sweep-credit", choices=CREDITS, default=None,
                    help="reward credit of the sweep's training runs (default: TrainConfig's)")
    ap.add_argument("--sweep-train-like", default=None, metavar="CHECKPOINT",
                    help="train the sweep's rows with the learner settings of this checkpoint (credit, learner "
                         "options, updates per episode; 'sartsa' = the scenario's shipped one); default: TrainConfig's")
    ap.add_argument("--work-dir", type=Path, default=Path("logs/policy_sweeps"),
                    help="where sweep training runs (checkpoints, metrics) go")
    ap.add_argument("--quiet", action="store_true")
    add_env_arguments(ap)
    ap.add_argument("--set", action="append", default=[], metavar="TABLE.FIELD=VALUE",
                    help="scenario override, e.g. mission.reachable_rule=leg (repeatable; as policy.train)")
    add_cli_args(ap)
    args = ap.parse_args(argv)
    cmd = "python -m policy.evaluate " + " ".join(sys.argv[1:] if argv is None else argv)
    if args.trials < 2:
        print("error: --trials must be at least 2 (the statistics need it)", file=sys.stderr)
        return 2
    try:
        sc = load_scenario(args.scenario, **_overrides(args.set))
        like = args.sweep_train_like
        args.sweep_learner = None if like is None else learner_like(str(shipped_checkpoint(sc)) if like == "sartsa"
                                                                    else like)
        executor = make_executor(args.workers, args.ray_address)
    except (ScenarioError, ParallelError, PolicyError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        if args.all_figures:
            return _all_figures(sc, args, cmd, executor)
        if args.sweep:
            sw = run_sweep(sc, args.sweep, args.trials, args.seed, args.sweep_episodes, args.report, args.quiet,
                           args.work_dir, args.sweep_credit, executor=executor, env=env_from_args(args),
                           learner=args.sweep_learner)
            path = write_sweep_report(sw, args.report, cmd)
            data = sw
        else:
            specs = [s.strip() for s in args.policies.split(",") if s.strip()]
            res = evaluate(sc, specs, args.trials, args.seed, args.quiet, executor=executor, env=env_from_args(args))
            ref = "sartsa" if "sartsa" in specs else specs[0]
            if len(res["policies"]) >= 2:  # the group statistics need two groups; one policy gets its table only
                add_stats(res, ref)
            path = write_report(res, args.report, ref, cmd)
            data = res
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(_finite(data), indent=1, allow_nan=False, default=_json_default))
    except (ScenarioError, PolicyError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    finally:
        executor.close()
    print(f"report: {path}")
    return 0


def _overrides(items: list[str]) -> dict:
    from .train import parse_overrides  # one parser for both CLIs

    return parse_overrides(items)


def _finite(o):
    """NaN/inf -> None, so the JSON is strictly valid."""
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(type(o).__name__)


def _all_figures(sc, args, cmd: str, executor=None) -> int:
    """``--all-figures``: the evaluation (Fig. 8) and the three sweeps (Fig. 9, Tables II/III)."""
    env = env_from_args(args)
    specs = [s.strip() for s in args.policies.split(",") if s.strip()]
    res = evaluate(sc, specs, args.trials, args.seed, args.quiet, executor=executor, env=env)
    ref = "sartsa" if "sartsa" in specs else specs[0]
    add_stats(res, ref)
    paths = [write_report(res, args.report, ref, cmd)]
    (args.report / "evaluation.json").write_text(json.dumps(_finite(res), indent=1, allow_nan=False,
                                                            default=_json_default))
    for name in sorted(SWEEPS):
        sw = run_sweep(sc, name, args.trials, args.seed, args.sweep_episodes, args.report, args.quiet,
                       args.work_dir, args.sweep_credit, executor=executor, env=env, learner=args.sweep_learner)
        paths.append(write_sweep_report(sw, args.report, cmd))
        (args.report / f"sweep_{name}.json").write_text(json.dumps(_finite(sw), indent=1, allow_nan=False,
                                                                    default=_json_default))
    for p in paths:
        print(f"report: {p}")
    return 0


def add_env_arguments(ap: argparse.ArgumentParser) -> None:
    """``--env`` / ``--during-service``: the environment's tanker dispatch and scout rule (EnvConfig)."""
    ap.add_argument("--env", choices=("planner", "point_mass"), default=EnvConfig.dispatch,
                    help="tanker dispatch: the planner's (as the ground station), or the v1 point mass (paper_v1)")
    ap.add_argument("--during-service", choices=DURING_SERVICE, default=EnvConfig.during_service,
                    help="the scout after its hand-over: free to explore (paper Sec. V-B) or held until T_UB (v1)")


def env_from_args(args) -> EnvConfig:
    return EnvConfig(dispatch=args.env, during_service=args.during_service)


if __name__ == "__main__":
    raise SystemExit(main())
