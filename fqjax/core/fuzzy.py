"""Fuzzy partitions, memberships and normalised rule firing strengths (design.md §1, Eq. 2).

Every function here is written for one observation; batch it with ``jax.vmap``, or
give the inputs trailing batch axes (obs ``f32[3, B...]`` gives phi
``f32[rules, B...]``): the semantic axes always lead.
"""
from __future__ import annotations

import jax.numpy as jnp

#: Gaussian memberships below this (about 5.3 sigma from the centre) are 0.
GAUSSIAN_CUTOFF = 1e-6


def memberships(x, centers, shape: str = "triangle", plateau: float = 0.2):
    """Memberships ``f32[len(centers)]`` of a scalar input in a strong partition.

    ``triangle``: triangular sets peaking at the centres, with shoulders (the first
    and last sets stay at 1 beyond their centre): set j is
    ``clip(min((x - c_{j-1}) / (c_j - c_{j-1}), (c_{j+1} - x) / (c_{j+1} - c_j)), 0, 1)``,
    so between two centres the two ramps sum to 1 (a strong partition).
    ``trapezoid`` flattens each ramp's first and last ``plateau`` fraction; ``gaussian`` uses exp(-(x - c)^2 / 2 sigma^2), sigma = half the local
    gap, with shoulders (x clipped to the outer centres), truncated to 0 below
    ``GAUSSIAN_CUTOFF`` (so a rule's activity never hinges on how a platform
    rounds exp far in the tails), normalised to sum 1.
    """
    x = jnp.asarray(x, jnp.float32)
    c = jnp.asarray(centers, jnp.float32).reshape((-1,) + (1,) * x.ndim)
    if shape == "gaussian":
        gaps = c[1:] - c[:-1]
        sigma = 0.5 * jnp.concatenate([gaps[:1], jnp.minimum(gaps[:-1], gaps[1:]), gaps[-1:]])
        g = jnp.exp(-0.5 * jnp.square((jnp.clip(x, c[0], c[-1]) - c) / sigma))
        g = jnp.where(g >= GAUSSIAN_CUTOFF, g, 0.0)
        return g / jnp.sum(g, axis=0)
    # Set j rises from its left neighbour's centre and falls to its right one's;
    # the outer sets have no neighbour there (a shoulder). No concatenation: each
    # set is one broadcast min of two ramps, which XLA fuses into a single loop.
    big = jnp.float32(1e30)
    left = jnp.concatenate([c[:1] - big, c[:-1]])    # constants, folded at compile time
    right = jnp.concatenate([c[1:], c[-1:] + big])
    lo_r, hi_r = left, c                            # rising ramp of set j
    lo_f, hi_f = c, right                           # falling ramp of set j
    if shape == "trapezoid":
        lo_r, hi_r = lo_r + plateau * (hi_r - lo_r), hi_r - plateau * (hi_r - lo_r)
        lo_f, hi_f = lo_f + plateau * (hi_f - lo_f), hi_f - plateau * (hi_f - lo_f)
    rise = (x - lo_r) / (hi_r - lo_r)
    fall = (hi_f - x) / (hi_f - lo_f)
    return jnp.clip(jnp.minimum(rise, fall), 0.0, 1.0)


def rule_strengths(obs, config):
    """Unnormalised firing strengths delta ``f32[rules]`` of the grid rules (Eq. 2).

    ``config``: the partitions, any object with ``centers``, ``membership``,
    ``tnorm`` and ``plateau`` (a :class:`fqjax.Config`).

    Rule m combines one set of each input, row-major over inputs
    (m = 9 i_d + 3 i_b + i_g for 3 x 3 x 3), by the product t-norm (or ``min``).
    Subnormal strengths (< float32 tiny, only reachable with gaussian sets) are 0.
    """
    mus = [memberships(obs[i], c, config.membership, config.plateau)
           for i, c in enumerate(config.centers)]
    batch = mus[0].shape[1:]
    delta = mus[0]
    for mu in mus[1:]:
        if config.tnorm == "product":
            delta = (delta[:, None] * mu[None, :]).reshape((-1,) + batch)
        else:
            delta = jnp.minimum(delta[:, None], mu[None, :]).reshape((-1,) + batch)
    # Strengths below the smallest normal float count as 0, so whether a rule is
    # active never depends on a platform's flush-to-zero of subnormals.
    return jnp.where(delta >= jnp.finfo(jnp.float32).tiny, delta, 0.0)


def firing_strengths(obs, config):
    """Normalised firing strengths phi ``f32[rules]``, phi_m = delta_m / sum(delta).

    Sums to 1. If no rule fires at all (sum delta = 0, impossible for strong
    partitions but guarded anyway), every rule gets 1 / rules.
    """
    delta = rule_strengths(obs, config)
    total = jnp.sum(delta, axis=0)
    safe = jnp.where(total > 0.0, total, 1.0)
    return jnp.where(total > 0.0, delta / safe, 1.0 / delta.shape[0])
