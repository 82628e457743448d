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
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

TASKS = {"chase_ball": 1024, "CartPole-v1": 1024, "MountainCar-v0": 1024,
         "Acrobot-v1": 256}


def one(task: str, learners: int, stepping: str, lanes: int | None, once: bool, save: str,
        chase_ball: bool = False):
    """Runs in a child process: prints one JSON line."""
    import jax

    import fqjax
    env = fqjax.make_env(task)
    if chase_ball:
        from chase_ball_settings import settings
        config, params = settings(env)
    else:
        config = fqjax.default_config(env, selection="optimistic")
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
    steps = int(r.steps.sum())
    from fqjax import xla_options
    print(json.dumps(dict(task=task, learners=learners, stepping=stepping, lanes=lanes,
                          small_loops=xla_options.SMALL_LOOPS,
                          first_s=first, compiled_s=second, steps=steps,
                          slowest_learner_steps=int(r.steps.sum(1).max()),
                          devices=len(jax.devices()))))


def _child(task, learners, stepping, lanes, once, save, chase_ball=False):
    cmd = [sys.executable, __file__, "--child", task, str(learners), stepping,
           str(lanes or 0), str(int(once)), save, str(int(chase_ball))]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=list(TASKS))
    ap.add_argument("--learners", type=int, default=None,
                    help="learners per task (default: 1024; Acrobot-v1 256)")
    ap.add_argument("--lanes", type=int, nargs="*", default=[64, 128])
    ap.add_argument("--rounds", type=int, default=2, help="alternating rounds")
    ap.add_argument("--once", action="store_true", help="one call per process (no "
                    "compiled-rate second call)")
    ap.add_argument("--chase-ball-settings", action="store_true",
                    help="3 sets per input and chase-ball's numbers (sweeps/chase_ball_settings.py):"
                         " the defaults docs/lanes/ was measured with")
    ap.add_argument("--out", required=True)
    ap.add_argument("--keep", default=None, help="keep each run's steps, payoffs and best "
                    "FCSs here (npz), to compare with another run's")
    a = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        if a.keep:
            Path(a.keep).mkdir(parents=True, exist_ok=True)
            tmp = a.keep
        for task in a.tasks:
            n = a.learners or TASKS.get(task, 1024)
            variants = [("lockstep", None)] + [("lanes", k) for k in a.lanes]
            for rnd in range(a.rounds):
                for stepping, lanes in variants:
                    save = f"{tmp}/{task}_{stepping}_{lanes}.npz"
                    row = _child(task, n, stepping, lanes, a.once, save, a.chase_ball_settings)
                    ref = np.load(f"{tmp}/{task}_lockstep_None.npz")
                    got = np.load(save)
                    row["learners_differing"] = int(((ref["steps"] != got["steps"]).any(1)
                                                     | (ref["payoff"] != got["payoff"]).any(1)
                                                     | (ref["best"] != got["best"]).any(1)).sum())
                    row["round"] = rnd
                    rows.append(row)
                    t = row["compiled_s"] or row["first_s"]
                    print(f"{task:15s} n={n:5d} {stepping:8s} lanes={lanes or '-':>4} "
                          f"first {row['first_s']:7.1f} s  compiled "
                          f"{row['compiled_s'] or float('nan'):7.1f} s  "
                          f"{row['steps'] / t / 1e6:6.3f} M live learner-steps/s  "
                          f"differing {row['learners_differing']}", flush=True)
    Path(a.out).write_text(json.dumps(dict(cpu=_cpu(), chase_ball_settings=a.chase_ball_settings, cores=len(__import__("os")
                                                                  .sched_getaffinity(0)),
                                           rows=rows), indent=1))


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        task, n, stepping, lanes, once, save, chase = sys.argv[2:9]
        one(task, int(n), stepping, int(lanes) or None, bool(int(once)), save, bool(int(chase)))
    else:
        main()
