"""Deep-RL peers on continuous-action tasks: rejax's SAC, PPO and TD3 (library trainers,
default hyperparameters, vmapped over seeds), tested with fqjax's own env code.

Runs in its own environment (rejax pins what it needs; fqjax does not depend on it):

    python -m venv .venv-peers
    .venv-peers/bin/pip install -c constraints.txt rejax==0.1.3 gymnax==1.1.0 brax
    .venv-peers/bin/python sweeps/peers_continuous.py --task Pendulum-v1 --algos sac \\
        --steps 60000 --seconds 60 --seeds 16 --out docs/continuous/peers_Pendulum-v1_sac.json

Training: rejax's own trainer on gymnax's task (Pendulum-v1, MountainCarContinuous-v0)
or on brax's (``inverted_pendulum``, through rejax's ``brax/`` adapter, backend
``generalized`` as ``fqjax_envs.brax_control``). rejax 0.1.3 expects gymnax's older
5-output ``step``: ``peers_gymnax.OldStepAPI`` gives it to the gymnax tasks, and
``OldStepBrax`` below to the brax one (step, and on done a fresh random reset, as the
older gymnax's ``step`` did; gymnax 1.1's own ``step`` reads a ``time`` field brax's
state does not have). Nothing else of the library is changed.

The test is fqjax's: each trained policy acts greedily (PPO: the mean of its Gaussian,
clipped to the bounds; SAC: the squashed mean; TD3: its deterministic actor) in the
task's fqjax env (``fqjax_envs.GymnaxContinuousEnv`` / ``BraxControlEnv``, the code
``fqjax.evaluate`` runs) from its ``num_test_starts`` test starts (10 random starts),
and a seed passes when every run meets the env's ``success`` (Pendulum: within 0.3 rad
of upright at each of the last 50 of 200 steps; MountainCarContinuous: the flag within
999 steps; inverted_pendulum: balanced all 1000 steps). Payoff: the env's ``payoff``.
Budgets: ``--steps`` (environment steps per seed, to match fqjax's steps per learner)
and ``--seconds`` (a wall-clock budget for all seeds together on this machine: the
total steps are found by timing a short run first, compile excluded as in
``peers_gymnax.py``).

``--tiny`` (tests/test_sweeps.py, in fqjax's own venv, which has no rejax): with rejax
installed, PPO at 2 seeds and a few thousand steps on Pendulum-v1; without it, the
training is skipped and the test harness, the Wilson interval and the JSON run on a
fixed policy (zero torque), a row marked ``"algo": "fixed"``. The env code comes from
``fqjax_envs`` where it is installed, else from this checkout's ``envs/`` (the peers'
venv); nothing of ``fqjax`` itself is imported.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path

from peers_gymnax import OldStepAPI, add_budget_args, budget_rows, has_rejax, summary

ROOT = Path(__file__).resolve().parent.parent
#: task: (where rejax trains, the fqjax_envs constructor).
TASKS = {"Pendulum-v1": "gymnax", "MountainCarContinuous-v0": "gymnax",
         "inverted_pendulum": "brax"}
ALGOS = ("sac", "ppo", "td3")


def load_envs():
    """The ``fqjax_envs`` package: installed, or this checkout's ``envs/``."""
    if importlib.util.find_spec("fqjax_envs") is not None:
        import fqjax_envs
        return fqjax_envs
    spec = importlib.util.spec_from_file_location(
        "fqjax_envs", ROOT / "envs" / "__init__.py",
        submodule_search_locations=[str(ROOT / "envs")])
    module = importlib.util.module_from_spec(spec)
    sys.modules["fqjax_envs"] = module
    spec.loader.exec_module(module)
    return module


def test_env(task):
    """The fqjax env of ``task`` (the one ``fqjax.make_env(task)`` builds)."""
    load_envs()
    if TASKS[task] == "brax":
        from fqjax_envs.brax_control import BraxControlEnv
        return BraxControlEnv(task)
    from fqjax_envs.gymnax_continuous import GymnaxContinuousEnv
    return GymnaxContinuousEnv(task)


class OldStepBrax(OldStepAPI):
    """rejax's brax adapter with the older gymnax's 5-output ``step``: ``step_env``, and
    where it is done, a fresh ``reset_env`` from the step's key."""

    def step(self, key, state, action, params=None):
        import jax
        key_step, key_reset = jax.random.split(key)
        obs, st, reward, done, info = self._env.step_env(key_step, state, action, params)
        obs_re, st_re = self._env.reset_env(key_reset, params)
        st = jax.tree.map(lambda a, b: jax.lax.select(done, a, b), st_re, st)
        obs = jax.lax.select(done, obs_re, obs)
        return obs, st, reward, done, info

    def reset(self, key, params=None):
        return self._env.reset_env(key, params)


def train_env(task):
    """(env, env_params) rejax trains on."""
    if TASKS[task] == "brax":
        from rejax.compat.brax2gymnax import create_brax
        env, params = create_brax(task, backend="generalized")
        return OldStepBrax(env), params
    import gymnax
    env, params = gymnax.make(task)
    return OldStepAPI(env), params


def policy(algo_name, algo):
    """``act(ts, obs)``: the greedy action ``f32[dims]`` of a trained seed's state ``ts``."""
    import jax.numpy as jnp
    actor = algo.actor

    def prep(ts, obs):
        obs = obs[None]
        if getattr(algo, "normalize_observations", False):
            obs = algo.normalize_obs(ts.obs_rms_state, obs)
        return obs
    if algo_name == "ppo":
        lo, hi = actor.action_range

        def act(ts, obs):
            dist = actor.apply(ts.actor_ts.params, prep(ts, obs), method="_action_dist")
            return jnp.clip(dist.mean()[0], lo, hi)
    elif algo_name == "sac":
        def act(ts, obs):
            dist = actor.apply(ts.actor_ts.params, prep(ts, obs), method="_action_dist")
            return actor.action_loc + jnp.tanh(dist.mean()[0]) * actor.action_scale
    else:
        def act(ts, obs):
            return actor.apply(ts.actor_ts.params, prep(ts, obs))[0]
    return act


def greedy_test(act, env, key):
    """(payoff f32[runs], success bool[runs]) of ``act(obs)`` in the fqjax env ``env``
    from each of its ``num_test_starts`` test starts (traceable: the caller jits it)."""
    import jax
    import jax.numpy as jnp
    params = env.params
    n_reset, n_step = getattr(env, "reset_noise_size", 0), getattr(env, "noise_size", 0)

    def run(index, k):
        k_start, k_reset, k_noise, k_steps = jax.random.split(k, 4)
        start = env.test_start(index, k_start, params)
        state, obs = env.reset(start, k_reset,
                               jax.random.normal(k_noise, (n_reset,)), params)

        def body(carry, kt):
            state, obs, done = carry
            k_env, k_n = jax.random.split(kt)
            s2, o2, _, terminal = env.step(state, act(obs), k_env,
                                           jax.random.normal(k_n, (n_step,)), params)
            state = jax.tree.map(lambda a, b: jnp.where(done, a, b), state, s2)
            return (state, jnp.where(done, obs, o2), done | terminal), None
        (state, _, _), _ = jax.lax.scan(body, (state, obs, jnp.bool_(False)),
                                        jax.random.split(k_steps, env.max_steps))
        return env.payoff(state, params), env.success(state, params)
    runs = env.num_test_starts
    return jax.vmap(run)(jnp.arange(runs), jax.random.split(key, runs))


def train_seeds(algo_name, task, steps, seeds, seed=0):
    """rejax's trainer for ``seeds`` seeds at once (vmap); returns (algo, states, s)."""
    import jax
    import rejax
    env, params = train_env(task)
    algo = rejax.get_algo(algo_name).create(env=env, env_params=params,
                                            total_timesteps=int(steps),
                                            eval_freq=int(steps) + 1)
    train = jax.jit(jax.vmap(algo.train))
    keys = jax.random.split(jax.random.PRNGKey(seed), seeds)
    train.lower(keys).compile()
    t0 = time.perf_counter()
    ts, _ = jax.block_until_ready(train(keys))
    return algo, ts, time.perf_counter() - t0


def tested(task, algo_name, budget, steps, seeds, sec, act, states):
    """The JSON row of ``seeds`` trained states (leading axis), each tested greedily by
    ``act(state, obs)`` (one program for all seeds)."""
    import functools

    import jax
    import numpy as np
    env = test_env(task)
    keys = jax.numpy.stack([jax.random.PRNGKey(10_000 + i) for i in range(seeds)])
    pays, oks = jax.jit(jax.vmap(
        lambda st, k: greedy_test(functools.partial(act, st), env, k)))(states, keys)
    return summary(task, algo_name, budget, steps, seeds, sec, np.asarray(pays), np.asarray(oks))


def row(algo_name, task, steps, seeds, budget):
    algo, ts, sec = train_seeds(algo_name, task, steps, seeds)
    return tested(task, algo_name, budget, steps, seeds, sec, policy(algo_name, algo), ts)


def fixed_row(task, seeds):
    """The row of a fixed policy (the zero action), tested as a trained seed is."""
    import jax.numpy as jnp
    dims = len(test_env(task).action_names)
    return tested(task, "fixed", "none (no training)", 0, seeds, 0.0,
                  lambda st, obs: jnp.zeros((dims,), jnp.float32),
                  jnp.zeros((seeds,), jnp.float32))


#: --tiny: the smallest run of the same code (tests/test_sweeps.py).
TINY = dict(task="Pendulum-v1", algos=["ppo"], steps=[4096.0], seeds=2)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="--tiny without rejax skips the peers' training: "
                                        "see the module docstring")
    ap.add_argument("--task", default=None, choices=sorted(TASKS), help="(required)")
    ap.add_argument("--algos", nargs="+", default=list(ALGOS), choices=ALGOS)
    add_budget_args(ap)
    ap.add_argument("--tiny", action="store_true",
                    help="the test's run (tests/test_sweeps.py): Pendulum-v1, PPO at 4096 "
                         "steps x 2 seeds; without rejax (fqjax's venv) a fixed policy "
                         "through the same test and JSON; writes only --out")
    args = ap.parse_args(argv)
    if args.tiny:
        ap.set_defaults(**TINY)
        args = ap.parse_args(argv)
    if args.task is None:
        ap.error("--task is required")
    return args


def main(argv=None):
    args = parse_args(argv)
    rows = []
    if args.tiny and not has_rejax():
        rows.append(fixed_row(args.task, args.seeds))
        print(json.dumps(rows[-1]), "(rejax is not installed: its training skipped)", flush=True)
        args.algos = []
    budget_rows(args, rows,
                lambda algo, steps, budget: row(algo, args.task, steps, args.seeds, budget),
                lambda algo, steps: train_seeds(algo, args.task, steps, args.seeds)[2])


if __name__ == "__main__":
    main()
