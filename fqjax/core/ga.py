"""The niching GA that picks each rule's winner, and the selection modes (design.md §3).

One sub-population per rule: its K candidate actions. Written for one learner
(all rules at once, since the rules' sub-populations are independent; rule axis
0, action axis 1, optional trailing batch axes); random numbers come in as
uniforms so each operator is a pure, branch-free function.
"""
from __future__ import annotations

import jax.numpy as jnp

from fqjax.core import rng


def wheel_weights(weights):
    """The roulette's guarded weights (axis 1 = the sub-population): non-finite and
    negative weights count as 0, and a row whose weights are all 0 becomes uniform."""
    w = jnp.where(jnp.isfinite(weights) & (weights > 0.0), weights, 0.0)
    return jnp.where(jnp.sum(w, axis=1, keepdims=True) > 0.0, w, 1.0)


def roulette(u, weights):
    """Roulette-wheel index ``i32[rules, B...]`` from ``u`` f32[rules, B...] in [0, 1)
    and weights ``f32[rules, K, B...]``.

    Non-finite and negative weights count as 0; if a row's weights are all 0 the
    wheel is uniform. A zero-weight individual is never chosen otherwise, and a
    NaN fitness can never be selected. A row whose sum overflows float32 is scaled
    by its largest weight first.
    """
    w = wheel_weights(weights)
    # Weights near float32's max (valid: eta may be that large) would overflow the
    # running sum to inf; such a row is scaled by its largest weight first (a row
    # whose sum is finite is left exactly as it is).
    total = jnp.sum(w, axis=1, keepdims=True)
    w = jnp.where(jnp.isfinite(total), w, w / jnp.max(w, axis=1, keepdims=True))
    cum = jnp.cumsum(w, axis=1)
    # u * total < total for every u < 1 in float32, so the count stops at or before
    # the last positive weight (no clamp needed; tests/test_equations.py).
    return jnp.sum(cum <= (u * cum[:, -1])[:, None], axis=1).astype(jnp.int32)


def uniform_index(u, k: int):
    """A uniform index in [0, k) from ``u`` in [0, 1)."""
    return jnp.minimum(jnp.floor(u * k), k - 1).astype(jnp.int32)


def mutate(u_flip, u_pick, winners, p_mut, k: int):
    """Mutation: with probability p_m a winner becomes a uniformly random individual."""
    return jnp.where(u_flip < p_mut, uniform_index(u_pick, k), winners)


def xcs_weights(fitness, q, xcs_eps):
    """XCS-style roulette weights ``f_m^k (q_m^k - min_k q_m^k + eps)`` (design.md §3)."""
    return fitness * (q - jnp.min(q, axis=1, keepdims=True) + xcs_eps)


def draw_uniforms(key, num_rules: int):
    """The GA's random numbers: ``f32[3, rules, B...]`` (wheel, flip, pick) from raw
    key data ``u32[2, B...]`` (``jax.random.uniform(key, (3, rules))`` per key)."""
    return rng.uniform(key, (3, num_rules))


def select_winners(u, q, fitness, params, config):
    """New winners ``i32[rules]`` for every rule, by ``config.selection``.

    ``u`` is ``f32[3, rules]`` uniforms (:func:`draw_uniforms`); ``config``: any
    object with a ``selection`` (a :class:`fqjax.Config`).

    ``paper``: w_m ~ roulette over the accuracy fitness f_m (Section III), then
    mutation with probability p_m. ``xcs``: roulette over fitness x shifted q, then
    mutation. ``egreedy`` and ``optimistic`` (strength-based FQL, Section II):
    argmax_k q_m^k (ties to the lowest index), or with probability epsilon a
    uniformly random action.
    """
    k = q.shape[1]
    if config.selection in ("egreedy", "optimistic"):
        greedy = jnp.argmax(q, axis=1).astype(jnp.int32)
        return mutate(u[1], u[2], greedy, params.epsilon, k)
    weights = fitness if config.selection == "paper" else xcs_weights(fitness, q, params.xcs_eps)
    return mutate(u[1], u[2], roulette(u[0], weights), params.p_mut, k)
