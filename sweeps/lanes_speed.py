"""Lockstep against lanes: the whole optimistic protocol, end to end, per task.

Each measurement runs in its own process, lockstep and lanes alternating, so that a
shared machine's slow minutes fall on both. A process trains twice with the same
arguments: the first call's wall time includes compiling (what a user waits), the
second is the compiled rate. Both runs' decisions (every trial's steps and payoff,
the best FCSs) are compared with the lockstep run's. Writes OUT (JSON) and prints
a table:

    python sweeps/lanes_speed.py --out docs/lanes_speed.json
    python sweeps/lanes_speed.py --tasks CartPole-v1 --learners 10000 --once \\
        --out docs/lanes_speed_10000.json

(docs/lanes/ was measured with ``--chase-ball-settings``: the defaults before they
were derived per task.)
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

TASKS = {"chase_ball": 1024, "CartPole-v1": 1024, "MountainCar-v0": 1024,
         "Acrobot-v1": 256}


def one(task: str, learners: int, stepping: str, lanes: int | None, once: bool, save: str,
        chase_ball: bool = False, protocol: dict | None = None):
    """Runs in a child process: prints one JSON line."""
    import jax

    import fqjax
    env = fqjax.make_env(task)
    if chase_ball:
        from chase_ball_settings import settings
        config, params = settings(env, **(protocol or {}))
    else:
        config = fqjax.default_config(env, selection="optimistic", **(protocol or {}))
        params = fqjax.default_params(config, env)
    kw = dict(stepping="lanes", lanes=lanes) if stepping == "lanes" else {}
    t0 = time.perf_counter()
    r = fqjax.train(0, config, params, learners, env, **kw)
    first = time.perf_counter() - t0
    second = None
    if not once:
        t0 = time.perf_counter()
        r = fqjax.train(0, config, params, learners, env, **kw)
        second = time.perf_counter() - t0
    np.savez(save, steps=r.steps, payoff=r.payoff, best=r.best_fcs)
    print(json.dumps(dict(task=task, learners=learners, stepping=stepping, lanes=lanes,
                          small_loop_kernels=fqjax.machine_facts()["small_loop_kernels"],
                          first_s=first, compiled_s=second, steps=int(r.steps.sum()),
                          slowest_learner_steps=int(r.steps.sum(1).max()),
                          devices=len(jax.devices()))))


def _child(**kwargs):
    """``one(**kwargs)`` in a fresh process; its JSON line."""
    cmd = [sys.executable, __file__, "--child", json.dumps(kwargs)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


#: --tiny: the smallest run of the same code (tests/test_sweeps.py): one round of
#: lockstep and one lane count, one call per process.
TINY = dict(tasks=["chase_ball"], learners=4, lanes=[2], rounds=1, once=True, blocks=1,
            trials_per_block=2)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=list(TASKS))
    ap.add_argument("--learners", type=int, default=None,
                    help="learners per task (default: 1024; Acrobot-v1 256)")
    ap.add_argument("--lanes", type=int, nargs="*", default=[64, 128])
    ap.add_argument("--rounds", type=int, default=2, help="alternating rounds")
    ap.add_argument("--once", action="store_true", help="one call per process (no "
                    "compiled-rate second call)")
    ap.add_argument("--blocks", type=int, default=None, help="blocks (default: the paper's 30)")
    ap.add_argument("--trials-per-block", type=int, default=None, help="(default 10)")
    ap.add_argument("--chase-ball-settings", action="store_true",
                    help="3 sets per input and chase-ball's numbers (sweeps/chase_ball_settings.py):"
                         " the defaults docs/lanes/ was measured with")
    ap.add_argument("--out", required=True, help="the JSON file to write")
    ap.add_argument("--keep", default=None, help="keep each run's steps, payoffs and best "
                    "FCSs here (npz), to compare with another run's")
    ap.add_argument("--tiny", action="store_true",
                    help="the test's run (tests/test_sweeps.py): chase-ball, 4 learners, 1 "
                         "block of 2 trials, lockstep and 2 lanes once each; writes only --out")
    a = ap.parse_args(argv)
    if a.tiny:
        ap.set_defaults(**TINY)
        a = ap.parse_args(argv)
    return a


def measure(a, tmp, task, rnd, stepping, lanes):
    """One child's row, with the learners whose decisions differ from lockstep's."""
    n = a.learners or TASKS.get(task, 1024)
    protocol = {k: v for k, v in (("blocks", a.blocks),
                                  ("trials_per_block", a.trials_per_block)) if v is not None}
    save = f"{tmp}/{task}_{stepping}_{lanes}.npz"
    row = _child(task=task, learners=n, stepping=stepping, lanes=lanes, once=a.once,
                 save=save, chase_ball=a.chase_ball_settings, protocol=protocol)
    ref = np.load(f"{tmp}/{task}_lockstep_None.npz")
    got = np.load(save)
    row["learners_differing"] = int(((ref["steps"] != got["steps"]).any(1)
                                     | (ref["payoff"] != got["payoff"]).any(1)
                                     | (ref["best"] != got["best"]).any(1)).sum())
    row["round"] = rnd
    t = row["compiled_s"] or row["first_s"]
    print(f"{task:15s} n={n:5d} {stepping:8s} lanes={lanes or '-':>4} "
          f"first {row['first_s']:7.1f} s  compiled "
          f"{row['compiled_s'] or float('nan'):7.1f} s  "
          f"{row['steps'] / t / 1e6:6.3f} M live learner-steps/s  "
          f"differing {row['learners_differing']}", flush=True)
    return row


def main(argv=None):
    import fqjax
    a = parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        if a.keep:
            Path(a.keep).mkdir(parents=True, exist_ok=True)
            tmp = a.keep
        for task in a.tasks:
            variants = [("lockstep", None)] + [("lanes", k) for k in a.lanes]
            for rnd in range(a.rounds):
                for stepping, lanes in variants:
                    rows.append(measure(a, tmp, task, rnd, stepping, lanes))
    fqjax.write_json(a.out, dict(cpu=fqjax.machine_facts()["cpu"],
                                 chase_ball_settings=a.chase_ball_settings,
                                 cores=len(os.sched_getaffinity(0)), rows=rows))


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        one(**json.loads(sys.argv[2]))
    else:
        main()
