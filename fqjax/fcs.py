"""The fuzzy classifier system in use: global action and Q value (SPEC §1, Eq. 3).

The FCS is one winner action per rule; within a trial the winners are fixed, so
these functions take the winners as a one-hot mask ``f32[rules, actions]``
(one-hot masks instead of gathers keep XLA:CPU fast).
"""
from __future__ import annotations

import jax.numpy as jnp


def vote(phi, winners_onehot):
    """Fuzzy vote: ``argmax_k sum_m phi_m [w_m = k]`` (ties to the lowest index)."""
    votes = jnp.sum(phi[:, None] * winners_onehot, axis=0)
    return jnp.argmax(votes).astype(jnp.int32)


def max_rule(phi, winners):
    """The winner of the most activated rule (ties to the lowest rule index)."""
    top = jnp.arange(phi.shape[0]) == jnp.argmax(phi)
    return jnp.sum(jnp.where(top, winners, 0)).astype(jnp.int32)


def blend(phi, winners_onehot, v, w):
    """phi-weighted mean (v, w) of the winners' command velocities (FQL, continuous)."""
    weights = jnp.sum(phi[:, None] * winners_onehot, axis=0)
    return jnp.sum(weights * v), jnp.sum(weights * w)


def q_value(phi, q_winner):
    """Eq. (3): ``Q(s) = sum_m phi_m(s) q_m^{w_m}``; ``q_winner`` f32[rules]."""
    return jnp.sum(phi * q_winner)


def winner_values(table, winners_onehot):
    """``table[m, w_m]`` f32[rules] from a f32[rules, actions] table, by mask."""
    return jnp.sum(table * winners_onehot, axis=-1)
