"""Greedy test of an FCS (the paper's Fig. 6): fixed winners, no learning.

``play`` runs one FCS from one start state (written for one learner) and keeps the
trajectory; ``score`` runs it the same way for its outcome alone and stops once the run
ends; ``test_run`` is the greedy test's run ``index`` of it, ``score_test_run`` its outcome; ``rollout_fcs`` is the user-facing form
for an FCS of an env (``fqjax.rollout`` also takes a Result:
:mod:`fqjax.results.rollout`). :func:`fqjax.evaluate` runs the test for a whole
population, chunked and sharded like training.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from fqjax import keys
from fqjax.config import Config, Params
from fqjax.core import rng
from fqjax.core.fcs import one_hot
from fqjax.core.fuzzy import firing_strengths
from fqjax.defaults import default_params, derived_config
from fqjax.env.registry import resolve
from fqjax.learner.randoms import normals, step_noise
from fqjax.learner.trial import act


class Rollout(NamedTuple):
    states: Any          # the env's state after reset and after each step [max_steps + 1, ...]
    obs: jax.Array       # f32[max_steps + 1, inputs] the learner's (noisy) inputs
    commands: jax.Array  # i32[max_steps]  command index (-1 for blend)
    alive: jax.Array     # bool[max_steps] the step was taken (before termination)
    payoff: jax.Array    # f32[]
    success: jax.Array   # bool[]
    steps: jax.Array     # i32[]

    @property
    def poses(self):
        """Chase-ball: the robot's x, y (cm), heading (rad) per step, f32[T + 1, 3]."""
        return self.states.pose


def play(key, winners, start, params: Params, config: Config, env) -> Rollout:
    """Runs the FCS ``winners`` i32[rules] greedily (fixed winners) from ``start``.

    ``key`` is the run's key: ``split(key) = (k_reset, k_noise)`` feed the env's
    reset and steps as in a training trial (:mod:`fqjax.keys`).
    """
    k_reset, k_noise = rng.split(keys.raw_key(key), 2)
    winners = jnp.asarray(winners, jnp.int32)
    onehot = one_hot(winners, config.num_actions)
    es0, obs0 = env.reset(start, k_reset, normals(k_reset, getattr(env, "reset_noise_size", 0)),
                          params.env)
    obs0 = jnp.asarray(obs0, jnp.float32)

    def body(carry, t):
        es, obs, done, steps = carry
        phi = firing_strengths(obs, config)
        a, (es1, obs1, _, terminal) = act(phi, winners, onehot, env, es, params.env,
                                           keys.step_key(k_noise, t),
                                           step_noise(k_noise, t, env), config)
        es1 = jax.tree.map(lambda o, n: jnp.where(done, o, n), es, es1)
        obs1 = jnp.where(done, obs, obs1)
        return (es1, obs1, done | terminal, steps + (~done).astype(jnp.int32)), (es1, obs1, a, ~done)

    (es, _, _, steps), (states, obs, commands, alive) = jax.lax.scan(
        body, (es0, obs0, jnp.zeros((), bool), jnp.zeros((), jnp.int32)),
        jnp.arange(env.max_steps))
    states = jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), es0, states)
    return Rollout(states=states, obs=jnp.concatenate([obs0[None], obs]), commands=commands,
                   alive=alive, payoff=env.payoff(es, params.env),
                   success=jnp.asarray(env.success(es, params.env), bool), steps=steps)


class Score(NamedTuple):
    payoff: jax.Array    # f32[]
    success: jax.Array   # bool[]
    steps: jax.Array     # i32[]


def score(key, winners, start, params: Params, config: Config, env) -> Score:
    """The outcome of :func:`play` (payoff, success, steps; the same numbers), without
    the trajectory: a ``while_loop`` that stops when the run ends, so a batch of runs
    (under ``vmap``) stops when its longest run does, not after ``env.max_steps``."""
    k_reset, k_noise = rng.split(keys.raw_key(key), 2)
    winners = jnp.asarray(winners, jnp.int32)
    onehot = one_hot(winners, config.num_actions)
    es0, obs0 = env.reset(start, k_reset, normals(k_reset, getattr(env, "reset_noise_size", 0)),
                          params.env)
    obs0 = jnp.asarray(obs0, jnp.float32)

    def body(carry):
        t, es, obs, done, steps = carry
        phi = firing_strengths(obs, config)
        _, (es1, obs1, _, terminal) = act(phi, winners, onehot, env, es, params.env,
                                          keys.step_key(k_noise, t),
                                          step_noise(k_noise, t, env), config)
        es1 = jax.tree.map(lambda o, n: jnp.where(done, o, n), es, es1)
        obs1 = jnp.where(done, obs, obs1)
        return t + 1, es1, obs1, done | terminal, steps + (~done).astype(jnp.int32)

    _, es, _, _, steps = jax.lax.while_loop(
        lambda c: (c[0] < env.max_steps) & ~c[3], body,
        (jnp.int32(0), es0, obs0, jnp.zeros((), bool), jnp.zeros((), jnp.int32)))
    return Score(payoff=env.payoff(es, params.env),
                 success=jnp.asarray(env.success(es, params.env), bool), steps=steps)


def score_test_run(key, winners, index, params: Params, config: Config, env) -> Score:
    """The outcome of :func:`test_run` (the greedy test's run ``index``), by :func:`score`."""
    start = env.test_start(index, keys.start_key(keys.raw_key(key)), params.env)
    return score(key, winners, start, params, config, env)


def test_run(key, winners, index, params: Params, config: Config, env) -> Rollout:
    """Greedy-test run ``index`` of an FCS: from the env's test start ``index``
    (``env.test_start(index, fold_in(key, TAG_START), ...)``), with run key ``key``."""
    start = env.test_start(index, keys.start_key(keys.raw_key(key)), params.env)
    return play(key, winners, start, params, config, env)


#: ``test_run`` compiled once per (config, env) for every run index (the index is
#: traced), shared by ``rollout``, the command line's figures and the report.
jit_test_run = jax.jit(test_run, static_argnums=(4, 5))
jit_play = jax.jit(play, static_argnums=(4, 5))


def rollout_fcs(env, fcs, start=None, *, key=None, params: Params | None = None,
                config: Config | None = None, index: int = 0) -> Rollout:
    """Greedy test of one FCS ``fcs`` (winners i32[rules]) of ``env`` from ``start`` (a
    start state, e.g. a chase-ball pose ``(x cm, y cm, rad)``; None: the env's test
    start ``index``), noise on, with ``params`` and ``config`` defaulting to the env's
    (:func:`fqjax.default_params`, :func:`fqjax.defaults.derived_config`) and ``key`` to
    ``PRNGKey(0)``."""
    env = resolve(env)
    if fcs is None:
        raise ValueError("rollout(env, fcs, ...): give the FCS (winners i32[rules])")
    config = derived_config(env) if config is None else config
    if params is None:
        params = default_params(config, env)
    elif params.env is None:
        params = params.replace(env=env.params)
    key = jax.random.PRNGKey(0) if key is None else keys.raw_key(key)
    fcs = jnp.asarray(fcs)
    if fcs.shape != (config.num_rules,):
        raise ValueError(f"fcs must have shape ({config.num_rules},), got {fcs.shape}")
    if start is None:
        return jit_test_run(key, fcs, jnp.int32(index), params, config, env)
    start = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32)
                         if not hasattr(x, "dtype") else jnp.asarray(x), start)
    return jit_play(key, fcs, start, params, config, env)
