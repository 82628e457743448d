"""``fqjax bench``: throughput, compile time and memory of the population trainer.

Units: a *learner-step* is one environment step plus one full learning update
of one learner. Program memory (XLA's ``memory_analysis``) is one device's, per
learner of that device. *Live* steps are steps a learner really took; *padded* steps
include the steps of learners already done with their trial, which run in
lockstep (``where``-frozen) until the slowest learner's trial ends. The timed
unit is one block of the paper protocol (10 trials) from fresh learners, the
program the trainer calls 30 times (the ``--env`` rows: in lockstep and on lanes,
the first block of fresh learners and the last of trained ones); timings are wall clock, median of
``repeats`` runs after a warm-up, with ``block_until_ready`` on the whole output.
"""
from __future__ import annotations

import os
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

# The budget rule's grid, not fqjax.default_config's resolution pilot: a benchmark times
# the trainer on a fixed program, not a choice of grid (docs/defaults_study, the pilot).
from fqjax.defaults import default_params, derived_config
from fqjax.env.registry import make_env
from fqjax.files import write_json
from fqjax.population.chunks import prepare
from fqjax.population.devices import machine_facts
from fqjax.population.evaluate import first_copies, pick_by_retest
from fqjax.population.layout import CHUNK_PER_DEVICE
from fqjax.population.params import broadcast_params
from fqjax.population.train import train
from fqjax.testing import reference


def _median_time(fn, repeats):
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def trainer_row(n, config, params, env, repeats, devices=None, start=None):
    """One block for ``n`` learners in lockstep: compile time, throughput and memory.
    ``start``: (learner-first state, block) to time that block of trained learners
    (default: the first block, fresh learners)."""
    params_b = broadcast_params(params, n, env)
    ids = np.arange(n, dtype=np.int32)
    state0, block = (None, 0) if start is None else start
    fresh = lambda: prepare(jax.random.PRNGKey(0), config, params_b, ids, env, devices,  # noqa
                            state0=state0)
    chunk = fresh()
    keys, state, run_params = chunk.keys, chunk.state, chunk.params
    t0 = time.perf_counter()
    compiled = chunk.programs[1].lower(keys, state, jnp.int32(block), run_params).compile()
    compile_s = time.perf_counter() - t0

    out_box = {}

    def run():
        s = fresh().state
        jax.block_until_ready(s)
        t = time.perf_counter()
        out = compiled(keys, s, jnp.int32(block), run_params)
        jax.block_until_ready(out)
        out_box["t"] = time.perf_counter() - t
        out_box["out"] = out

    times = []
    run()  # warm-up
    for _ in range(repeats):
        run()
        times.append(out_box["t"])
    sec = statistics.median(times)
    live = int(np.asarray(out_box["out"][1].steps)[:n].sum())
    padded = n * config.trials_per_block * env.max_steps
    state_bytes = sum(x.nbytes for x in jax.tree.leaves(state)) / _padded_learners(state)
    mem = compiled.memory_analysis()   # per device: over the learners of one device
    per_device = _padded_learners(state) / len(devices or jax.local_devices())
    temp = getattr(mem, "temp_size_in_bytes", 0) if mem is not None else 0
    args = getattr(mem, "argument_size_in_bytes", 0) if mem is not None else 0
    return {"learners": n, "devices": len(devices or jax.local_devices()),
            "stepping": "lockstep", "block": block,
            "compile_s": round(compile_s, 3), "block_s": round(sec, 4),
            "live_steps_per_s": live / sec, "padded_steps_per_s": padded / sec,
            "live_fraction": live / padded, "state_bytes_per_learner": state_bytes,
            "program_temp_bytes_per_learner": temp / per_device,
            "program_argument_bytes_per_learner": args / per_device}


def lanes_row(n, config, params, env, repeats, devices=None, start=None,
              lanes_per_device=None):
    """One block for ``n`` learners on lanes refilled from a queue
    (``stepping="lanes"``): the time of the whole queue, compile time (the first
    run's excess), the live fraction (live learner-steps over lane-steps run: ticks
    x lanes, a lane waiting between trials or idle at the tail counting as not live)
    and memory (the state; the segment program's temp and arguments, one device's
    over its queued learners).
    ``start`` as :func:`trainer_row`."""
    from fqjax.population.lanes import centers_argument
    from fqjax.population.queue import SEGMENT_TICKS, QueueRun
    devices = tuple(devices or jax.local_devices())
    params_b = broadcast_params(params, n, env)
    ids = np.arange(n, dtype=np.int32)
    state0, block = (None, 0) if start is None else start
    cfg = config.replace(blocks=block + 1)
    first = block * config.trials_per_block

    def make():
        return QueueRun(jax.random.PRNGKey(0), cfg, params_b, ids, env, devices,
                        state0=state0, first_trial=first, lanes_per_device=lanes_per_device)

    def run():
        q = make()
        t = time.perf_counter()
        out, _ = q.results(q.run())
        return time.perf_counter() - t, q, out
    first_s, q, _ = run()
    times = []
    for _ in range(repeats):
        sec, q, out = run()
        times.append(sec)
    sec = statistics.median(times)
    live = int(np.asarray(out.steps).sum())
    c = q.chunk
    centers = centers_argument(cfg)
    lanes, record, nxt = q.start(c.keys, c.params, c.state, centers)
    mem = q.segment.lower(lanes, record, nxt, c.keys, c.params, c.state,
                          np.int32(SEGMENT_TICKS), centers).compile().memory_analysis()
    temp = getattr(mem, "temp_size_in_bytes", 0) if mem is not None else 0
    args = getattr(mem, "argument_size_in_bytes", 0) if mem is not None else 0
    queued = _padded_learners(c.state)
    state_bytes = sum(x.nbytes for x in jax.tree.leaves(c.state)) / queued
    per_device = queued / len(devices)   # memory_analysis is per device
    return {"learners": n, "devices": len(devices), "stepping": "lanes", "block": block,
            "lanes_per_device": q.lanes, "compile_s": round(max(0.0, first_s - sec), 3),
            "block_s": round(sec, 4), "live_steps_per_s": live / sec,
            "lane_steps_per_s": q.lane_steps / sec, "live_fraction": live / q.lane_steps,
            "state_bytes_per_learner": state_bytes,
            "program_temp_bytes_per_learner": temp / per_device,
            "program_argument_bytes_per_learner": args / per_device}


def retest_row(trained, config, params, env, repeats):
    """``best="retest"``'s pick after the protocol's last block, for the learners of
    ``trained`` (a Result of every block but the last): the block run once more to get
    its FCSs, then the re-test timed (median of ``repeats`` after a warm-up). Reports
    the FCSs per learner and the distinct ones (each tested once), the re-test's env
    steps per learner against the block's live steps, and its time."""
    seen = {}
    last = train(None, config.replace(best="payoff"), None, init=trained, env=env,
                 callback=lambda b, out: seen.update(out=out))
    out = seen["out"]
    devices = jax.local_devices()
    chunk = CHUNK_PER_DEVICE * len(devices)
    box = {}

    def run():
        box["pick"] = pick_by_retest(jnp.asarray(last.key), last.learner_ids, out.winners,
                                     last.params, config, env, devices, chunk,
                                     lengths=out.steps)
    sec = _median_time(run, repeats)
    n, f = out.winners.shape[:2]
    distinct = (first_copies(out.winners) == np.arange(f)).sum(1)
    steps = box["pick"][2]
    return {"learners": n, "fcs_per_learner": f, "distinct_per_learner": float(distinct.mean()),
            "retest_steps_per_learner": float(steps.mean()),
            "block_live_steps_per_learner": float(np.asarray(out.steps).sum(1).mean()),
            "retest_s": round(sec, 4), "retest_steps_per_s": float(steps.sum() / sec)}


def _padded_learners(state):
    """Learners in a (learner-last) state, padding included."""
    return jax.tree.leaves(state)[0].shape[-1]


def numpy_reference_row(config, params, trials=4):
    """The plain-NumPy single learner (``fqjax.testing.reference``): learner-steps/s."""
    rng = np.random.default_rng(0)
    learner = reference.Learner(config, reference.params_dict(params))
    steps, t0 = 0, time.perf_counter()
    for t in range(trials):
        r = learner.trial(reference.PAPER_POSES[t % 2], rng.random((3, config.num_rules)),
                          rng.standard_normal(3), rng.standard_normal((100, 5)))
        steps += r["steps"]
    sec = time.perf_counter() - t0
    return {"learners": 1, "live_steps_per_s": steps / sec, "steps": steps, "seconds": sec}


def env_row(n, env, params, repeats):
    """Environment only: n chase-ball robots, random commands, learner axis last."""
    from fqjax_envs import chase_ball as cb

    p = jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x), (n,)), params.env)
    poses = jnp.broadcast_to(jnp.asarray(cb.PAPER_POSES[0], jnp.float32)[:, None], (3, n))

    @jax.jit
    def run(key):
        k1, k2, k3 = jax.random.split(key, 3)
        es, _ = cb.reset_to(poses, p, jax.random.normal(k1, (3, n)))
        cmds = jax.random.randint(k2, (env.max_steps, n), 0, 6)
        noise = jax.random.normal(k3, (env.max_steps, 5, n))

        def body(es, xs):
            es, obs, r, term = cb.step_command(es, xs[0], p, xs[1])
            return es, r
        return jax.lax.scan(body, es, (cmds, noise))[1]

    key = jax.random.PRNGKey(0)
    sec = _median_time(lambda: jax.block_until_ready(run(key)), repeats)
    return {"learners": n, "env_steps_per_s": n * env.max_steps / sec}


def protocol_row(n, config=None, params=None, env=None):
    """``fqjax.train`` end to end: the full paper protocol for ``n`` learners of ``env``
    (default chase-ball; compiled programs warmed up first, so this is run time)."""
    env = make_env("chase_ball") if env is None else env
    config = derived_config(env) if config is None else config
    train(1, config.replace(blocks=1), params, n, env)  # compile (shared with the full run)
    t0 = time.perf_counter()
    r = train(0, config, params, n, env)
    sec = time.perf_counter() - t0
    live = int(r.steps.sum())
    return {"learners": n, "trials": config.num_trials, "wall_s": sec,
            "live_steps_per_s": live / sec,
            "padded_steps_per_s": n * config.num_trials * env.max_steps / sec}


#: What a user's plain ``python -c`` runs (no flags): the protocol row above.
_PLAIN_PYTHON = ("import json, jax; from fqjax.app import bench; "
                 "row = bench.protocol_row({n}); row['devices'] = len(jax.devices()); "
                 "print(json.dumps(row))")


def plain_python_row(n):
    """``fqjax.train`` of the full protocol for ``n`` learners from a fresh plain
    ``python -c`` (no XLA_FLAGS, no JAX_NUM_CPU_DEVICES), compile excluded: what a
    user gets from Python by default."""
    import json
    import subprocess
    import sys
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_NUM_CPU_DEVICES")}
    out = subprocess.run([sys.executable, "-c", _PLAIN_PYTHON.format(n=n)], env=env,
                         capture_output=True, text=True, check=True).stdout.splitlines()
    row = json.loads(out[-1])
    return {"learners": n, "devices": row["devices"], "wall_s": row["wall_s"],
            "live_steps_per_s": row["live_steps_per_s"]}


def train_row(n, config, params, repeats):
    """``fqjax.train`` as a user calls it for ``n`` learners (chunks of
    ``CHUNK_PER_DEVICE`` per device, state set-up and results to the host
    included): one block, median of ``repeats`` after a warm-up."""
    cfg = config.replace(blocks=1)
    box = {}

    def run():
        box["r"] = train(0, cfg, params, n)
    sec = _median_time(run, repeats)
    live = int(box["r"].steps.sum())
    chunk = CHUNK_PER_DEVICE * len(jax.local_devices())
    return {"learners": n, "chunks": -(-n // chunk), "chunk": chunk, "block_s": sec,
            "live_steps_per_s": live / sec}


def env_rows(names, n, repeats, log=print, selection="optimistic", last_block_learners=0):
    """One block at ``n`` learners of each named env (its
    :func:`~fqjax.defaults.derived_config` for ``selection``, its default params), in
    lockstep and on lanes: learner-steps/s, the live fraction and memory. ``last_block_learners``: also the protocol's last
    block, for that many learners trained through the blocks before it (lanes)."""
    rows = []
    for name in names:
        env = make_env(name)
        config = derived_config(env, selection=selection)
        params = default_params(config, env)
        starts = [(n, None)]
        if last_block_learners:
            trained = train(0, config.replace(blocks=config.blocks - 1), params,
                            last_block_learners, env, stepping="lanes")
            starts.append((last_block_learners, (trained.state, config.blocks - 1)))
        for m, start in starts:
            for row_fn in (trainer_row, lanes_row):
                r = row_fn(m, config, params, env, repeats, start=start)
                r.update(env=name, selection=selection, rules=config.num_rules,
                         actions=config.num_actions, max_steps=env.max_steps)
                rows.append(r)
                log(f"{name:>16} {r['rules']:>5} rules x {r['actions']}, T = {env.max_steps}, "
                    f"block {r['block'] + 1:>2}, {m} learners, {r['stepping']:>8}: "
                    f"compile {r['compile_s']:.2f} s, block {r['block_s']:.3f} s, "
                    f"{r['live_steps_per_s'] / 1e6:.3f} M live learner-steps/s, live fraction "
                    f"{r['live_fraction']:.3f}, state {r['state_bytes_per_learner']:.0f} "
                    f"B/learner, program temp {r['program_temp_bytes_per_learner']:.0f} + "
                    f"arguments {r['program_argument_bytes_per_learner']:.0f} B/learner")
        if last_block_learners and config.best == "retest":
            r = retest_row(trained, config, params, env, repeats)
            r.update(env=name, selection=selection, stepping="retest", block=config.blocks - 1)
            rows.append(r)
            log(f"{name:>16} re-test of the last block ({r['learners']} learners): "
                f"{r['distinct_per_learner']:.2f} distinct of {r['fcs_per_learner']} FCSs per "
                f"learner, {r['retest_steps_per_learner']:,.0f} env steps per learner "
                f"({r['retest_steps_per_learner'] / r['block_live_steps_per_learner']:.2f}x "
                f"the block's), {r['retest_s']:.3f} s")
    return rows


def _trainer_rows(sizes, config, params, env, repeats, log):
    log(f"\n{'learners':>9} {'devices':>7} {'compile s':>9} {'block s':>8} "
        f"{'live M/s':>9} {'padded M/s':>10} {'state B/l':>9} {'temp B/l':>9}")
    plan = [(n, None) for n in sizes]
    if len(jax.local_devices()) > 1 and 4096 in sizes:
        plan.append((4096, jax.local_devices()[:1]))
    rows = []
    for n, devs in plan:
        r = trainer_row(n, config, params, env, repeats, devs)
        rows.append(r)
        log(f"{r['learners']:>9} {r['devices']:>7} {r['compile_s']:>9.2f} {r['block_s']:>8.3f} "
            f"{r['live_steps_per_s'] / 1e6:>9.3f} {r['padded_steps_per_s'] / 1e6:>10.3f} "
            f"{r['state_bytes_per_learner']:>9.0f} {r['program_temp_bytes_per_learner']:>9.0f}")
    return rows


def _train_rows(sizes, config, params, repeats, log):
    log("\nfqjax.train as called (one block, chunked; set-up and copies to the host included):")
    users = []
    for n in [n for n in sizes if n >= 1024]:
        u = train_row(n, config, params, repeats)
        users.append(u)
        log(f"{u['learners']:>9} learners  {u['chunks']:>3} chunk(s) of {u['chunk']}  "
            f"{u['block_s']:.3f} s  {u['live_steps_per_s'] / 1e6:.3f} M live learner-steps/s")
    return users


def _trials_growth(sizes, trial_counts, config, params, env, repeats, log):
    growth = []
    n_t = min(1024, max(sizes))
    for tpb in trial_counts:
        r = trainer_row(n_t, config.replace(trials_per_block=tpb), params, env, max(1, repeats // 2))
        growth.append({"trials": tpb, "learners": n_t, "block_s": r["block_s"],
                       "seconds_per_trial": r["block_s"] / tpb,
                       "program_temp_bytes_per_learner": r["program_temp_bytes_per_learner"]})
    log(f"\nwall time vs trials ({n_t} learners): " + ", ".join(
        f"{g['trials']} trials {g['block_s']:.2f} s" for g in growth))
    return growth


def _python_vs_cli(sizes, config, params, log):
    n_py = 4096 if 4096 in sizes else max(sizes)
    here = protocol_row(n_py, config, params)
    py = plain_python_row(n_py)
    log(f"\nfull protocol, {n_py} learners, compile excluded: in this fqjax process "
        f"{here['live_steps_per_s'] / 1e6:.2f} M live learner-steps/s; from a plain `python -c` "
        f"(no flags, {py['devices']} device(s)) {py['live_steps_per_s'] / 1e6:.2f} M/s "
        f"({100 * py['live_steps_per_s'] / here['live_steps_per_s']:.0f}%)")
    return {"here": here, "plain_python": py}


def run_bench(sizes, repeats=5, trial_counts=(5, 10, 20), out=None, log=print,
              protocol_learners=10000, envs=(), selection="optimistic",
              last_block_learners=1024):
    """Every row of ``fqjax bench`` (chase-ball, then ``envs``); writes JSON to ``out``."""
    env = make_env("chase_ball")
    config = derived_config(env)
    params = default_params(config, env)
    facts = machine_facts()
    log(f"fqjax bench on {facts['cpu']} ({facts['cores']} cores), {facts['devices']} "
        f"{facts['platform']} device(s), jax {facts['jax']}, small loops as one kernel: "
        f"{'on' if facts['small_loop_kernels'] else 'off'} (fqjax.xla_options)")
    rows = _trainer_rows(sizes, config, params, env, repeats, log)
    users = _train_rows(sizes, config, params, repeats, log)
    ref = numpy_reference_row(config, params)
    log(f"\nNumPy single-learner reference: {ref['live_steps_per_s']:,.0f} learner-steps/s")
    best = max(rows, key=lambda r: r["live_steps_per_s"])
    log(f"best trainer row / NumPy reference: {best['live_steps_per_s'] / ref['live_steps_per_s']:,.0f}x "
        f"(live steps, {best['learners']} learners)")
    n_env = min(4096, max(sizes))
    env_r = env_row(n_env, env, params, repeats)
    log(f"environment only ({n_env} robots, random commands): "
        f"{env_r['env_steps_per_s'] / 1e6:.2f} M env-steps/s")
    growth = _trials_growth(sizes, trial_counts, config, params, env, repeats, log)
    python_vs_cli = _python_vs_cli(sizes, config, params, log)
    proto = None
    if protocol_learners:
        proto = protocol_row(protocol_learners, config, params)
        log(f"full paper protocol ({proto['trials']} trials), {protocol_learners} learners, "
            f"fqjax.train end to end: {proto['wall_s']:.1f} s "
            f"({proto['live_steps_per_s'] / 1e6:.2f} M live learner-steps/s)")
    per_env = []
    if envs:
        n_e = 4096 if 4096 in sizes else max(sizes)
        log(f"\nper environment ({selection} at each env's defaults; one block of "
            f"{config.trials_per_block} trials: the first, {n_e} fresh learners, and the "
            f"last, {last_block_learners} learners trained through the others):")
        per_env = env_rows(["chase_ball", *[e for e in envs if e != "chase_ball"]], n_e,
                           repeats, log, selection=selection,
                           last_block_learners=last_block_learners)
    result = {"machine": facts, "trainer": rows, "train": users, "numpy_reference": ref,
              "env_only": env_r, "trials_growth": growth, "protocol": proto, "envs": per_env,
              "python_vs_cli": python_vs_cli, "units": __doc__}
    if out:
        write_json(out, result)
        log(f"\nwrote {out}")
    return result
