"""A trial's random numbers, from the learner's trial key (the streams of
:mod:`fqjax.keys`, drawn with :mod:`fqjax.core.rng`: the bits of ``jax.random``
in a form XLA fuses and vectorises over a batch)."""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from fqjax import keys
from fqjax.core import ga, rng


class TrialRandoms(NamedTuple):
    """A trial's random numbers (drawn per learner from its trial key)."""

    u_ga: jax.Array         # f32[3, rules]            GA uniforms at the trial start
    reset_noise: jax.Array  # f32[env.reset_noise_size] normals for the env's reset
    k_reset: jax.Array      # u32[2] the env's reset key (reset_noise is drawn from it)
    k_noise: jax.Array      # u32[2] key of the per-step noise and step keys (step_noise)
    k_start: jax.Array      # u32[2] key of the trial's start state


def normals(key, n: int, offset=0):
    """``n`` standard normals per key (``f32[n, B...]``); none when n is 0."""
    if n == 0:
        return jnp.zeros((0,) + key.shape[1:], jnp.float32)
    return rng.normal(key, (n,), offset=offset)


def draw_trial(key, config, env) -> TrialRandoms:
    """Every random number a trial needs, from the learner's trial key.

    ``key`` is raw key data ``u32[2]``, or ``u32[2, B...]`` for a batch (the
    numbers then carry the same trailing batch axes).
    """
    k_ga, k_reset, k_noise = keys.trial_keys(key)
    return TrialRandoms(
        u_ga=ga.draw_uniforms(k_ga, config.num_rules),
        reset_noise=normals(k_reset, getattr(env, "reset_noise_size", 0)),
        k_reset=k_reset, k_noise=k_noise, k_start=keys.start_key(key))


def step_noise(k_noise, t, env):
    """Step t's noise ``f32[noise_size, B...]``: row t of
    ``jax.random.normal(k_noise, (env.max_steps, env.noise_size))``, drawn inside
    the step. (A whole trial's noise drawn up front enters the step loop through a
    dynamic slice, which keeps XLA:CPU from vectorising every loop it fuses into.)
    """
    n = getattr(env, "noise_size", 0)
    return normals(k_noise, n, offset=t * n)


def step_uniforms(k_ga, t, config):
    """GA uniforms of step t with ``ga_period="step"`` (winners for s_{t+1})."""
    return ga.draw_uniforms(keys.ga_step_key(k_ga, t), config.num_rules)
