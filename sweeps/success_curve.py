"""Success against environment steps for the fuzzy learner at its defaults (issue 23,
items 1 and 5): the run of ``fqjax train --env TASK --selection optimistic`` stopped
every few blocks, its best FCS tested from all 10 test starts each time.

    python sweeps/success_curve.py --task CartPole-v1 --learners 1000 --seed 2031 \\
        --stepping lanes --every 3 --out docs/gymnax_defaults/CartPole-v1_curve.json

The run goes ``--every`` blocks at a time (``fqjax.train(init=...)``). At the
defaults ε = 0, so the exploration schedule scales nothing the optimistic mode uses
and each stop is the same as a run of that many blocks: the last stop is
``fqjax train``'s run, bit for bit (its test figure is the one ``docs/gymnax.md``
prints). At each stop: the best FCS of that block (``best="retest"``: re-tested
greedily, 10 runs for each of the block's 10 FCSs), then the final test (10 runs
from the env's test starts, ``fqjax.evaluate``).

The stops train with the payoff pick (the trials do not depend on the pick) and the
re-test is ``fqjax.retest`` on the block's FCSs (the pick and the runs of
``fqjax.train(best="retest")``), so that a stop counts one re-test, as a run of that
length does. Environment steps are counted two ways:
the training trials' (``Result.steps``), and those plus the re-test's (the greedy
runs that pick the best FCS are steps of the environment too: 100 runs). The final
test's runs are not counted, as for every peer. Seconds: wall time in ``fqjax.train``
(compile included) up to the stop plus that stop's re-test, and this process's CPU
time for the same (all cores).
"""
from __future__ import annotations

import argparse
import os
import time

import jax
import numpy as np

import fqjax


def cpu_seconds():
    t = os.times()
    return t.user + t.system


#: --tiny: the smallest run of the same code (tests/test_sweeps.py): two stops of 1 block.
TINY = dict(task="CartPole-v1", learners=4, blocks=2, every=1, trials_per_block=2)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default=None, help="a task name (required)")
    ap.add_argument("--learners", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=2031)
    ap.add_argument("--stepping", default="lockstep", choices=("lockstep", "lanes"))
    ap.add_argument("--every", type=int, default=3, help="blocks between stops")
    ap.add_argument("--blocks", type=int, default=None, help="blocks (default: the paper's 30)")
    ap.add_argument("--trials-per-block", type=int, default=None, help="(default 10)")
    ap.add_argument("--out", required=True, help="the JSON file to write")
    ap.add_argument("--tiny", action="store_true",
                    help="the test's run (tests/test_sweeps.py): CartPole-v1, 4 learners, two "
                         "stops of 1 block of 2 trials; writes only --out")
    a = ap.parse_args(argv)
    if a.tiny:
        ap.set_defaults(**TINY)
        a = ap.parse_args(argv)
    if a.task is None:
        ap.error("--task is required")
    return a


def setup(a):
    """(env, Config, Params) of ``fqjax train --env TASK --selection optimistic``, checked
    for what the stops need."""
    env = fqjax.make_env(a.task)
    protocol = {k: v for k, v in (("blocks", a.blocks),
                                  ("trials_per_block", a.trials_per_block)) if v is not None}
    config = fqjax.default_config(env, selection="optimistic", **protocol)
    params = fqjax.default_params(config, env)
    if config.blocks % a.every:
        raise SystemExit(f"--every {a.every} must divide the protocol's {config.blocks} blocks")
    if float(params.epsilon) != 0.0:
        raise SystemExit("the defaults explore (epsilon > 0): stops would not equal shorter runs")
    return env, config, params


def stop_row(a, config, result, stop, clocks, pick_s, retest_steps, fcs):
    """One stop: the final test of the picked FCSs, env steps two ways, the seconds."""
    _, suc = fqjax.evaluate(result, fcs)
    every = suc.all(axis=1)
    rate, lo, hi = fqjax.wilson_ci(int(every.sum()), every.size)
    train_steps = result.steps.sum(axis=1).astype(np.float64)
    return {"blocks": stop, "trials": stop * config.trials_per_block,
            "train_steps_per_learner": float(train_steps.mean()),
            "retest_steps_per_learner": float(retest_steps.mean()),
            "steps_per_learner": float((train_steps + retest_steps).mean()),
            "test_all": rate, "test_all_ci95": [lo, hi],
            "test_success_per_run": float(suc.mean()),
            "train_wall_s": clocks[0] + pick_s[0], "train_cpu_s": clocks[1] + pick_s[1],
            "retest_wall_s": pick_s[0]}


def curve(a, env, config, params):
    """The rows of every stop: train ``--every`` blocks more (payoff pick), re-test the
    last block's FCSs as ``best="retest"`` would, test the pick."""
    part = config.replace(blocks=a.every, best="payoff")
    result, clocks, rows = None, [0.0, 0.0], []
    for stop in range(a.every, config.blocks + 1, a.every):
        seen = {}
        w0, c0 = time.perf_counter(), cpu_seconds()
        result = fqjax.train(None if result else a.seed, part, params, a.learners, env,
                             init=result, stepping=a.stepping,
                             callback=lambda b, out: seen.update(out=out))
        clocks = [clocks[0] + time.perf_counter() - w0, clocks[1] + cpu_seconds() - c0]
        w0, c0 = time.perf_counter(), cpu_seconds()
        if config.best == "retest":
            fcs, _, retest_steps = fqjax.retest(result, seen["out"].winners)
        else:
            fcs, retest_steps = result.best_fcs, np.zeros(a.learners, np.int64)
        pick_s = (time.perf_counter() - w0, cpu_seconds() - c0)
        rows.append(stop_row(a, config, result, stop, clocks, pick_s, retest_steps, fcs))
        r = rows[-1]
        print(f"{a.task} block {stop}: {r['test_all']:.3f} [{r['test_all_ci95'][0]:.3f}, "
              f"{r['test_all_ci95'][1]:.3f}] from all 10 starts; steps per learner "
              f"{r['train_steps_per_learner']:,.0f} training + "
              f"{r['retest_steps_per_learner']:,.0f} re-test; {r['train_wall_s']:.0f} s wall "
              f"({pick_s[0]:.0f} s of it the re-test), {r['train_cpu_s']:.0f} s CPU", flush=True)
    return rows


def main(argv=None):
    a = parse_args(argv)
    env, config, params = setup(a)
    rows = curve(a, env, config, params)
    given = {k: v for k, v in vars(a).items() if v is not None and v is not False}
    doc = {"task": a.task, "learners": a.learners, "seed": a.seed, "stepping": a.stepping,
           "command": "python sweeps/success_curve.py " + " ".join(
               f"--{k.replace('_', '-')}" + ("" if v is True else f" {v}")
               for k, v in given.items()),
           "best": config.best, "cpu": fqjax.machine_facts()["cpu"],
           "devices": len(jax.devices()), "curve": rows}
    fqjax.write_json(a.out, doc)


if __name__ == "__main__":
    main()
