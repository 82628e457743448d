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

import fqjax


SELECTIONS = ("paper", "xcs", "egreedy")

#: --tiny: the smallest run of the same code (tests/test_sweeps.py).
TINY = dict(learners=4, selections=["paper", "egreedy"], blocks=1, trials_per_block=2)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--learners", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--selections", nargs="+", default=list(SELECTIONS),
                    choices=list(fqjax.MODES["selection"]))
    ap.add_argument("--blocks", type=int, default=None, help="blocks (default: the paper's 30)")
    ap.add_argument("--trials-per-block", type=int, default=None, help="(default 10)")
    ap.add_argument("--out", default="runs/selection")
    ap.add_argument("--tiny", action="store_true",
                    help="the test's run (tests/test_sweeps.py): paper and egreedy, camera on "
                         "and off, 4 learners, 1 block of 2 trials; writes only under --out")
    args = ap.parse_args(argv)
    if args.tiny:
        ap.set_defaults(**TINY)
        args = ap.parse_args(argv)
    return args


def cell(selection, camera, args, protocol):
    """One cell: (its row, its payoff per block with the 95% band)."""
    import numpy as np
    config = fqjax.Config(selection=selection, **protocol)
    p = fqjax.default_params(config)
    p = p.replace(env=p.env.replace(camera=camera))
    r = fqjax.train(args.seed, config, p, args.learners)
    _, suc = fqjax.evaluate(r)
    both = suc.all(axis=1)
    first = fqjax.bootstrap_mean_ci(r.block_mean("payoff")[:, 0])
    last = fqjax.bootstrap_mean_ci(r.block_mean("payoff")[:, -1])
    last_s = fqjax.bootstrap_mean_ci(r.block_mean("success")[:, -1])
    curve = fqjax.bootstrap_mean_ci(r.block_mean("payoff"))
    row = {"selection": selection, "camera": camera, "learners": args.learners,
           "payoff_block1": [float(v) for v in first],
           "payoff_block30": [float(v) for v in last],
           "success_block30": [float(v) for v in last_s],
           "test_both": list(fqjax.wilson_ci(both.sum(), both.size)),
           "stop_share_best_fcs": float(np.mean(r.best_fcs == 5)),
           "mean_fitness_by_command": r.state.fitness.mean(axis=(0, 1)).round(4).tolist(),
           "payoff_per_block": [c.tolist() for c in curve]}
    return row, curve


def table(rows):
    f = lambda v: f"{v[0]:.3f} [{v[1]:.3f}, {v[2]:.3f}]"  # noqa: E731
    lines = ["| selection | camera | payoff, block 1 | payoff, block 30 | success rate, block 30 "
             "| best FCS behind the ball from both poses | STOP share of best FCS's rules |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['selection']} | {'on' if r['camera'] else 'off'} | "
                     f"{f(r['payoff_block1'])} | {f(r['payoff_block30'])} | "
                     f"{f(r['success_block30'])} | {f(r['test_both'])} | "
                     f"{r['stop_share_best_fcs']:.2f} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    args = parse_args(argv)
    protocol = {k: v for k, v in (("blocks", args.blocks),
                                  ("trials_per_block", args.trials_per_block)) if v is not None}
    rows, curves = [], {}
    for selection in args.selections:
        for camera in (True, False):
            row, curve = cell(selection, camera, args, protocol)
            curves[f"{selection}, camera {'on' if camera else 'off'}"] = curve
            rows.append(row)
            print(json.dumps({k: v for k, v in row.items() if k != "payoff_per_block"}),
                  flush=True)
    out = Path(args.out)
    fqjax.write_json(out / "selection.json", rows)
    fqjax.write_text(out / "selection.md", table(rows))
    fqjax.block_curves(out / "selection.png", curves,
                       title=f"paper protocol, {args.learners} learners each (mean, 95% CI)")
    print(table(rows))


if __name__ == "__main__":
    main()
