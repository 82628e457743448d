"""What an untrained FCS does: the greedy test of uniformly random winners.

The baseline a task's test figures are read against (a learner whose best FCS passes
no more often than random winners has learned nothing the test can see). For each
task: ``--learners`` FCSs with every rule's action drawn uniformly (numpy, seed
``--seed``), tested exactly as ``fqjax.evaluate`` tests a best FCS (the env's test
starts, noise on, each learner's own test keys). Writes OUT/random_fcs.{json,md}:

    python sweeps/random_fcs.py --tasks CartPole-v1 MountainCar-v0 Acrobot-v1 --out docs/gymnax
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import fqjax


def run(task, learners, seed, protocol=None):
    """The test of ``learners`` random FCSs on the grid of ``task``'s defaults (for the
    protocol ``protocol``: Config fields, default the paper's)."""
    env = fqjax.make_env(task)
    config = fqjax.default_config(env, **(protocol or {})).replace(blocks=1, trials_per_block=1)
    # A one-trial run only to get a Result (keys, params, env) to test FCSs with.
    r = fqjax.train(seed, config, None, learners, env)
    rng = np.random.default_rng(seed)
    fcs = rng.integers(0, config.num_actions, size=r.best_fcs.shape).astype(r.best_fcs.dtype)
    pay, suc = fqjax.evaluate(r, fcs)
    every = suc.all(axis=1)
    rate, lo, hi = fqjax.wilson_ci(int(every.sum()), every.size)
    return {"task": task, "learners": learners, "seed": seed, "rules": config.num_rules,
            "test_payoff": float(pay.mean()), "test_success_per_run": float(suc.mean()),
            "test_all": rate, "test_all_ci95": [lo, hi]}


#: --tiny: the smallest run of the same code (tests/test_sweeps.py).
TINY = dict(tasks=["CartPole-v1"], learners=4, blocks=1)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=["CartPole-v1", "MountainCar-v0", "Acrobot-v1"])
    ap.add_argument("--learners", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--blocks", type=int, default=None,
                    help="the protocol whose default grid the FCSs use (default: the paper's 30 "
                         "blocks)")
    ap.add_argument("--out", default="runs/gymnax")
    ap.add_argument("--tiny", action="store_true",
                    help="the test's run (tests/test_sweeps.py): CartPole-v1, 4 FCSs on the grid "
                         "of a 1-block protocol; writes only under --out")
    args = ap.parse_args(argv)
    if args.tiny:
        ap.set_defaults(**TINY)
        args = ap.parse_args(argv)
    return args


def main(argv=None):
    args = parse_args(argv)
    protocol = {} if args.blocks is None else {"blocks": args.blocks}
    rows = []
    for task in args.tasks:
        rows.append(run(task, args.learners, args.seed, protocol))
        print(rows[-1], flush=True)
    lines = ["| task | rules | random FCSs | test: payoff | test: success per run | "
             "succeeds from all test starts [95% CI] |", "|---|---:|---:|---:|---:|---|"]
    for r in rows:
        lo, hi = r["test_all_ci95"]
        lines.append(f"| {r['task']} | {r['rules']} | {r['learners']} | {r['test_payoff']:.3f} | "
                     f"{r['test_success_per_run']:.3f} | {r['test_all']:.3f} [{lo:.3f}, {hi:.3f}] |")
    out = Path(args.out)
    fqjax.write_json(out / "random_fcs.json", rows)
    fqjax.write_text(out / "random_fcs.md", "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
