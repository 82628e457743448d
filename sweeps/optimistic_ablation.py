"""What makes ``selection="optimistic"`` work: each ingredient taken away in turn.

1000 learners (root key 2026, seeds no search used) per row, the paper's protocol;
the share of learners whose best FCS gets behind the ball from both poses (Wilson
95% CI). Writes OUT/ablation.{json,md}:

    python sweeps/optimistic_ablation.py --out docs/best
"""
from __future__ import annotations

import argparse
from pathlib import Path

import fqjax  # noqa: F401  (gives JAX one CPU device per core before it starts)

ROWS = [
    ("optimistic (all defaults)", {}, {}),
    ("q_init 0 (no optimism)", {}, {"q_init": 0.0}),
    ("exploration constant (no decay)", {"explore": "constant"}, {}),
    ("credit all active rules", {"credit": "all"}, {}),
    ("SARSA target", {"target": "sarsa"}, {}),
    ("egreedy (its own defaults)", None, None),
]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--learners", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--out", default="runs/best")
    args = ap.parse_args()
    from fqjax import files
    from fqjax.studies import stats
    rows = []
    for name, cfg_kw, p_kw in ROWS:
        config = fqjax.Config(selection="egreedy") if cfg_kw is None else \
            fqjax.Config(selection="optimistic", **cfg_kw)
        params = fqjax.default_params(config).replace(**(p_kw or {}))
        r = fqjax.train(args.seed, config, params, args.learners)
        _, suc = fqjax.evaluate(r)
        both = suc.all(axis=1)
        rate, lo, hi = stats.wilson_ci(int(both.sum()), both.size)
        rows.append({"row": name, "test_both": rate, "ci95": [lo, hi],
                     "payoff_block30": float(r.block_mean("payoff")[:, -1].mean()),
                     "steps_per_learner": float(r.steps.sum(axis=1).mean())})
        print(f"{name}: {rate:.3f} [{lo:.3f}, {hi:.3f}]", flush=True)
    lines = ["| variant | behind the ball from both poses [95% CI] | payoff, block 30 | "
             "env steps per learner |", "|---|---|---:|---:|"]
    lines += [f"| {r['row']} | {r['test_both']:.3f} [{r['ci95'][0]:.3f}, {r['ci95'][1]:.3f}] | "
              f"{r['payoff_block30']:.3f} | {r['steps_per_learner']:,.0f} |" for r in rows]
    files.write_json(Path(args.out) / "ablation.json", rows)
    files.write_text(Path(args.out) / "ablation.md", "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
