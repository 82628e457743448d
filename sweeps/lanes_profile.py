"""Where a device's time goes on lanes: a tick, a tick without learning, a trial's end and
start, and the device loop's time beyond its ticks.

On one device, for the task's optimistic defaults (fresh learners, one block):

- *tick*: every lane steps once, all lanes live (their trials held open), in a loop
  of ``--reps`` ticks compiled as the device loop is (small loops on);
- *tick, no learning*: the same with the SARSA(lambda) and accuracy updates
  (Eqs. 5-10, 12) and the Q values they read (Eq. 3) left out, so the rest is the
  fuzzy vote, the env and the bookkeeping;
- *advance*: an eighth of the lanes end their trial and begin the next
  (``lanes._advance``), in isolation;
- *device loop*: a whole block of ``--learners`` learners through
  ``population.queue.QueueRun`` (``lanes_block.measure``): its microseconds per tick, and what is left after
  ``ticks x tick`` per trial run (trials' ends and starts, flushes, loop control).

The tick and the advance are the best of 5 compiled runs, the device loop the
better of the 2 runs after its first (which compiles); microseconds. The partition
centres enter every program as arguments, as in the device loop (as constants XLA
rewrites their divisions). Name the CPU beside the figures, and compare only within
one run of this script (or alternating processes):

    python sweeps/lanes_profile.py --task CartPole-v1 --lanes 16 64
"""
from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import fqjax
import fqjax.learner.trial as trial_module
from fqjax.app.bench import broadcast_params
from fqjax.population import lanes as L
from fqjax.population.layout import to_last
from fqjax.population.queue import QueueRun
from fqjax.xla_options import compiler_options, small_loops_active
from lanes_block import measure  # a script in sweeps/


def _best(fn, *args, runs: int = 5):
    fn = jax.jit(fn, compiler_options=compiler_options())
    out = jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(runs):
        start = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - start)
    return best, out


def _live(lanes):
    """The lanes with their trials held open (done cleared, step 0)."""
    carry = lanes.carry
    return lanes._replace(carry=carry._replace(done=jnp.zeros_like(carry.done),
                                               steps=jnp.zeros_like(carry.steps)))


def profile(task: str, num_lanes: int, learners: int, reps: int, device):
    env = fqjax.make_env(task)
    config = fqjax.default_config(env, selection="optimistic").replace(blocks=1)
    params = broadcast_params(fqjax.default_params(config, env), learners, env)
    ids = np.arange(learners, dtype=np.int32)
    run = QueueRun(jax.random.PRNGKey(0), config, params, ids, env, [device],
                   lanes_per_device=num_lanes)
    chunk = run.chunk
    state = chunk.state.replace(winners=chunk.state.winners.astype(jnp.int32))
    queue = (chunk.keys.T, to_last(chunk.params), state, 0)
    lanes = jax.jit(lambda: L.empty_lanes(run.lanes, queue, config.num_trials, config, env))()
    lanes = lanes._replace(slot=jnp.arange(run.lanes, dtype=jnp.int32))
    width = max(1, run.lanes // 8)
    centers = L.centers_argument(config)
    given = lambda c: L._CentersGiven(config, c)  # noqa: E731
    few = max(1, reps // 10)

    def make_ticks():      # a new function each time: jit caches traces per function
        def ticks(ln, c):
            return jax.lax.fori_loop(0, reps, lambda i, x: L._tick(_live(x), given(c), env), ln)
        return ticks

    def advances(ln, c):
        todo = jnp.ones((run.lanes,), bool)

        def body(i, x):
            x = x._replace(t=jnp.zeros_like(x.t), pending=jnp.zeros_like(x.pending),
                           carry=x.carry._replace(done=jnp.ones_like(x.carry.done)))
            return L._advance(x, todo, 0, width, given(c), env)
        return jax.lax.fori_loop(0, few, body, ln)

    tick, _ = _best(make_ticks(), lanes, centers)
    learn = trial_module.learn
    trial_module.learn = lambda tables, *args, **kwargs: tables
    try:
        tick_bare, _ = _best(make_ticks(), lanes, centers)
    finally:
        trial_module.learn = learn
    advance, _ = _best(advances, lanes, centers)
    tick, tick_bare, advance = tick / reps * 1e6, tick_bare / reps * 1e6, advance / few * 1e6

    r = measure(task, learners, num_lanes, [device])   # the block, as lanes_block.py runs it
    loop, n_ticks, trials = r["best_s"] * 1e6, r["ticks_per_device"], r["trials"]
    print(f"{task} lanes={run.lanes} rules={config.num_rules}: tick {tick:.1f} us, "
          f"tick without learning {tick_bare:.1f} us, advance of {width} lanes "
          f"{advance:.1f} us; device loop {learners} learners: {loop / n_ticks:.1f} us/tick "
          f"({n_ticks:.0f} ticks, {trials} trials, live {r['live_fraction']:.3f}), "
          f"beyond ticks x tick: {(loop - n_ticks * tick) / trials:.1f} us per trial",
          flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="CartPole-v1")
    ap.add_argument("--lanes", type=int, nargs="+", default=[16, 64])
    ap.add_argument("--learners", type=int, default=512)
    ap.add_argument("--reps", type=int, default=4000, help="ticks per timed loop")
    args = ap.parse_args(argv)
    print(f"fqjax {fqjax.__version__}, jax {jax.__version__}, one device "
          f"(small loops as one kernel: {'on' if small_loops_active() else 'off'})", flush=True)
    for n in args.lanes:
        profile(args.task, n, args.learners, args.reps, jax.local_devices()[0])


if __name__ == "__main__":
    main()
