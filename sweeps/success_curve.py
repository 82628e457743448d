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
re-test is run here, the same runs ``fqjax.train`` would run, so that a stop counts
one re-test, as a run of that length does. Environment steps are counted two ways:
the training trials' (``Result.steps``), and those plus the re-test's (the greedy
runs that pick the best FCS are steps of the environment too: 100 runs). The final
test's runs are not counted, as for every peer. Seconds: wall time in ``fqjax.train``
(compile included) up to the stop plus that stop's re-test, and this process's CPU
time for the same (all cores).
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import fqjax
from fqjax import keys
from fqjax.app.bench import machine_facts
from fqjax.learner.protocol import best_trial
from fqjax.learner.rollout import test_run
from fqjax.studies import stats
from fqjax.xla_options import compiler_options


def retest_program(config, env):
    """jit(f(learner keys [n, 2], FCSs i32[n, F, rules], params [n]) -> (i32[n], f32[n, F])):
    ``best="retest"``'s re-test of each learner's F FCSs (the same runs:
    ``keys.retest_key``, ``env.num_test_starts`` of them): its env steps in all, and
    each FCS's mean payoff (the score ``fqjax.train`` picks by)."""
    runs = env.num_test_starts

    def one(lkey, fcs_set, params):
        def per_fcs(w):
            r = jax.vmap(lambda i: test_run(keys.retest_key(lkey, i), w, i % runs, params,
                                            config, env))(jnp.arange(runs))
            return r.steps.sum(), r.payoff.mean()
        steps, score = jax.vmap(per_fcs)(fcs_set)
        return steps.sum(), score
    # fqjax's own options (YNNPACK fusions off): with the small-loop option that
    # ``import fqjax`` sets, XLA:CPU cannot compile this loop with them on
    # ("Fusion kind not implemented on CPU").
    return jax.jit(jax.vmap(one), compiler_options=compiler_options())


def retest(result, winners, program):
    """(best FCS i32[N, rules], its score f32[N], re-test steps i64[N]) of the last
    block's FCSs ``winners`` [N, F, rules], picked as ``fqjax.train`` picks
    (``best_trial``: the highest score, ties to the latest); the learners split over
    the local devices."""
    n = result.num_learners
    lkeys = np.asarray(keys.learner_keys(jnp.asarray(result.key), jnp.asarray(result.learner_ids)))
    winners = np.asarray(winners, np.int32)
    devices = jax.local_devices()
    per = -(-n // len(devices))
    parts = []
    for d, lo in zip(devices, range(0, n, per)):
        sl = slice(lo, lo + per)
        args = (lkeys[sl], winners[sl], jax.tree.map(lambda x: x[sl], result.params))
        parts.append(program(*jax.device_put(args, d)))   # dispatched: the devices overlap
    steps = np.concatenate([np.asarray(s) for s, _ in parts]).astype(np.int64)
    score = np.concatenate([np.asarray(sc) for _, sc in parts])
    j = best_trial(score)
    rows = np.arange(n)
    return winners[rows, j], score[rows, j], steps


def cpu_seconds():
    t = os.times()
    return t.user + t.system


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", required=True)
    ap.add_argument("--learners", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=2031)
    ap.add_argument("--stepping", default="lockstep", choices=("lockstep", "lanes"))
    ap.add_argument("--every", type=int, default=3, help="blocks between stops")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    env = fqjax.make_env(a.task)
    config = fqjax.default_config(env, selection="optimistic")
    params = fqjax.default_params(config, env)
    if config.blocks % a.every:
        raise SystemExit(f"--every {a.every} must divide the protocol's {config.blocks} blocks")
    if float(params.epsilon) != 0.0:
        raise SystemExit("the defaults explore (epsilon > 0): stops would not equal shorter runs")
    # Trained by payoff pick (no re-test inside train: the trials are the same), the
    # re-test run and timed here, so that each stop counts one re-test, as a run of
    # that length would.
    part = config.replace(blocks=a.every, best="payoff")
    program = retest_program(config, env)
    result, train_wall, train_cpu, rows = None, 0.0, 0.0, []
    for stop in range(a.every, config.blocks + 1, a.every):
        seen = {}
        w0, c0 = time.perf_counter(), cpu_seconds()
        result = fqjax.train(None if result else a.seed, part, params, a.learners, env,
                             init=result, stepping=a.stepping,
                             callback=lambda b, out: seen.update(out=out))
        train_wall += time.perf_counter() - w0
        train_cpu += cpu_seconds() - c0
        w0, c0 = time.perf_counter(), cpu_seconds()
        if config.best == "retest":
            fcs, _, retest_steps = retest(result, seen["out"].winners, program)
        else:
            fcs, retest_steps = result.best_fcs, np.zeros(a.learners, np.int64)
        pick_wall, pick_cpu = time.perf_counter() - w0, cpu_seconds() - c0
        _, suc = fqjax.evaluate(result, fcs)
        every = suc.all(axis=1)
        rate, lo, hi = stats.wilson_ci(int(every.sum()), every.size)
        train_steps = result.steps.sum(axis=1).astype(np.float64)
        row = {"blocks": stop, "trials": stop * config.trials_per_block,
               "train_steps_per_learner": float(train_steps.mean()),
               "retest_steps_per_learner": float(retest_steps.mean()),
               "steps_per_learner": float((train_steps + retest_steps).mean()),
               "test_all": rate, "test_all_ci95": [lo, hi],
               "test_success_per_run": float(suc.mean()),
               "train_wall_s": train_wall + pick_wall, "train_cpu_s": train_cpu + pick_cpu,
               "retest_wall_s": pick_wall}
        rows.append(row)
        print(f"{a.task} block {stop}: {rate:.3f} [{lo:.3f}, {hi:.3f}] from all 10 starts; "
              f"steps per learner {row['train_steps_per_learner']:,.0f} training "
              f"+ {row['retest_steps_per_learner']:,.0f} re-test; {row['train_wall_s']:.0f} s "
              f"wall ({pick_wall:.0f} s of it the re-test), {row['train_cpu_s']:.0f} s CPU",
              flush=True)
    doc = {"task": a.task, "learners": a.learners, "seed": a.seed, "stepping": a.stepping,
           "command": "python sweeps/success_curve.py " + " ".join(
               f"--{k.replace('_', '-')} {v}" for k, v in vars(a).items()),
           "best": config.best, "cpu": machine_facts()["cpu"], "devices": len(jax.devices()),
           "curve": rows}
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(a.out).with_suffix(".tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n")
    tmp.replace(a.out)


if __name__ == "__main__":
    main()
