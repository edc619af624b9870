"""Fit a net to the rollout advantages over masked myopic (PREREGISTRATION.md, part 2).

    PYTHONPATH=. python docs/results/issue14/headroom/fit.py --arm RF --out logs/issue14/headroom/RF.pt \
        logs/issue14/headroom/part0.pkl logs/issue14/headroom/part1.pkl

Model: ``100 * (Q(s, a) - Q(s, base))`` of a ``FactoredQNet`` with the input of the shipped
``gated_paper.pt`` (so the product's ``gated:CHECKPOINT:DELTA`` flies the result). Target: the mean
paired advantage of option ``a`` over masked myopic's choice, in points. Arms: ``RF`` fine-tunes
``gated_paper.pt``'s net; ``RS`` is a fresh net whose observation-map embedding is zero and frozen.
Prints the held-out losses (and of the zero predictor, the unfitted net and the noise floor) as JSON.
"""

import argparse
import copy
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from headroom import advantages, load  # noqa: E402

from contracts.scenario import load_scenario  # noqa: E402
from policy.api import CHECKPOINT_DIR, load_checkpoint, load_policy, save_checkpoint  # noqa: E402
from policy.durations import TeamModel  # noqa: E402
from policy.qnet import FactoredQNet  # noqa: E402
from policy.sartsa import _batch, featurize_for  # noqa: E402

BASE_NET = CHECKPOINT_DIR / "gated_paper.pt"
LR = {"RF": 1e-4, "RS": 1e-3}
EPOCHS, BATCH_STATES = 100, 32


def rows(states, net, team):
    """Per state: (features, options other than the base, base, targets [points], target SE^2)."""
    out = []
    for s in states:
        d = advantages(s)
        keep = [j for j, a in enumerate(s["options"]) if a != s["base"]]
        f = featurize_for(net, s["inp"], team, explore_return=True)
        y = d[keep].mean(1)
        se2 = d[keep].var(1, ddof=1) / d.shape[1]
        out.append((f, [s["options"][j] for j in keep], s["base"], y.astype(np.float32), se2))
    return out


def predict(net, batch) -> tuple[torch.Tensor, torch.Tensor]:
    pa = [(f, a) for f, opts, b, _, _ in batch for a in opts]
    pb = [(f, b) for f, opts, b, _, _ in batch for _ in opts]
    y = torch.from_numpy(np.concatenate([r[3] for r in batch]))
    return 100.0 * (net(*_batch(pa)) - net(*_batch(pb))), y


def loss_of(net, data) -> float:
    with torch.no_grad():
        p, y = predict(net, data)
        return float(((p - y) ** 2).mean())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--arm", choices=sorted(LR), required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--epochs", type=int, default=EPOCHS, help="(the pre-registered run: 100; fewer to debug)")
    ap.add_argument("parts", nargs="+")
    args = ap.parse_args(argv)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    sc = load_scenario("paper")
    team = TeamModel.from_scenario(sc)
    states, meta = load(args.parts)
    base_net, base_meta = load_checkpoint(BASE_NET)
    if args.arm == "RF":
        net = copy.deepcopy(base_net)
    else:
        net = make_net_like(base_net)
        with torch.no_grad():
            net.obs.weight.zero_()
        net.obs.weight.requires_grad_(False)
    fit = rows([s for s in states if s["world"] % 10 != 9], net, team)
    held = rows([s for s in states if s["world"] % 10 == 9], net, team)
    # the unfitted net's own Q differences (gated_paper.pt), checked against the product's policy
    pol = load_policy(str(BASE_NET), sc)
    s0 = next(s for s in states if s["world"] % 10 == 9)
    q = pol.q_values(s0["inp"])
    with torch.no_grad():
        p, _ = predict(base_net, held[:1])
    mine = 100.0 * (q[held[0][1]] - q[held[0][2]])
    assert np.allclose(p.numpy(), mine, atol=1e-2), (p, mine)  # the same input as the product's policy
    sparse = [net.obs.weight, net.act.weight] if args.arm == "RF" else [net.act.weight]
    dense = [p for n, p in net.named_parameters() if n not in ("obs.weight", "act.weight")]
    opt_s = torch.optim.SparseAdam(sparse, lr=LR[args.arm])
    opt_d = torch.optim.Adam(dense, lr=LR[args.arm])
    zero = float(np.mean(np.concatenate([r[3] for r in held]) ** 2))
    res = {"arm": args.arm, "fit_states": len(fit), "held_states": len(held),
           "fit_pairs": int(sum(len(r[1]) for r in fit)), "held_pairs": int(sum(len(r[1]) for r in held)),
           "held_loss_zero_predictor": zero, "held_loss_unfitted_gated_paper": loss_of(base_net, held),
           "held_noise_floor": float(np.mean(np.concatenate([r[4] for r in held]))), "epochs": []}
    best, best_sd = np.inf, None
    for ep in range(args.epochs):
        order = rng.permutation(len(fit))
        tot = 0.0
        for i in range(0, len(order), BATCH_STATES):
            p, y = predict(net, [fit[j] for j in order[i:i + BATCH_STATES]])
            loss = ((p - y) ** 2).mean()
            opt_s.zero_grad()
            opt_d.zero_grad()
            loss.backward()
            opt_s.step()
            opt_d.step()
            tot += float(loss.detach()) * len(y)
        h = loss_of(net, held)
        res["epochs"].append({"epoch": ep, "fit_loss": tot / res["fit_pairs"], "held_loss": h})
        print(f"epoch {ep}: fit {tot / res['fit_pairs']:.4f} held {h:.4f}", flush=True)
        if h < best:
            best, best_sd = h, copy.deepcopy(net.state_dict())
    net.load_state_dict(best_sd)
    res["best_epoch"] = int(np.argmin([e["held_loss"] for e in res["epochs"]]))
    res["held_loss_best"] = best
    m = copy.deepcopy(base_meta)
    m.pop("gate", None)
    m["rollout_fit"] = {"arm": args.arm, "lr": LR[args.arm], "best_epoch": res["best_epoch"],
                        "data": meta, "recipe": "docs/results/issue14/headroom/PREREGISTRATION.md"}
    save_checkpoint(args.out, net, m)
    saved, _ = load_checkpoint(args.out)  # as the product loads it (embeddings stored in float16)
    res["held_loss_saved"] = loss_of(saved, held)
    args.out.with_suffix(".json").write_text(json.dumps(res, indent=1))
    print(json.dumps({k: v for k, v in res.items() if k != "epochs"}, indent=1))
    return 0


def make_net_like(ref):
    """A fresh net (seed 0) with ``ref``'s architecture."""
    torch.manual_seed(0)
    return FactoredQNet(**ref.arch())


if __name__ == "__main__":
    raise SystemExit(main())
