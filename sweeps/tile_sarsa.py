"""The classical peer (issue 23): linear Sarsa(lambda) over tile coding, Sutton &
Barto's settings, in JAX and vmapped over seeds, on a gymnax task through the same
env protocol, the same trial budget and the same kind of greedy test as the fuzzy
learner.

Settings (Sutton & Barto, 2nd ed., section 10.1 and 12.7): 8 tilings of an 8 x 8 grid
(a 9 x 9 grid per tiling, so that every offset tiling covers the range) over each
pair of inputs (one pair on MountainCar), offset by (1, 3) / 8 of a tile per tiling
(the book's asymmetric displacement); one weight vector per command; weights 0 (which
is optimistic under -1 rewards), greedy with random tie-breaking, no other
exploration; alpha = 0.5 / (active tiles), lambda = 0.9, gamma = 1, replacing traces;
a terminal step bootstraps nothing, the time limit (a truncation) does. The inputs'
ranges are fqjax.default_config's (the declared bounds; an unbounded input's 2.5-97.5%
quantiles of random play). After the N trials the greedy policy is tested from 10
random starts (gymnax's reset; the same kind of run as the fuzzy learner's test, not
the same keys); a seed passes when all 10 succeed.

    python sweeps/tile_sarsa.py --task MountainCar-v0 --seeds 256 --out docs/tile_sarsa/MountainCar-v0.json \\
        --compare runs/defaults/MountainCar-v0/result.npz

``--test-every K`` also tests the greedy policy after every K trials (the same 10
test runs at each stop; the last stop is the test above, bit for bit), the JSON's
``curve``: success from all 10 starts against env steps per seed.

``--lam 0 --alpha A --max-steps 5000 --trials 500`` is the book's Fig. 10.2 setting
(one-step semi-gradient Sarsa, alpha = A / 8, no time limit to speak of; docs/gymnax.md
compares it with a public reproduction of the figure).

``--compare RESULT`` (a saved ``fqjax train`` run of the same task) adds the fuzzy
learner's figures to the JSON and draws both steps-per-episode curves (the form of
the book's Fig. 10.2) next to OUT as a PNG.
"""
from __future__ import annotations

import argparse
import itertools
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import fqjax

TILINGS, GRID = 8, 8
ALPHA, LAMBDA, GAMMA = 0.5, 0.9, 1.0


def tile_coder(ranges):
    """(features per command, f(obs) -> i32[active] indices): 8 tilings of a
    9 x 9 grid over each pair of inputs."""
    d = len(ranges)
    pairs = list(itertools.combinations(range(d), 2)) if d > 1 else [(0, 0)]
    lo = jnp.asarray([r[0] for r in ranges], jnp.float32)
    width = jnp.asarray([(r[1] - r[0]) / GRID for r in ranges], jnp.float32)
    side = GRID + 1
    per_tiling = side * side
    offsets = jnp.arange(TILINGS, dtype=jnp.float32)[:, None] * jnp.asarray([1.0, 3.0]) / TILINGS

    def active(obs):
        z = (obs - lo) / width                                   # in tile widths
        idx = []
        for p, (i, j) in enumerate(pairs):
            u = jnp.stack([z[i], z[j]])[None, :] + offsets       # [tilings, 2]
            cell = jnp.clip(jnp.floor(u), 0, side - 1).astype(jnp.int32)
            base = (p * TILINGS + jnp.arange(TILINGS)) * per_tiling
            idx.append(base + cell[:, 0] * side + cell[:, 1])
        return jnp.concatenate(idx)
    return len(pairs) * TILINGS * per_tiling, len(pairs) * TILINGS, active


def q_of(w, idx):
    """Each command's value at the active tiles ``idx``: f32[commands]."""
    return w[:, idx].sum(axis=1)


def greedy(q, key):
    """The greedy command, ties broken at random."""
    u = jax.random.uniform(key, q.shape)
    return jnp.argmax(jnp.where(q == q.max(), u, -1.0))


def env_calls(env):
    """(reset(key, start), step(state, command, key)) of ``env`` at its own numbers,
    with the noise the env protocol asks for drawn from the key."""
    params = env.params
    n_noise = getattr(env, "noise_size", 0)
    n_reset = getattr(env, "reset_noise_size", 0)

    def reset(key, start):
        k_reset, _ = jax.random.split(key)
        return env.reset(start, k_reset, jax.random.normal(k_reset, (n_reset,)), params)

    def step(state, a, key):
        return env.step(state, a, key, jax.random.normal(key, (n_noise,)), params)
    return reset, step


def make_trial(env, active, alpha, lam):
    """trial(w, key) -> (w, (steps, success)): one training episode of Sarsa(lambda)
    from a random start, replacing traces, a terminal step bootstrapping nothing."""
    reset, step = env_calls(env)

    def trial(w, key):
        k_start, k_run = jax.random.split(key)
        state, obs = reset(k_run, env.random_start(k_start, env.params))
        idx = active(obs)
        a = greedy(q_of(w, idx), jax.random.fold_in(k_run, 10**6))

        def body(carry, t):
            w, e, state, idx, a, done, steps = carry
            k_step, k_tie = jax.random.split(jax.random.fold_in(k_run, t))
            s2, obs2, r, term = step(state, a, k_step)
            idx2 = active(jnp.asarray(obs2, jnp.float32))
            q2 = q_of(w, idx2)
            a2 = greedy(q2, k_tie)
            delta = r + jnp.where(term, 0.0, GAMMA * q2[a2]) - q_of(w, idx)[a]
            e = (GAMMA * lam * e).at[a, idx].set(1.0)            # replacing traces
            live = ~done
            w = jnp.where(live, w + alpha * delta * e, w)
            state = jax.tree.map(lambda o, n: jnp.where(live, n, o), state, s2)
            return (w, e, state, jnp.where(live, idx2, idx), jnp.where(live, a2, a),
                    done | jnp.asarray(term, bool), steps + live.astype(jnp.int32)), None

        init = (w, jnp.zeros_like(w), state, idx, a, jnp.zeros((), bool), jnp.zeros((), jnp.int32))
        (w, _, state, _, _, _, steps), _ = jax.lax.scan(body, init, jnp.arange(env.max_steps))
        return w, (steps, jnp.asarray(env.success(state, env.params), bool))
    return trial


def make_test(env, active, test_runs):
    """test(w, key) -> bool[test_runs]: the greedy policy of ``w`` from the env's test
    starts, run i with key ``fold_in(key, i)``."""
    reset, step = env_calls(env)

    def one(w, key, i):
        k_start, k_run = jax.random.split(jax.random.fold_in(key, i))
        state, obs = reset(k_run, env.test_start(i, k_start, env.params))

        def body(carry, t):
            state, obs, done = carry
            k_step, k_tie = jax.random.split(jax.random.fold_in(k_run, t))
            a = greedy(q_of(w, active(jnp.asarray(obs, jnp.float32))), k_tie)
            s2, obs2, _, term = step(state, a, k_step)
            state = jax.tree.map(lambda o, n: jnp.where(done, o, n), state, s2)
            return (state, jnp.where(done, obs, obs2), done | jnp.asarray(term, bool)), None
        (state, _, _), _ = jax.lax.scan(body, (state, jnp.asarray(obs, jnp.float32),
                                               jnp.zeros((), bool)), jnp.arange(env.max_steps))
        return jnp.asarray(env.success(state, env.params), bool)
    return lambda w, key: jax.vmap(lambda i: one(w, key, i))(jnp.arange(test_runs))


def make_run(env, trials, test_runs=10, test_every=None, lam=LAMBDA, alpha_total=ALPHA):
    """The jitted, seed-vmapped run (lam: the trace decay; alpha_total: the step size
    over all active tiles, the book's 0.5 of "alpha = 0.5 / 8")."""
    config = fqjax.default_config(env, 2)                       # its centres: each input's range
    n_feat, n_active, active = tile_coder([(c[0], c[-1]) for c in config.centers])
    trial = make_trial(env, active, alpha_total / n_active, lam)
    test = make_test(env, active, test_runs)
    every = trials if test_every is None else test_every

    def segment(w, seg_keys, k_test):
        w, (steps, success) = jax.lax.scan(trial, w, seg_keys)
        return w, (steps, success, test(w, k_test))

    def run(key):
        """(steps [trials], success [trials], the test [stops, test_runs]) of one seed,
        tested after every ``every`` trials (the same test runs each stop)."""
        k_train, k_test = jax.random.split(key)
        w = jnp.zeros((len(env.command_names), n_feat), jnp.float32)
        seg_keys = jax.random.split(k_train, trials).reshape(trials // every, every, -1)
        _, (steps, success, tests) = jax.lax.scan(lambda w, ks: segment(w, ks, k_test), w,
                                                  seg_keys)
        return steps.reshape(trials), success.reshape(trials), tests

    return jax.jit(jax.vmap(run)), n_feat, n_active


#: --tiny: the smallest run of the same code (tests/test_sweeps.py).
TINY = dict(task="CartPole-v1", seeds=2, trials=2, test_every=1, test_runs=2, max_steps=20)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="MountainCar-v0")
    ap.add_argument("--seeds", type=int, default=256)
    ap.add_argument("--seed", type=int, default=2031)
    ap.add_argument("--trials", type=int, default=300)
    ap.add_argument("--max-steps", type=int, default=None)
    ap.add_argument("--test-every", type=int, default=None, metavar="K",
                    help="also test after every K trials (the curve of success against "
                         "env steps); K divides --trials")
    ap.add_argument("--test-runs", type=int, default=10, help="greedy test runs per stop")
    ap.add_argument("--lam", type=float, default=LAMBDA,
                    help="the trace decay (0: one-step Sarsa, the book's Fig. 10.2)")
    ap.add_argument("--alpha", type=float, default=ALPHA,
                    help="the step size over all active tiles (0.5: alpha = 0.5 / 8 a tiling)")
    ap.add_argument("--out", default=None, help="the JSON file to write")
    ap.add_argument("--compare", default=None, metavar="RESULT",
                    help="a saved fqjax run (result.npz) of the same task to draw beside")
    ap.add_argument("--tiny", action="store_true",
                    help="the test's run (tests/test_sweeps.py): CartPole-v1 at 20 steps a "
                         "trial, 2 seeds x 2 trials, a test of 2 runs after each; writes only "
                         "--out")
    a = ap.parse_args(argv)
    if a.tiny:
        ap.set_defaults(**TINY)
        a = ap.parse_args(argv)
    if a.test_every is not None and (a.test_every < 1 or a.trials % a.test_every):
        ap.error(f"--test-every {a.test_every} must divide --trials {a.trials}")
    return a


def summarise(a, env, n_feat, n_active, steps, success, tests, wall):
    """The JSON row of a run: the last test's success from all runs (Wilson CI), the
    training's steps, and with ``--test-every`` the curve of every stop."""
    test = tests[:, -1]
    every = test.all(axis=1)
    rate, lo, hi = fqjax.wilson_ci(int(every.sum()), every.size)
    row = {"task": a.task, "method": "tile-coded Sarsa(lambda)", "seeds": a.seeds,
           "seed": a.seed, "trials": a.trials, "max_steps": env.max_steps,
           "features_per_command": n_feat, "active_tiles": n_active,
           "alpha": a.alpha / n_active, "lambda": a.lam, "gamma": GAMMA,
           "test_all": rate, "test_all_ci95": [lo, hi],
           "test_success_per_run": float(test.mean()),
           "success_last_block": float(success[:, -10:].mean()),
           "steps_per_learner": float(steps.sum(1).mean()),
           "steps_per_trial_mean": steps.mean(0).tolist(),
           "trials_at_time_limit": int((steps >= env.max_steps).sum()), "wall_s": wall}
    if a.test_every:
        k = a.test_every
        row["curve"] = [
            {"trials": (j + 1) * k,
             "steps_per_learner": float(steps[:, :(j + 1) * k].sum(1).mean()),
             "test_all": fqjax.wilson_ci(int(t.all(1).sum()), len(t))[0],
             "test_all_ci95": list(fqjax.wilson_ci(int(t.all(1).sum()), len(t))[1:])}
            for j, t in enumerate(np.moveaxis(tests, 1, 0))]
        row["wall_s_note"] = f"with a test every {k} trials"
    return row


def main(argv=None):
    a = parse_args(argv)
    env = fqjax.make_env(a.task, **({} if a.max_steps is None else {"max_steps": a.max_steps}))
    run, n_feat, n_active = make_run(env, a.trials, test_runs=a.test_runs,
                                     test_every=a.test_every, lam=a.lam, alpha_total=a.alpha)
    keys = jax.random.split(jax.random.PRNGKey(a.seed), a.seeds)
    t0 = time.perf_counter()
    steps, success, tests = jax.block_until_ready(run(keys))
    wall = time.perf_counter() - t0
    steps, success, tests = (np.asarray(x) for x in (steps, success, tests))
    row = summarise(a, env, n_feat, n_active, steps, success, tests, wall)
    shown = ", ".join(f"{steps.mean(0)[i]:.0f}" for i in (0, 9, 49, 99, a.trials - 1)
                      if i < a.trials)
    print(f"{a.task}: {a.seeds} seeds, {a.trials} trials; success from all "
          f"{a.test_runs} test starts {row['test_all']:.3f} [{row['test_all_ci95'][0]:.3f}, "
          f"{row['test_all_ci95'][1]:.3f}], per run {row['test_success_per_run']:.3f}; last "
          f"block success {row['success_last_block']:.3f}; steps per learner "
          f"{row['steps_per_learner']:,.0f}; steps per trial 1/10/50/100/last: {shown}; "
          f"{wall:.1f} s (compile included)")
    if a.compare:
        row["fuzzy"] = compare(a.compare, row, a.out)
    if a.out:
        fqjax.write_json(a.out, row)


def compare(path, row, out):
    """The fuzzy learner's steps per trial and test figures from a saved run, and
    (with ``out``) both curves drawn to OUT's stem + ``.png``."""
    r = fqjax.load_result(path)
    _, suc = fqjax.evaluate(r)
    every = suc.all(axis=1)
    rate, lo, hi = fqjax.wilson_ci(int(every.sum()), every.size)
    steps = np.asarray(r.steps)
    fuzzy = {"result": str(path), "learners": int(steps.shape[0]), "test_all": rate,
             "test_all_ci95": [lo, hi], "steps_per_learner": float(steps.sum(1).mean()),
             "steps_per_trial_mean": steps.mean(0).tolist()}
    if out:
        plt = fqjax.pyplot()
        fig, ax = plt.subplots(figsize=(6, 3.6))
        x = np.arange(1, len(row["steps_per_trial_mean"]) + 1)
        ax.plot(x, row["steps_per_trial_mean"],
                label=f"tile-coded Sarsa(λ), {row['seeds']} seeds: {row['test_all']:.1%} pass")
        ax.plot(np.arange(1, steps.shape[1] + 1), fuzzy["steps_per_trial_mean"],
                label=f"fqjax optimistic, {fuzzy['learners']} learners: {rate:.1%} pass")
        ax.set_yscale("log")
        ax.set_xlabel("episode (trial)")
        ax.set_ylabel("steps per episode (mean)")
        ax.set_title(f"{row['task']} (time limit {row['max_steps']} steps)")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fqjax.save_figure(fig, Path(out).with_suffix(".png"), dpi=110, bbox_inches=None)
        plt.close(fig)
    return fuzzy


if __name__ == "__main__":
    main()
