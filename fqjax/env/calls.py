"""Calling an environment on learner-last batches (the learner's and trainer's layout).

Every function takes ``batch_ndim``, the number of trailing batch axes of its
arguments (0 for one learner). An env with ``batched = True`` is called directly;
any other is ``vmap``\\ ped over those axes (see :mod:`fqjax.env.protocol`).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp


def vmap_trailing(fn, batch_ndim: int, in_axes):
    """``fn`` vmapped over ``batch_ndim`` trailing axes (in_axes: -1 or None per arg)."""
    for _ in range(batch_ndim):
        fn = jax.vmap(fn, in_axes=in_axes, out_axes=-1)
    return fn


def is_batched(env) -> bool:
    """The env takes trailing batch axes itself (``env.batched``)."""
    return bool(getattr(env, "batched", False))


def reset(env, start, key, noise, params, batch_ndim: int):
    """``env.reset`` on arguments with ``batch_ndim`` trailing batch axes."""
    if batch_ndim == 0 or is_batched(env):
        return env.reset(start, key, noise, params)
    return vmap_trailing(env.reset, batch_ndim, -1)(start, key, noise, params)


def step(env, state, command, key, noise, params, batch_ndim: int):
    """``env.step`` (``command`` i32[B...]) on learner-last batches."""
    if batch_ndim == 0 or is_batched(env):
        return env.step(state, command, key, noise, params)
    return vmap_trailing(env.step, batch_ndim, -1)(state, command, key, noise, params)


def step_blend(env, state, weights, key, noise, params, batch_ndim: int):
    """``env.step_blend`` (``weights`` f32[commands, B...]) on learner-last batches."""
    if batch_ndim == 0 or is_batched(env):
        return env.step_blend(state, weights, key, noise, params)
    return vmap_trailing(env.step_blend, batch_ndim, -1)(state, weights, key, noise, params)


def payoff(env, state, params, batch_ndim: int):
    if batch_ndim == 0 or is_batched(env):
        return env.payoff(state, params)
    return vmap_trailing(env.payoff, batch_ndim, -1)(state, params)


def success(env, state, params, batch_ndim: int):
    if batch_ndim == 0 or is_batched(env):
        return jnp.asarray(env.success(state, params), bool)
    return jnp.asarray(vmap_trailing(env.success, batch_ndim, -1)(state, params), bool)


def random_start(env, key, params, batch_ndim: int):
    """``env.random_start`` per learner (always written for one env)."""
    return vmap_trailing(env.random_start, batch_ndim, -1)(key, params)


def test_start(env, index, key, params, batch_ndim: int):
    """``env.test_start(index, ...)`` per learner; ``index`` is shared (a scalar) or
    per learner (with the key's trailing axes: learners each in their own trial)."""
    if jnp.ndim(index):
        return vmap_trailing(env.test_start, batch_ndim, -1)(index, key, params)
    return vmap_trailing(lambda k, p: env.test_start(index, k, p), batch_ndim, -1)(key, params)
