"""What makes ``selection="optimistic"`` work: each ingredient taken away in turn.

1000 learners (root key 2026, seeds no search used) per row, the paper's protocol;
the share of learners whose best FCS gets behind the ball from both poses (Wilson
95% CI). Writes OUT/ablation.{json,md}:

    python sweeps/optimistic_ablation.py --out docs/best
"""
from __future__ import annotations

import argparse
from pathlib import Path

import fqjax

ROWS = [
    ("optimistic (all defaults)", {}, {}),
    ("q_init 0 (no optimism)", {}, {"q_init": 0.0}),
    ("exploration constant (no decay)", {"explore": "constant"}, {}),
    ("credit all active rules", {"credit": "all"}, {}),
    ("SARSA target", {"target": "sarsa"}, {}),
    ("egreedy (its own defaults)", None, None),
]


#: --tiny: the smallest run of the same code (tests/test_sweeps.py): the first and the
#: last row (the optimistic defaults, egreedy's).
TINY = dict(learners=4, rows=[0, len(ROWS) - 1], blocks=1, trials_per_block=2)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--learners", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--rows", type=int, nargs="+", default=list(range(len(ROWS))),
                    help="the rows to run, by index (default: all)")
    ap.add_argument("--blocks", type=int, default=None, help="blocks (default: the paper's 30)")
    ap.add_argument("--trials-per-block", type=int, default=None, help="(default 10)")
    ap.add_argument("--out", default="runs/best")
    ap.add_argument("--tiny", action="store_true",
                    help="the test's run (tests/test_sweeps.py): the first and the last row, 4 "
                         "learners, 1 block of 2 trials; writes only under --out")
    args = ap.parse_args(argv)
    if args.tiny:
        ap.set_defaults(**TINY)
        args = ap.parse_args(argv)
    return args


def row(name, cfg_kw, p_kw, args, protocol):
    """One row: train, test, the share passing from both poses with its Wilson CI."""
    config = fqjax.Config(selection="egreedy", **protocol) if cfg_kw is None else \
        fqjax.Config(selection="optimistic", **cfg_kw, **protocol)
    params = fqjax.default_params(config).replace(**(p_kw or {}))
    r = fqjax.train(args.seed, config, params, args.learners)
    _, suc = fqjax.evaluate(r)
    both = suc.all(axis=1)
    rate, lo, hi = fqjax.wilson_ci(int(both.sum()), both.size)
    return {"row": name, "test_both": rate, "ci95": [lo, hi],
            "payoff_block30": float(r.block_mean("payoff")[:, -1].mean()),
            "steps_per_learner": float(r.steps.sum(axis=1).mean())}


def main(argv=None):
    args = parse_args(argv)
    protocol = {k: v for k, v in (("blocks", args.blocks),
                                  ("trials_per_block", args.trials_per_block)) if v is not None}
    rows = []
    for i in args.rows:
        rows.append(row(*ROWS[i], args, protocol))
        r = rows[-1]
        print(f"{r['row']}: {r['test_both']:.3f} [{r['ci95'][0]:.3f}, {r['ci95'][1]:.3f}]",
              flush=True)
    lines = ["| variant | behind the ball from both poses [95% CI] | payoff, block 30 | "
             "env steps per learner |", "|---|---|---:|---:|"]
    lines += [f"| {r['row']} | {r['test_both']:.3f} [{r['ci95'][0]:.3f}, {r['ci95'][1]:.3f}] | "
              f"{r['payoff_block30']:.3f} | {r['steps_per_learner']:,.0f} |" for r in rows]
    fqjax.write_json(Path(args.out) / "ablation.json", rows)
    fqjax.write_text(Path(args.out) / "ablation.md", "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
