"""What checkpoints cost: a block's time against the time of saving the run after it.

For each task and stepping, one process trains ``--learners`` learners three times
(the first call compiles; it is not counted): without a checkpoint, with a checkpoint
after every block, and with the default interval. It times every block (between two
callbacks) and every checkpoint (gathering the state from the devices and writing
the file), checks that the three runs' results are bit-identical, and prints a table.
The tasks run in separate processes, one after the other::

    python sweeps/checkpoint_cost.py --out docs/checkpoint_cost.json
    python sweeps/checkpoint_cost.py --writers --tasks --out docs/checkpoint_writers.json

(``--writers``: fqjax's writer against orbax-checkpoint's on the same arrays.)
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
    env = fqjax.make_env(task)
    selection = "paper" if task == "chase_ball" else "optimistic"
    config = fqjax.default_config(env, selection=selection, **protocol)
    params = fqjax.default_params(config, env)

    def run(every):
        """One training run; ``every``: "off", a block count, or "default"."""
        stamps = [time.perf_counter()]
        ckpt = None
        if every != "off":
            folder = tempfile.mkdtemp(prefix="fqjax-ck-")
            ckpt = fqjax.Checkpoint(folder) if every == "default" else \
                fqjax.Checkpoint(folder, every=every)
        t0 = time.perf_counter()
        r = fqjax.train(0, config, params, learners, env, stepping=stepping, checkpoint=ckpt,
                        callback=lambda b, o: stamps.append(time.perf_counter()))
        wall = time.perf_counter() - t0
        blocks = [b - a for a, b in zip(stamps, stamps[1:])]
        saves = 0 if ckpt is None else ckpt.writes
        cost = 0.0 if ckpt is None else ckpt.write_s          # gathering + writing
        return dict(every=every, wall_s=wall, block_s=sorted(blocks)[len(blocks) // 2],
                    blocks=len(blocks), checkpoints=saves, checkpoint_s=cost,
                    per_checkpoint_s=cost / max(1, saves),
                    bytes=0 if ckpt is None else Path(ckpt.path).stat().st_size,
                    digest=_digest(r))

    fqjax.train(0, config, params, learners, env, stepping=stepping)     # compiles
    rows = [run("off"), run(1), run("default")]
    print(json.dumps(dict(task=task, learners=learners, stepping=stepping,
                          machine=fqjax.machine_facts(), rows=rows)))


def writers(learners: int, trials: int = 300, rules: int = 27, commands: int = 6,
            repeats: int = 5):
    """A chase-ball-sized checkpoint (every trial's payoff, success and steps, and the
    learner state) written by ``fqjax.Checkpoint.save`` (``np.savez`` through the
    project's atomic temporary-file-and-rename) and by orbax-checkpoint (a brax dependency, so already
    installed); their median times over ``repeats`` saves."""
    import os

    import numpy as np
    import orbax.checkpoint as ocp

    import fqjax
    rng = np.random.default_rng(0)
    n, m, k = learners, rules, commands
    arrays = {"payoff": rng.random((n, trials), np.float32),
              "success": rng.random((n, trials)) < 0.1,
              "steps": rng.integers(0, 200, (n, trials), dtype=np.int32),
              **{f"state.{f}": rng.random((n, m, k), np.float32) for f in ("q", "dq", "fitness")},
              "state.winners": rng.integers(0, k, (n, m), dtype=np.uint8),
              "state.fired": rng.random((n, m), np.float32)}
    folder = tempfile.mkdtemp(prefix="fqjax-writers-")

    checkpoint = fqjax.Checkpoint(folder)

    def ours(i):
        checkpoint.save(1, arrays)
    saver = ocp.StandardCheckpointer()

    def orbax(i):
        saver.save(os.path.join(folder, f"orbax{i}"), arrays)
        saver.wait_until_finished()
    out = {"megabytes": sum(a.nbytes for a in arrays.values()) / 1e6}
    for name, fn in (("npz", ours), ("orbax", orbax)):
        times = []
        for i in range(repeats):
            t0 = time.perf_counter()
            fn(i)
            times.append(time.perf_counter() - t0)
        out[f"{name}_s"] = sorted(times)[len(times) // 2]
    return out


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=list(TASKS))
    ap.add_argument("--steppings", nargs="+", default=["lockstep", "lanes"])
    ap.add_argument("--learners", type=int, default=10_000)
    ap.add_argument("--out", default=None, help="JSON output")
    ap.add_argument("--writers", action="store_true",
                    help="also time fqjax's .npz writer against orbax-checkpoint's")
    ap.add_argument("--tiny", action="store_true", help="a seconds-long run of the same code")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    return ap.parse_args(argv)


def main(argv=None):
    args = parse_args(argv)
    if args.child:
        one(**json.loads(args.child))
        return
    if args.tiny:
        args.tasks, args.learners, args.writers = ["chase_ball"], 16, True
    results = []
    if args.writers:
        w = writers(args.learners)
        results.append({"writers": w, "learners": args.learners})
        print(f"a {w['megabytes']:.1f} MB checkpoint ({args.learners} chase-ball learners, 300 "
              f"trials): np.savez + atomic rename {w['npz_s']:.3f} s, orbax-checkpoint "
              f"{w['orbax_s']:.3f} s (medians of 5)", flush=True)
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
