"""One block of fresh learners on lanes: wall time, ticks and live fraction per lane count.

A `QueueRun` of the task's optimistic defaults, one block (10 trials), run three times
in the process; the first run includes compiling, the third is kept.
Prints one line per lane count: wall seconds (first and compiled), ticks per device,
microseconds per tick, live fraction (learner-steps over ticks x lanes) and M live
learner-steps/s. For old-against-new comparisons run it from each tree in turn
(``cd OLD && PYTHONPATH=OLD python sweeps/lanes_block.py ...``: with ``python -m`` or
``-c`` the current directory's fqjax comes first):

    python sweeps/lanes_block.py --task CartPole-v1 --learners 1024 --lanes 16 32 64
"""
from __future__ import annotations

import argparse
import time

import jax
import numpy as np

import fqjax
from fqjax.app.bench import broadcast_params
from fqjax.population.queue import QueueRun


def measure(task: str, learners: int, lanes: int, devices):
    env = fqjax.make_env(task)
    config = fqjax.default_config(env, selection="optimistic").replace(blocks=1)
    params = broadcast_params(fqjax.default_params(config, env), learners, env)
    ids = np.arange(learners, dtype=np.int32)
    times = []
    for _ in range(3):
        run = QueueRun(jax.random.PRNGKey(0), config, params, ids, env, devices,
                       lanes_per_device=lanes)
        start = time.perf_counter()
        record = jax.block_until_ready(run.run())
        times.append(time.perf_counter() - start)
    out, _ = run.results(record)
    live = int(np.asarray(out.steps).sum())
    ticks = int(np.sum(jax.device_get(record.ticks))) / len(devices)
    sec = times[-1]
    return {"task": task, "learners": learners, "lanes": run.lanes, "first_s": times[0],
            "s": sec, "best_s": min(times[1:]), "trials": int(np.count_nonzero(out.steps)),
            "ticks_per_device": ticks, "us_per_tick": sec / ticks * 1e6,
            "live_fraction": live / (ticks * len(devices) * run.lanes),
            "live_steps_per_s": live / sec}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="CartPole-v1")
    ap.add_argument("--learners", type=int, default=1024)
    ap.add_argument("--lanes", type=int, nargs="+", default=[16, 32, 64, 128])
    args = ap.parse_args()
    devices = jax.local_devices()
    print(f"{fqjax.__file__}, {len(devices)} devices")
    for lanes in args.lanes:
        r = measure(args.task, args.learners, lanes, devices)
        print(f"{r['task']} {r['learners']} learners, {r['lanes']} lanes: "
              f"first {r['first_s']:.2f} s, compiled {r['s']:.3f} s, "
              f"{r['ticks_per_device']:.0f} ticks/device, "
              f"{r['us_per_tick']:.1f} us/tick, live fraction {r['live_fraction']:.3f}, "
              f"{r['live_steps_per_s'] / 1e6:.3f} M live learner-steps/s", flush=True)


if __name__ == "__main__":
    main()
