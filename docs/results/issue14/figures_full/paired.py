"""Add the paired difference against myopic to sweep rows recorded before `policy.evaluate` stored it.

    PYTHONPATH=. python docs/results/issue14/figures_full/paired.py docs/results/issue14/figures_full/sweep_fov.json \
        logs/issue14/sweeps_full "<the sweep's command>"

Each row's checkpoint (``WORK_DIR/sweep_<name>/<row>/checkpoint.pt``) and myopic are evaluated again
exactly as `policy.evaluate.sweep_row` did (same scenario overrides, trials and seed, so the same
worlds); the row's recorded mean rewards must come out equal, which checks that the checkpoint is the
row's. Then the per-trial rewards and the paired difference are added, and the report is rewritten
with `policy.evaluate.write_sweep_report`.
"""

import json
import sys
from pathlib import Path

from contracts.scenario import load_scenario
from policy.evaluate import evaluate, sweep_run_dir, vs_myopic, write_sweep_report


def main(argv) -> int:
    path, work, command = Path(argv[0]), Path(argv[1]), argv[2]
    sw = json.loads(path.read_text())
    base = load_scenario("paper")
    for r in sw["rows"]:
        label = r["config"]
        ck = str(sweep_run_dir(work, sw["sweep"], label) / "checkpoint.pt")
        res = evaluate(base.replace(**r["overrides"]), [ck, "myopic"], sw["trials"], sw["seed"], quiet=True)
        sp, my = res["policies"][ck], res["policies"]["myopic"]
        for got, want in ((sp, r["reward_mean"]), (my, r["myopic_reward_mean"])):
            if got["mean"]["discounted_reward"] != want:
                raise SystemExit(f"{label}: evaluated {got['mean']['discounted_reward']!r}, recorded {want!r}")
        r.update(vs_myopic(sp, my))
        print(f"{label}: {r['reward_mean']:.2f} - {r['myopic_reward_mean']:.2f} = "
              f"{r['diff_vs_myopic']:+.2f} (SE {r['diff_vs_myopic_se']:.2f})", flush=True)
    path.write_text(json.dumps(sw, indent=1))
    write_sweep_report(sw, path.parent, command)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
