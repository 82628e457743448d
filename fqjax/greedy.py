"""Greedy test of one FCS from a start pose (the paper's Fig. 6), no learning."""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from fqjax.config import Config, Params, default_params
from fqjax.fcs import one_hot
from fqjax.fuzzy import firing_strengths
from fqjax.learner import _act


class Rollout(NamedTuple):
    poses: jax.Array     # f32[max_steps + 1, 3] robot x, y (cm), heading (rad)
    obs: jax.Array       # f32[max_steps + 1, 3] the learner's (noisy) inputs
    commands: jax.Array  # i32[max_steps]  command index (-1 for blend)
    alive: jax.Array     # bool[max_steps] the step was taken (before termination)
    payoff: jax.Array    # f32[]
    success: jax.Array   # bool[]
    steps: jax.Array     # i32[]


def play(key, winners, pose, params: Params, config: Config, env) -> Rollout:
    """Runs the FCS ``winners`` i32[rules] greedily (fixed winners) from ``pose``."""
    k_reset, k_noise = jax.random.split(key)
    winners = jnp.asarray(winners, jnp.int32)
    onehot = one_hot(winners, config.num_actions)
    es0, obs0 = env.reset_to(pose, params.env, jax.random.normal(
        k_reset, (env.reset_noise_size,), jnp.float32))
    noise = jax.random.normal(k_noise, (env.max_steps, env.noise_size), jnp.float32)

    def body(carry, noise_t):
        es, obs, done = carry
        phi = firing_strengths(obs, config)
        a, (es1, obs1, _, terminal) = _act(phi, winners, onehot, env, es, params.env,
                                           noise_t, config)
        es1 = jax.tree.map(lambda o, n: jnp.where(done, o, n), es, es1)
        obs1 = jnp.where(done, obs, obs1)
        return (es1, obs1, done | terminal), (es1.pose, obs1, a, ~done)

    (es, _, _), (poses, obs, commands, alive) = jax.lax.scan(
        body, (es0, obs0, jnp.zeros((), bool)), noise)
    return Rollout(poses=jnp.concatenate([es0.pose[None], poses]),
                   obs=jnp.concatenate([obs0[None], obs]), commands=commands, alive=alive,
                   payoff=env.payoff(es, params.env), success=es.success, steps=es.t)


def rollout(env, fcs, pose, *, key=None, params: Params | None = None,
            config: Config | None = None) -> Rollout:
    """Greedy test of one FCS (winners ``i32[rules]``) from ``pose`` (x cm, y cm, rad).

    Noise is on (set ``params.env`` noise fields to 0 for a noiseless test). The
    default key is ``PRNGKey(0)``; the trainer tests a learner with
    ``fold_in(learner_key, TAG_TEST)``.
    """
    config = Config() if config is None else config
    params = default_params(config) if params is None else params
    key = jax.random.PRNGKey(0) if key is None else key
    fcs = jnp.asarray(fcs)
    if fcs.shape != (config.num_rules,):
        raise ValueError(f"fcs must have shape ({config.num_rules},), got {fcs.shape}")
    return jax.jit(play, static_argnums=(4, 5))(key, fcs, jnp.asarray(pose, jnp.float32),
                                                params, config, env)
