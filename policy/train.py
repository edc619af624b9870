"""Train MA-SARTSA: ``python -m policy.train --scenario paper --episodes N --seed S --out DIR``.

Writes ``DIR/checkpoint.pt`` (weights + the whole run configuration, also every
``--checkpoint-every`` episodes), next to it ``DIR/train_state.pt`` (what ``--resume`` needs:
target net, optimisers, replay buffer, RNG states, episode counter), ``DIR/metrics.csv`` (one
row per episode), ``DIR/config.json``, ``DIR/learning_curve.png`` and TensorBoard event files
in ``DIR/tensorboard`` (``--tensorboard DIR2``, ``--no-tensorboard``). ``--seeds 0,1,2`` trains
independent runs into ``DIR/seed_S``, side by side with ``--workers N`` or ``--ray-address``.
Training episode ``e`` runs on world seed ``TRAIN_SEED_BASE + 100000 * seed + e``;
evaluation seeds never overlap with these.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from contracts.scenario import ScenarioError, load_scenario, scenario_to_dict

from .api import PolicyError, SartsaPolicy, save_checkpoint
from .discrete_event import EnvConfig, FirefightCore
from .encoding import MapSpec
from .parallel import ParallelError, add_cli_args, make_executor
from .rollout import run_learning_episode, run_policy_episode
from .sartsa import BEHAVIOURS, CREDITS, TARGETS, Learner, ReplayBuffer, TrainConfig

__all__ = ["train", "resume", "train_seeds", "load_train_state", "main", "TRAIN_SEED_BASE", "TRAIN_STATE",
           "TB_SCALARS", "plot_learning_curve"]

TRAIN_SEED_BASE = 10_000_000
CHECKPOINT_EVERY = 500  # episodes between periodic checkpoints
CLI_EVAL_EVERY = 250  # the CLI draws a greedy learning curve; library calls (tests, sweeps) default to none
GREEDY_EVAL_SEEDS = (5_000_001, 5_000_002, 5_000_003, 5_000_004, 5_000_005)
CSV_FIELDS = ["episode", "epsilon", "discounted_reward", "total_reward", "t_find_all_s", "t_extinguish_all_s",
              "n_decisions", "loss", "wall_s", "greedy_reward"]


def _progress(total: int, quiet: bool):
    if quiet:
        return None
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    return Progress(TextColumn("train"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                    TextColumn("{task.fields[info]}"), transient=False)


def train(scenario, cfg: TrainConfig, out: Path, env_cfg: EnvConfig | None = None, quiet: bool = False,
          checkpoint_every: int = CHECKPOINT_EVERY, tensorboard: Path | None = None, stop_after: int | None = None,
          state: dict | None = None) -> dict:
    """The whole training run (Alg. 1); returns a summary dict (also written into the checkpoint).

    ``tensorboard``: write the per-episode curves there (TensorBoard event files). ``stop_after``: stop
    once this many of ``cfg.episodes`` are done (schedules still span ``cfg.episodes``; resume with
    :func:`resume`). ``state``: a :func:`load_train_state` dict to continue from (use :func:`resume`).
    """
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)  # tiny batches: a second thread only adds synchronisation on a shared CPU
    env_cfg = env_cfg or EnvConfig()
    core = FirefightCore(scenario, env_cfg)
    learner = Learner(MapSpec.from_scenario(scenario), cfg.train_gamma_per_s or core.gamma, cfg)
    replay = ReplayBuffer(cfg.replay_capacity, cfg.seed)
    rng = np.random.default_rng([cfg.seed, 11])
    meta = {"train_config": dataclasses.asdict(cfg), "env_config": dataclasses.asdict(env_cfg),
            "scenario": scenario_to_dict(scenario), "scenario_name": scenario.name}
    ep0, wall0, rows = 0, 0.0, []
    if state is not None:
        replay, rng, ep0, wall0, rows = _restore(state, learner)
        meta["resumed_from_episode"] = ep0
    (out / "config.json").write_text(json.dumps(meta, indent=2))
    end = cfg.episodes if stop_after is None else min(max(stop_after, ep0), cfg.episodes)
    t_start = time.perf_counter() - wall0
    writer = _tensorboard_writer(tensorboard, ep0)
    prog = _progress(cfg.episodes, quiet)
    task = prog.add_task("train", total=cfg.episodes, completed=ep0, info="") if prog else None
    if prog:
        prog.start()
    try:
        with open(out / "metrics.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=CSV_FIELDS)
            w.writeheader()
            w.writerows(rows)  # a resumed run: the episodes before the checkpoint
            for ep in range(ep0, end):
                t0 = time.perf_counter()
                eps = cfg.epsilon(ep)
                lr = cfg.learning_rate(ep)
                learner.set_learning_rate(lr)
                m = run_learning_episode(core, TRAIN_SEED_BASE + 100_000 * cfg.seed + ep, learner, eps, rng,
                                         replay.add)
                losses = []
                if len(replay) >= cfg.warmup_transitions:
                    # sample_batch: the items of replay.sample, stacked from the buffer's contiguous copy
                    losses = [learner.update(replay.sample_batch(cfg.batch_size))
                              for _ in range(cfg.updates_per_episode)]
                greedy = ""
                if cfg.eval_every and (ep + 1) % cfg.eval_every == 0:
                    greedy = f"{greedy_score(core, learner):.3f}"
                row = {"episode": ep, "epsilon": f"{eps:.4f}", "discounted_reward": f"{m.discounted_reward:.4f}",
                       "total_reward": f"{m.total_reward:.3f}", "t_find_all_s": f"{m.t_find_all_s:.1f}",
                       "t_extinguish_all_s": f"{m.t_extinguish_all_s:.1f}", "n_decisions": m.n_decisions,
                       "loss": f"{np.mean(losses):.6g}" if losses else "", "wall_s": f"{time.perf_counter() - t0:.4f}",
                       "greedy_reward": greedy}
                w.writerow(row)
                rows.append(row)
                if writer is not None:
                    _log_episode(writer, ep, m, eps, lr, losses, greedy, float(row["wall_s"]))
                if (ep + 1) % checkpoint_every == 0 and ep + 1 < end:
                    fh.flush()
                    _save(out, learner, meta, ep + 1, t_start)
                    _save_state(out, scenario, cfg, env_cfg, learner, replay, rng, ep + 1, t_start, rows)
                    if writer is not None:
                        writer.flush()
                if prog:
                    recent = np.mean([float(r["discounted_reward"]) for r in rows[-50:]])
                    prog.update(task, advance=1, info=f"eps {eps:.2f} reward(50) {recent:.1f}")
    finally:
        if prog:
            prog.stop()
        if writer is not None:
            writer.close()
    summary = _save(out, learner, meta, end, t_start)
    _save_state(out, scenario, cfg, env_cfg, learner, replay, rng, end, t_start, rows)
    plot_learning_curve(out / "metrics.csv", out / "learning_curve.png")
    return summary


# ------------------------------------------------------------------------------ TensorBoard
def _tensorboard_writer(log_dir: Path | None, first_episode: int):
    if log_dir is None:
        return None
    from torch.utils.tensorboard import SummaryWriter  # needs the tensorboard package

    Path(log_dir).mkdir(parents=True, exist_ok=True)
    # purge_step: a resumed run drops what an interrupted run logged after its last checkpoint
    return SummaryWriter(str(log_dir), purge_step=first_episode or None)


def _log_episode(writer, ep: int, m, eps: float, lr: float, losses: list, greedy: str, wall_s: float) -> None:
    """One training episode's scalars; the step is the episode index (TB_SCALARS lists the tags)."""
    writer.add_scalar("train/discounted_reward", m.discounted_reward, ep)
    writer.add_scalar("train/total_reward", m.total_reward, ep)
    writer.add_scalar("train/t_find_all_s", m.t_find_all_s, ep)
    writer.add_scalar("train/t_extinguish_all_s", m.t_extinguish_all_s, ep)
    writer.add_scalar("train/n_decisions", m.n_decisions, ep)
    writer.add_scalar("train/epsilon", eps, ep)
    writer.add_scalar("train/learning_rate", lr, ep)
    writer.add_scalar("train/episode_wall_s", wall_s, ep)
    if losses:
        writer.add_scalar("train/loss", float(np.mean(losses)), ep)
    if greedy:
        writer.add_scalar("eval/greedy_reward", float(greedy), ep)


TB_SCALARS = ("train/discounted_reward", "train/total_reward", "train/t_find_all_s", "train/t_extinguish_all_s",
              "train/n_decisions", "train/epsilon", "train/learning_rate", "train/episode_wall_s", "train/loss",
              "eval/greedy_reward")


# ------------------------------------------------------------------------------ resume
TRAIN_STATE = "train_state.pt"
_STATE_FORMAT = "firefight-policy/train-state-v1"


def _torch_parts(learner: Learner) -> dict:
    """The learner's networks and optimisers by attribute name (whatever the learner holds)."""
    return {k: v for k, v in vars(learner).items() if isinstance(v, (torch.nn.Module, torch.optim.Optimizer))}


def _save_state(out: Path, scenario, cfg: TrainConfig, env_cfg: EnvConfig, learner: Learner, replay, rng,
                episodes_done: int, t_start: float, rows: list) -> None:
    """Everything :func:`resume` needs to continue as if never stopped (written atomically next to the checkpoint)."""
    st = {"format": _STATE_FORMAT, "episodes_done": episodes_done, "wall_s": time.perf_counter() - t_start,
          "scenario": scenario, "train_config": cfg, "env_config": env_cfg,
          "learner": {k: v.state_dict() for k, v in _torch_parts(learner).items()},
          "learner_steps": learner.steps, "replay": replay, "rng": rng, "torch_rng": torch.get_rng_state(),
          "rows": list(rows)}
    tmp = out / (TRAIN_STATE + ".tmp")
    torch.save(st, tmp)
    tmp.replace(out / TRAIN_STATE)


def _restore(st: dict, learner: Learner):
    parts = _torch_parts(learner)
    missing = set(parts) ^ set(st["learner"])
    if missing:
        raise PolicyError(f"training state does not match this learner (parts {sorted(missing)}); "
                          "it was written by another version")
    for k, v in parts.items():
        v.load_state_dict(st["learner"][k])
    learner.steps = st["learner_steps"]
    learner._np = None  # the numpy copy of the weights is rebuilt on first use
    torch.set_rng_state(st["torch_rng"])
    return st["replay"], st["rng"], st["episodes_done"], st["wall_s"], list(st["rows"])


def load_train_state(path: str | Path) -> dict:
    """The training state of a run: ``path`` is its ``checkpoint.pt``, its ``train_state.pt`` or its directory."""
    p = Path(path)
    p = p / TRAIN_STATE if p.is_dir() else (p if p.name == TRAIN_STATE else p.with_name(TRAIN_STATE))
    if not p.is_file():
        raise PolicyError(f"cannot resume from {path}: no training state {p} (policy.train writes one next to "
                          "every checkpoint; a weights-only checkpoint such as a shipped one cannot be resumed)")
    try:
        st = torch.load(p, map_location="cpu", weights_only=False)  # our own pickle: resume only runs you trust
    except Exception as exc:
        raise PolicyError(f"training state {p} cannot be read: {type(exc).__name__}: {exc}") from None
    if not isinstance(st, dict) or st.get("format") != _STATE_FORMAT:
        raise PolicyError(f"{p} is not a {_STATE_FORMAT} file")
    return st


def resume(path: str | Path, out: Path | None = None, episodes: int | None = None, quiet: bool = False,
           checkpoint_every: int = CHECKPOINT_EVERY, tensorboard: Path | None = None,
           stop_after: int | None = None) -> dict:
    """Continue a run from its training state (weights, target net, optimisers, replay buffer, RNGs, episode).

    ``episodes``: the run's total (default: the saved one; a larger one stretches the epsilon/lr schedules,
    so it is no longer the run that would have been). ``out`` defaults to the checkpoint's directory.
    """
    st = load_train_state(path)
    cfg = st["train_config"]
    if episodes is not None and episodes != cfg.episodes:
        if episodes < st["episodes_done"]:
            raise ValueError(f"--episodes {episodes} < the {st['episodes_done']} episodes already done")
        cfg = dataclasses.replace(cfg, episodes=episodes)
    p = Path(path)
    out = out or (p if p.is_dir() else p.parent)
    return train(st["scenario"], cfg, out, st["env_config"], quiet=quiet, checkpoint_every=checkpoint_every,
                 tensorboard=tensorboard, stop_after=stop_after, state=st)


# ------------------------------------------------------------------------------ several seeds
def train_job(job: tuple) -> dict:
    """One training run of a multi-seed job list: ``(scenario, cfg, out, checkpoint_every, tensorboard, env_cfg)``."""
    sc, cfg, out, every, tb, env_cfg = job
    return train(sc, cfg, out, env_cfg=env_cfg, quiet=True, checkpoint_every=every, tensorboard=tb)


def train_seeds(scenario, cfg: TrainConfig, seeds: list[int], out: Path, executor=None,
                checkpoint_every: int = CHECKPOINT_EVERY, tensorboard: Path | None = None,
                env_cfg: EnvConfig | None = None) -> list[dict]:
    """Independent runs ``out/seed_S`` for each seed (side by side on a parallel executor); their summaries."""
    from .parallel import SerialExecutor

    jobs = [(scenario, dataclasses.replace(cfg, seed=s), out / f"seed_{s}", checkpoint_every,
             None if tensorboard is None else tensorboard / f"seed_{s}", env_cfg) for s in seeds]
    return (executor or SerialExecutor()).map(train_job, jobs)


def greedy_score(core: FirefightCore, learner: Learner) -> float:
    pol = SartsaPolicy(learner.net, core.team, {"train_config": dataclasses.asdict(learner.cfg)})
    rng = np.random.default_rng(0)
    return float(np.mean([run_policy_episode(core, s, pol, rng)[0].discounted_reward for s in GREEDY_EVAL_SEEDS]))


def _save(out: Path, learner: Learner, meta: dict, episodes_done: int, t_start: float) -> dict:
    wall = time.perf_counter() - t_start
    m = dict(meta, episodes_done=episodes_done, wall_s=wall, train_s_per_episode=wall / max(episodes_done, 1),
             updates=learner.steps)
    save_checkpoint(out / "checkpoint.pt", learner.net, m)
    return m


def plot_learning_curve(csv_path: Path, png_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(csv_path) as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return
    ep = np.array([int(r["episode"]) for r in rows])
    rew = np.array([float(r["discounted_reward"]) for r in rows])
    k = max(min(100, len(rew) // 10), 1)
    smooth = np.convolve(rew, np.ones(k) / k, mode="valid")
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(ep, rew, color="0.8", lw=0.5, label="behaviour (epsilon-greedy) episode")
    ax.plot(ep[k - 1:], smooth, color="C0", label=f"moving mean ({k} episodes)")
    g = [(int(r["episode"]), float(r["greedy_reward"])) for r in rows if r["greedy_reward"]]
    if g:
        ax.plot(*zip(*g), "o-", color="C3", ms=3, label="greedy policy (5 fixed seeds)")
    ax.set_xlabel("training episode")
    ax.set_ylabel("discounted cumulative reward (of 100)")
    ax.set_title("MA-SARTSA learning curve")
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(png_path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    from .evaluate import add_env_arguments, env_from_args

    ap = argparse.ArgumentParser(prog="python -m policy.train", description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="paper", help="shipped scenario name or TOML path")
    ap.add_argument("--episodes", type=int, default=None,
                    help=f"episodes of the run (default {TrainConfig.episodes}; with --resume: the saved total)")
    ap.add_argument("--seed", type=int, default=TrainConfig.seed)
    ap.add_argument("--out", type=Path, default=None,
                    help="output directory (required, except with --resume: then the checkpoint's directory)")
    ap.add_argument("--updates-per-episode", type=int, default=TrainConfig.updates_per_episode)
    ap.add_argument("--eval-every", type=int, default=CLI_EVAL_EVERY,
                    help=f"greedy evaluation every N episodes (0: never; TrainConfig's is {TrainConfig.eval_every})")
    ap.add_argument("--checkpoint-every", type=int, default=CHECKPOINT_EVERY)
    ap.add_argument("--credit", default=TrainConfig.credit, choices=CREDITS,
                    help="reward buffer B_i: the drops this scout ordered (own) or every team reward (team, paper)")
    ap.add_argument("--train-gamma", type=float, default=TrainConfig.train_gamma_per_s,
                    help="discount per second used for learning (default: the scenario's mission.gamma_per_s)")
    ap.add_argument("--lr", type=float, default=TrainConfig.lr)
    ap.add_argument("--lr-end", type=float, default=TrainConfig.lr_end,
                    help="decay the learning rate linearly to this value over the run (default: constant)")
    ap.add_argument("--target-update-interval", type=int, default=TrainConfig.target_update_interval)
    ap.add_argument("--mask-serviced", action="store_true",
                    help="a scout may not choose a fire with a drop in flight (also when the policy flies)")
    ap.add_argument("--target", default=TrainConfig.target, choices=TARGETS,
                    help="bootstrap on the behaviour action (sarsa, Alg. 1) or on the epsilon-greedy "
                         "expectation (expected)")
    ap.add_argument("--explore-return", action="store_true",
                    help="the explore option's travel feature is the flight back to the sweep")
    ap.add_argument("--behaviour", default=TrainConfig.behaviour, choices=BEHAVIOURS,
                    help="the behaviour's non-random choice: Q's greedy option (egreedy, Alg. 1) or the myopic "
                         "heuristic's (myopic: SARSA then evaluates myopic; needs --target sarsa)")
    ap.add_argument("--eps-start", type=float, default=TrainConfig.eps_start,
                    help="behaviour epsilon (share of uniformly random options) at the first episode")
    ap.add_argument("--eps-end", type=float, default=TrainConfig.eps_end,
                    help="behaviour epsilon at the end of its decay")
    ap.add_argument("--eps-decay-fraction", type=float, default=TrainConfig.eps_decay_fraction,
                    help="share of the episodes over which epsilon decays linearly from --eps-start to --eps-end")
    add_env_arguments(ap)
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    ap.add_argument("--set", action="append", default=[], metavar="TABLE.FIELD=VALUE",
                    help="scenario override, e.g. scouts.fov_cells=3 (repeatable)")
    ap.add_argument("--resume", type=Path, default=None, metavar="CHECKPOINT",
                    help="continue the run whose checkpoint.pt (or train_state.pt, or directory) this is; its "
                         "configuration is restored and the hyperparameter flags are ignored")
    ap.add_argument("--tensorboard", type=Path, default=None, metavar="DIR",
                    help="TensorBoard log directory (default: OUT/tensorboard)")
    ap.add_argument("--no-tensorboard", action="store_true", help="write no TensorBoard event files")
    ap.add_argument("--seeds", default=None, metavar="S1,S2,...",
                    help="independent runs, one per seed, into OUT/seed_S (in parallel with --workers/--ray-address)")
    add_cli_args(ap)
    args = ap.parse_args(argv)
    if args.episodes is not None and args.episodes < 1:
        print("error: --episodes must be at least 1", file=sys.stderr)
        return 2
    if args.out is None and args.resume is None:
        print("error: --out is required (unless --resume)", file=sys.stderr)
        return 2
    if args.resume is not None and args.seeds:
        print("error: --resume continues one run; it does not combine with --seeds", file=sys.stderr)
        return 2
    out = args.out or (args.resume if args.resume.is_dir() else args.resume.parent)
    tb = None if args.no_tensorboard else (args.tensorboard or out / "tensorboard")
    try:
        if args.resume is not None:
            if args.workers > 1 or args.ray_address:
                print("note: one training run is sequential (Alg. 1); --workers/--ray-address only spread --seeds",
                      file=sys.stderr)
            summary = resume(args.resume, out, args.episodes, quiet=args.quiet, checkpoint_every=args.checkpoint_every,
                             tensorboard=tb)
        else:
            sc = load_scenario(args.scenario, **parse_overrides(args.set))
            cfg = TrainConfig(episodes=args.episodes or TrainConfig.episodes, seed=args.seed,
                              updates_per_episode=args.updates_per_episode,
                              eval_every=args.eval_every, lr=args.lr, lr_end=args.lr_end,
                              credit=args.credit, target_update_interval=args.target_update_interval,
                              train_gamma_per_s=args.train_gamma, mask_serviced=args.mask_serviced,
                              target=args.target, explore_return=args.explore_return, behaviour=args.behaviour,
                              eps_start=args.eps_start, eps_end=args.eps_end,
                              eps_decay_fraction=args.eps_decay_fraction)
            if args.seeds:
                seeds = [int(x) for x in args.seeds.split(",") if x.strip()]
                with make_executor(args.workers, args.ray_address) as ex:
                    sums = train_seeds(sc, cfg, seeds, out, ex, args.checkpoint_every, tb, env_cfg=env_from_args(args))
                for sd, sm in zip(seeds, sums):
                    print(f"seed {sd}: {sm['episodes_done']} episodes, {sm['train_s_per_episode']:.3f} s/episode; "
                          f"checkpoint: {out / f'seed_{sd}' / 'checkpoint.pt'}")
                return 0
            if args.workers > 1 or args.ray_address:
                print("note: one training run is sequential (Alg. 1); --workers/--ray-address only spread --seeds",
                      file=sys.stderr)
            summary = train(sc, cfg, out, env_cfg=env_from_args(args), quiet=args.quiet,
                            checkpoint_every=args.checkpoint_every, tensorboard=tb)
    except (ScenarioError, PolicyError, ParallelError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"interrupted; resume from the last periodic checkpoint with: python -m policy.train --resume "
              f"{out / 'checkpoint.pt'}", file=sys.stderr)
        return 130
    print(f"trained {summary['episodes_done']} episodes in {summary['wall_s']:.0f} s "
          f"({summary['train_s_per_episode']:.3f} s/episode); checkpoint: {out / 'checkpoint.pt'}")
    return 0


def parse_overrides(items: list[str]) -> dict:
    """``["scouts.fov_cells=3"]`` -> ``{"scouts.fov_cells": 3}`` (TOML-typed values)."""
    import tomllib

    out = {}
    for it in items:
        if "=" not in it:
            raise ValueError(f"override {it!r} must look like table.field=value")
        k, v = it.split("=", 1)
        try:
            out[k.strip()] = tomllib.loads(f"x = {v.strip()}")["x"]
        except tomllib.TOMLDecodeError:
            out[k.strip()] = v.strip()
    return out


if __name__ == "__main__":
    raise SystemExit(main())
