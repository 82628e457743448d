"""Fuzzy partitions, memberships and normalised rule firing strengths (SPEC §1, Eq. 2).

Every function here is written for one observation; batch it with ``jax.vmap``.
"""
from __future__ import annotations

import jax.numpy as jnp

from fqjax.config import Config

#: Gaussian memberships below this (about 5.3 sigma from the centre) are 0.
GAUSSIAN_CUTOFF = 1e-6


def memberships(x, centers, shape: str = "triangle", plateau: float = 0.2):
    """Memberships ``f32[len(centers)]`` of a scalar input in a strong partition.

    ``triangle``: triangular sets peaking at the centres, with shoulders (the first
    and last sets stay at 1 beyond their centre). With the rising ramp of gap j,
    ``s_j = clip((x - c_j) / (c_{j+1} - c_j), 0, 1)``, set j has membership
    ``s_{j-1} - s_j`` (with s_{-1} = 1, s_{K-1} = 0), so memberships sum to 1 by
    construction. ``trapezoid`` flattens each ramp's first and last ``plateau``
    fraction; ``gaussian`` uses exp(-(x - c)^2 / 2 sigma^2), sigma = half the local
    gap, with shoulders (x clipped to the outer centres), truncated to 0 below
    ``GAUSSIAN_CUTOFF`` (so a rule's activity never hinges on how a platform
    rounds exp far in the tails), normalised to sum 1.
    """
    c = jnp.asarray(centers, jnp.float32)
    x = jnp.asarray(x, jnp.float32)
    if shape == "gaussian":
        gaps = c[1:] - c[:-1]
        sigma = 0.5 * jnp.concatenate([gaps[:1], jnp.minimum(gaps[:-1], gaps[1:]), gaps[-1:]])
        g = jnp.exp(-0.5 * jnp.square((jnp.clip(x, c[0], c[-1]) - c) / sigma))
        g = jnp.where(g >= GAUSSIAN_CUTOFF, g, 0.0)
        return g / jnp.sum(g)
    lo, hi = c[:-1], c[1:]
    if shape == "trapezoid":
        lo, hi = lo + plateau * (hi - lo), hi - plateau * (hi - lo)
    s = jnp.clip((x - lo) / (hi - lo), 0.0, 1.0)
    one, zero = jnp.ones((1,), jnp.float32), jnp.zeros((1,), jnp.float32)
    return jnp.concatenate([one, s]) - jnp.concatenate([s, zero])


def rule_strengths(obs, config: Config):
    """Unnormalised firing strengths delta ``f32[rules]`` of the grid rules (Eq. 2).

    Rule m combines one set of each input, row-major over inputs
    (m = 9 i_d + 3 i_b + i_g for 3 x 3 x 3), by the product t-norm (or ``min``).
    Subnormal strengths (< float32 tiny, only reachable with gaussian sets) are 0.
    """
    mus = [memberships(obs[i], c, config.membership, config.plateau)
           for i, c in enumerate(config.centers)]
    delta = mus[0]
    for mu in mus[1:]:
        if config.tnorm == "product":
            delta = (delta[:, None] * mu[None, :]).reshape(-1)
        else:
            delta = jnp.minimum(delta[:, None], mu[None, :]).reshape(-1)
    # Strengths below the smallest normal float count as 0, so whether a rule is
    # active never depends on a platform's flush-to-zero of subnormals.
    return jnp.where(delta >= jnp.finfo(jnp.float32).tiny, delta, 0.0)


def firing_strengths(obs, config: Config):
    """Normalised firing strengths phi ``f32[rules]``, phi_m = delta_m / sum(delta).

    Sums to 1. If no rule fires at all (sum delta = 0, impossible for strong
    partitions but guarded anyway), every rule gets 1 / rules.
    """
    delta = rule_strengths(obs, config)
    total = jnp.sum(delta)
    safe = jnp.where(total > 0.0, total, 1.0)
    return jnp.where(total > 0.0, delta / safe, 1.0 / delta.shape[0])
