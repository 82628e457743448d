"""What checkpoints cost: a block's time against the time of saving the run after it.

For each task and stepping, one process trains ``--learners`` learners three times
(the first call compiles; it is not counted): without a checkpoint, with a checkpoint
after every block, and with the default interval. It times every block (between two
callbacks) and every checkpoint (gathering the state from the devices and writing
the file), checks that the three runs' results are bit-identical, and prints a table.
The tasks run in separate processes, one after the other::

    python sweeps/checkpoint_cost.py --out docs/checkpoint_cost.json
"""
from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TASKS = {"chase_ball": {}, "CartPole-v1": {"blocks": 3}}


def _digest(r) -> str:
    import jax
    import numpy as np
    h = hashlib.sha256()
    for x in (r.payoff, r.success, r.steps, r.best_fcs, r.best_payoff, *jax.tree.leaves(r.state)):
        h.update(np.ascontiguousarray(x).tobytes())
    return h.hexdigest()[:16]


def one(task: str, learners: int, stepping: str, protocol: dict):
    """In a child process: one JSON line."""
    import fqjax
    from fqjax.population import train as train_module
    from fqjax.population.queue import QueueRun
    env = fqjax.make_env(task)
    selection = "paper" if task == "chase_ball" else "optimistic"
    config = fqjax.default_config(env, selection=selection, **protocol)
    params = fqjax.default_params(config, env)
    saves = []

    def timed(fn):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            out = fn(*a, **k)
            saves.append(time.perf_counter() - t0)
            return out
        return wrapper
    train_module._save_lockstep = timed(train_module._save_lockstep)
    real_loop = QueueRun._loop_arrays
    loop_s = []

    def loop_arrays(self, *a):
        t0 = time.perf_counter()
        out = real_loop(self, *a)
        loop_s.append(time.perf_counter() - t0)
        return out
    QueueRun._loop_arrays = loop_arrays

    def run(every):
        stamps = [time.perf_counter()]
        kw = {} if every == "off" else {"checkpoint": tempfile.mkdtemp(prefix="fqjax-ck-"),
                                       **({} if every == "default" else
                                          {"checkpoint_every": every})}
        saves.clear(), loop_s.clear()
        ckpt = kw.get("checkpoint")
        if ckpt is not None:
            kw["checkpoint"] = fqjax.Checkpoint(ckpt, **({} if every == "default" else
                                                          {"every": every}))
        t0 = time.perf_counter()
        r = fqjax.train(0, config, params, learners, env, stepping=stepping,
                        callback=lambda b, o: stamps.append(time.perf_counter()), **kw)
        wall = time.perf_counter() - t0
        blocks = [b - a for a, b in zip(stamps, stamps[1:])]
        c = kw.get("checkpoint")
        cost = (sum(saves) if stepping == "lockstep" else
                (c.write_s + sum(loop_s)) if c is not None else 0.0)
        size = Path(c.path).stat().st_size if c is not None else 0
        return dict(every=every, wall_s=wall, block_s=sorted(blocks)[len(blocks) // 2],
                    blocks=len(blocks), checkpoints=0 if c is None else c.writes,
                    checkpoint_s=cost, per_checkpoint_s=cost / max(1, 0 if c is None else
                                                                    c.writes),
                    bytes=size, digest=_digest(r))

    fqjax.train(0, config, params, learners, env, stepping=stepping)     # compiles
    rows = [run("off"), run(1), run("default")]
    print(json.dumps(dict(task=task, learners=learners, stepping=stepping,
                          machine=fqjax.machine_facts(), rows=rows)))


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=list(TASKS))
    ap.add_argument("--steppings", nargs="+", default=["lockstep", "lanes"])
    ap.add_argument("--learners", type=int, default=10_000)
    ap.add_argument("--out", default=None, help="JSON output")
    ap.add_argument("--tiny", action="store_true", help="a seconds-long run of the same code")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    return ap.parse_args(argv)


def main(argv=None):
    args = parse_args(argv)
    if args.child:
        one(**json.loads(args.child))
        return
    if args.tiny:
        args.tasks, args.learners = ["chase_ball"], 16
    results = []
    for task in args.tasks:
        protocol = dict(TASKS.get(task, {}))
        if args.tiny:
            protocol = {"blocks": 2, "trials_per_block": 2}
        for stepping in args.steppings:
            cmd = [sys.executable, __file__, "--child", json.dumps(dict(
                task=task, learners=args.learners, stepping=stepping, protocol=protocol))]
            line = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
            got = json.loads(line.strip().splitlines()[-1])
            results.append(got)
            same = len({r["digest"] for r in got["rows"]}) == 1
            print(f"{task} {stepping}, {args.learners} learners (results bit-identical: "
                  f"{same}):", flush=True)
            base = got["rows"][0]
            for r in got["rows"]:
                share = r["checkpoint_s"] / max(r["wall_s"] - r["checkpoint_s"], 1e-9)
                print(f"  checkpoint every {str(r['every']):>7}: {r['checkpoints']:3d} saves, "
                      f"{r['per_checkpoint_s']:.3f} s each ({r['bytes'] / 1e6:.1f} MB), "
                      f"{100 * share:.2f}% of the training; block {r['block_s']:.2f} s; "
                      f"wall {r['wall_s']:.1f} s ({r['wall_s'] - base['wall_s']:+.1f} s)",
                      flush=True)
            if not same:
                raise SystemExit("checkpointed results differ from the run without")
    if args.out:
        import fqjax
        fqjax.write_json(args.out, results)


if __name__ == "__main__":
    main()
