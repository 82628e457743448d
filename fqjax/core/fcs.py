"""The fuzzy classifier system in use: global action and Q value (design.md §1, Eq. 3).

The FCS is one winner action per rule; within a trial the winners are fixed, so
these functions take the winners as a one-hot mask ``f32[rules, actions]``
(one-hot masks instead of gathers keep XLA:CPU fast). Written for one learner;
any array may carry trailing batch axes (the rule axis is always axis 0, the
action axis axis 1).
"""
from __future__ import annotations

import jax.numpy as jnp


def one_hot(winners, num_actions: int):
    """``f32[rules, actions, B...]`` mask of ``winners`` i32[rules, B...]."""
    k = jnp.arange(num_actions).reshape((1, num_actions) + (1,) * (winners.ndim - 1))
    return (winners[:, None] == k).astype(jnp.float32)


def first_argmax(x, axis: int = 0):
    """``argmax`` along ``axis`` with ties to the lowest index, as max + min reductions.

    Same answer as ``jnp.argmax`` for finite inputs, but two plain reductions instead
    of XLA's variadic (value, index) reduce, which XLA:CPU does not vectorise.
    """
    n = x.shape[axis]
    shape = [1] * x.ndim
    shape[axis] = n
    idx = jnp.arange(n, dtype=jnp.int32).reshape(shape)
    top = x == jnp.max(x, axis=axis, keepdims=True)
    return jnp.minimum(jnp.min(jnp.where(top, idx, n), axis=axis), n - 1)


def vote(phi, winners_onehot):
    """Fuzzy vote: ``argmax_k sum_m phi_m [w_m = k]`` (ties to the lowest index)."""
    votes = jnp.sum(phi[:, None] * winners_onehot, axis=0)
    return first_argmax(votes, axis=0)


def max_rule(phi, winners):
    """The winner of the most activated rule (ties to the lowest rule index)."""
    m = jnp.arange(phi.shape[0]).reshape((-1,) + (1,) * (phi.ndim - 1))
    top = m == first_argmax(phi, axis=0)[None]
    return jnp.sum(jnp.where(top, winners, 0), axis=0).astype(jnp.int32)


def blend_weights(phi, winners_onehot):
    """``f32[actions]``: each command's share of the FCS's output, ``sum_m phi_m [w_m = k]``
    (sums to 1); the env mixes its commands by them (``inference="blend"``)."""
    return jnp.sum(phi[:, None] * winners_onehot, axis=0)


def blend(phi, winners_onehot, v, w):
    """phi-weighted mean (v, w) of the winners' command velocities (FQL, continuous)."""
    weights = blend_weights(phi, winners_onehot)
    return jnp.sum(weights * v, axis=0), jnp.sum(weights * w, axis=0)


def mix_points(weights, points):
    """``f32[dims, B...]``: the action ``sum_k weights_k points_k`` of command points
    ``points`` (K tuples of ``dims`` numbers, static: ``Config.actions``) mixed by
    ``weights f32[K, B...]``. With ``weights = blend_weights(phi, onehot)`` it is FQL's
    continuous output, ``sum_m phi_m a(w_m)`` (the phi-weighted mean of the winners'
    points, as ``phi`` sums to 1); with a one-hot it is the chosen command's point
    (exactly: the other terms are zeros)."""
    p = jnp.asarray(points, jnp.float32)                     # f32[K, dims]
    p = p.reshape(p.shape + (1,) * (weights.ndim - 1))
    return jnp.sum(weights[:, None] * p, axis=0)


def q_value(phi, q_winner):
    """Eq. (3): ``Q(s) = sum_m phi_m(s) q_m^{w_m}``; ``q_winner`` f32[rules]."""
    return jnp.sum(phi * q_winner, axis=0)


def winner_values(table, winners_onehot):
    """``table[m, w_m]`` f32[rules] from a f32[rules, actions] table, by mask."""
    return jnp.sum(table * winners_onehot, axis=1)
