"""Selection modes side by side (issue 3): paper vs xcs vs egreedy, camera on/off.

Runs the paper protocol for N learners per cell with the default params, tests
each learner's best FCS of the last block greedily from both poses, and writes a
Markdown table and JSON to OUT. Usage:

    python sweeps/selection_study.py --learners 1000 --out runs/selection
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import fqjax  # noqa: F401  (gives JAX one CPU device per core before it starts)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--learners", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/selection")
    args = ap.parse_args()
    import numpy as np

    from fqjax import files
    from fqjax.studies import stats

    rows, curves = [], {}
    for selection in ("paper", "xcs", "egreedy"):
        for camera in (True, False):
            config = fqjax.Config(selection=selection)
            p = fqjax.default_params(config)
            p = p.replace(env=p.env.replace(camera=camera))
            r = fqjax.train(args.seed, config, p, args.learners)
            _, suc = fqjax.test_fcs(r)
            both = suc.all(axis=1)
            first = stats.bootstrap_mean_ci(r.block_mean("payoff")[:, 0])
            last = stats.bootstrap_mean_ci(r.block_mean("payoff")[:, -1])
            last_s = stats.bootstrap_mean_ci(r.block_mean("success")[:, -1])
            row = {"selection": selection, "camera": camera, "learners": args.learners,
                   "payoff_block1": [float(v) for v in first],
                   "payoff_block30": [float(v) for v in last],
                   "success_block30": [float(v) for v in last_s],
                   "test_both": list(stats.wilson_ci(both.sum(), both.size)),
                   "stop_share_best_fcs": float(np.mean(r.best_fcs == 5)),
                   "mean_fitness_by_command": r.state.fitness.mean(axis=(0, 1)).round(4).tolist()}
            curve = stats.bootstrap_mean_ci(r.block_mean("payoff"))
            row["payoff_per_block"] = [c.tolist() for c in curve]
            curves[f"{selection}, camera {'on' if camera else 'off'}"] = curve
            rows.append(row)
            print(json.dumps({k: v for k, v in row.items() if k != "payoff_per_block"}),
                  flush=True)
    out = Path(args.out)
    files.write_json(out / "selection.json", rows)
    f = lambda v: f"{v[0]:.3f} [{v[1]:.3f}, {v[2]:.3f}]"  # noqa: E731
    lines = ["| selection | camera | payoff, block 1 | payoff, block 30 | success rate, block 30 "
             "| best FCS behind the ball from both poses | STOP share of best FCS's rules |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['selection']} | {'on' if r['camera'] else 'off'} | "
                     f"{f(r['payoff_block1'])} | {f(r['payoff_block30'])} | "
                     f"{f(r['success_block30'])} | {f(r['test_both'])} | "
                     f"{r['stop_share_best_fcs']:.2f} |")
    files.write_text(out / "selection.md", "\n".join(lines) + "\n")
    from fqjax.app import figures as plots
    plots.block_curves(out / "selection.png", curves,
                       title=f"paper protocol, {args.learners} learners each (mean, 95% CI)")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
