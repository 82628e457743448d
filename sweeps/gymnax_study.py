"""The fuzzy learners on gymnax's classic-control tasks (issue 13): does each
selection mode learn, and how well?

For every task and selection mode: ``--learners`` learners (seed 0) through the
paper's protocol (30 blocks x 10 trials, random starts from gymnax's reset),
``fqjax.default_config(env, selection=mode)`` and ``fqjax.default_params`` (for
``optimistic``, the partitions and numbers derived from the task; 3 sets per input
and Params' defaults for the other modes), or with ``--chase-ball-settings`` the
defaults as they were before (``sweeps/chase_ball_settings.py``: 3 sets per input
and chase-ball's numbers; docs/gymnax.md's tables "with chase-ball's settings"),
then the greedy test of each best FCS from 10 random starts. Writes per task and
mode the block curves with 95% bootstrap bands, the final-block payoff, success
from all 10 test starts (Wilson CI), environment steps per learner and live
learner-steps/s (wall time of ``fqjax.train``, compile included), to
OUT/gymnax_study.{json,md} and OUT/curves.png:

    python sweeps/gymnax_study.py --chase-ball-settings --out docs/gymnax
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import fqjax

TASKS = ("CartPole-v1", "MountainCar-v0", "Acrobot-v1")
MODES = ("paper", "xcs", "egreedy", "optimistic")


def tuned_params(folder, task, mode):
    """The best configuration of ``sweeps/best_search.py --env TASK --selection MODE``
    (its last stage, on 256 seeds), with the q guard the search used; None if absent."""
    import json
    path = Path(folder) / f"search_{task}_{mode}.json"
    if not path.exists():
        return None
    best = json.loads(path.read_text())["final"][0]
    return {**best["params"], "q_max": 1000.0}


def run(task, mode, learners, seed=0, params_kw=None, chase_ball=False, protocol=None):
    env = fqjax.make_env(task)
    protocol = protocol or {}
    if chase_ball:
        from chase_ball_settings import settings
        config, params = settings(env, mode, **protocol)
    else:
        config = fqjax.default_config(env, selection=mode, **protocol)
        params = fqjax.default_params(config, env)
    params = params.replace(**(params_kw or {}))
    t0 = time.perf_counter()                              # compile included
    r = fqjax.train(seed, config, params, learners, env)
    wall = time.perf_counter() - t0
    pay, suc = fqjax.evaluate(r)
    every = suc.all(axis=1)
    curve = fqjax.bootstrap_mean_ci(r.block_mean("payoff"))
    s_curve = fqjax.bootstrap_mean_ci(r.block_mean("success"))
    rate, lo, hi = fqjax.wilson_ci(int(every.sum()), every.size)
    steps = int(r.steps.sum())
    return {"task": task, "mode": mode + (" (tuned)" if params_kw else ""),
            "params": params_kw, "learners": learners, "rules": config.num_rules,
            "train_s": wall, "live_steps_per_s": steps / wall,
            "steps_per_learner": steps / learners,
            "payoff_block1": float(curve[0][0]), "payoff_block30": float(curve[0][-1]),
            "payoff_block30_ci95": [float(curve[1][-1]), float(curve[2][-1])],
            "success_block30": float(s_curve[0][-1]),
            "test_payoff": float(pay.mean()), "test_success_per_run": float(suc.mean()),
            "test_all": rate, "test_all_ci95": [lo, hi],
            "curve": [c.tolist() for c in curve], "success_curve": [c.tolist() for c in s_curve]}


def table(rows):
    lines = ["| task | mode | payoff, block 1 | payoff, block 30 [95% CI] | test: success per run | "
             "best FCS succeeds from all 10 test starts [95% CI] | env steps per learner | "
             "M learner-steps/s |", "|---|---|---:|---|---:|---|---:|---:|"]
    for r in rows:
        lo, hi = r["payoff_block30_ci95"]
        tlo, thi = r["test_all_ci95"]
        lines.append(f"| {r['task']} | {r['mode']} | {r['payoff_block1']:.3f} | "
                     f"{r['payoff_block30']:.3f} [{lo:.3f}, {hi:.3f}] | "
                     f"{r['test_success_per_run']:.3f} | {r['test_all']:.3f} [{tlo:.3f}, {thi:.3f}] | "
                     f"{r['steps_per_learner']:,.0f} | {r['live_steps_per_s'] / 1e6:.2f} |")
    return "\n".join(lines) + "\n"


def figure(rows, path):
    import numpy as np
    plt = fqjax.pyplot()
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.6 * len(tasks), 3.6), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for r in (r for r in rows if r["task"] == task):
            mean, lo, hi = (np.asarray(c) for c in r["curve"])
            b = np.arange(1, len(mean) + 1)
            line, = ax.plot(b, mean, lw=1.5, label=f"{r['mode']} (test {100 * r['test_all']:.0f}%)")
            ax.fill_between(b, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
        ax.set(title=task, xlabel="block (10 trials)", ylabel="normalised payoff", ylim=(0, 1))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    fqjax.save_figure(fig, path)
    plt.close(fig)


#: --tiny: the smallest run of the same code (tests/test_sweeps.py).
TINY = dict(tasks=["CartPole-v1"], modes=["optimistic"], learners=4, blocks=1,
            trials_per_block=2)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=list(TASKS))
    ap.add_argument("--modes", nargs="+", default=list(MODES))
    ap.add_argument("--learners", type=int, default=1000)
    ap.add_argument("--blocks", type=int, default=None, help="blocks (default: the paper's 30)")
    ap.add_argument("--trials-per-block", type=int, default=None, help="(default 10)")
    ap.add_argument("--out", default="runs/gymnax")
    ap.add_argument("--tuned", default=None, metavar="DIR",
                    help="use each mode's best params from DIR/search_TASK_MODE.json "
                         "(sweeps/best_search.py --env TASK --selection MODE), skip the rest")
    ap.add_argument("--chase-ball-settings", action="store_true",
                    help="the defaults before they were derived per task: 3 sets per input, "
                         "chase-ball's numbers for optimistic (sweeps/chase_ball_settings.py)")
    ap.add_argument("--tiny", action="store_true",
                    help="the test's run (tests/test_sweeps.py): CartPole-v1, optimistic, 4 "
                         "learners, 1 block of 2 trials; writes only under --out")
    args = ap.parse_args(argv)
    if args.tiny:
        ap.set_defaults(**TINY)
        args = ap.parse_args(argv)
    return args


def main(argv=None):
    args = parse_args(argv)
    out = Path(args.out)
    protocol = {k: v for k, v in (("blocks", args.blocks),
                                  ("trials_per_block", args.trials_per_block)) if v is not None}
    rows = []
    for task in args.tasks:
        for mode in args.modes:
            params_kw = tuned_params(args.tuned, task, mode) if args.tuned else None
            if args.tuned and params_kw is None:
                continue
            rows.append(run(task, mode, args.learners, params_kw=params_kw,
                            chase_ball=args.chase_ball_settings, protocol=protocol))
            r = rows[-1]
            print(f"{task} {mode}: payoff {r['payoff_block1']:.3f} -> {r['payoff_block30']:.3f}, "
                  f"test all {r['test_all']:.3f}, {r['steps_per_learner']:,.0f} steps/learner, "
                  f"{r['train_s']:.0f} s", flush=True)
            fqjax.write_json(out / "gymnax_study.json", rows)
            fqjax.write_text(out / "gymnax_study.md", table(rows))
    figure(rows, out / "curves.png")


if __name__ == "__main__":
    main()
