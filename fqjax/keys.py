"""The random streams: the one place that lays out which key feeds which draw.

Every learner has its own key, ``learner_key(root, id) = fold_in(root, id)``, so its
numbers depend only on its id, never on its place in a batch. Below it, ``fold_in``
tags separate the uses::

    learner key ── TAG_INIT ─────────── initial winners
                ├─ TAG_TRIAL ── t ───── trial key t ── split(3) ── k_ga ─────── GA uniforms at the trial start
                │                   │                          │      └ TAG_GA_STEP ── s ── GA uniforms before step s
                │                   │                          ├─ k_reset ── reset noise / the env's reset key
                │                   │                          └─ k_noise ── step noise (row s of normal(k_noise, (T, n)))
                │                   │                                     └ s ── the env's step key (fold_in(k_noise, s))
                │                   └─ TAG_START ─── the trial's start state (random_start / test_start)
                ├─ TAG_TEST ─── i ───── greedy-test run i: split(2) = (k_reset, k_noise), TAG_START
                └─ TAG_RETEST ── i ──── best="retest": run i of the re-test of the last
                                        block's FCSs (the same runs for each FCS)

(The final greedy test and ``best="retest"``'s selection re-test use separate
streams, so the FCS that the re-test picks is scored on noise it has not seen.)
Every function takes raw key data ``u32[2, B...]`` (key words first, batch axes
last, the trainer's layout) or a single ``u32[2]`` key, and gives exactly the bits
of the ``jax.random`` calls named (:mod:`fqjax.core.rng`).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from fqjax.core import rng

TAG_TRIAL, TAG_TEST, TAG_INIT, TAG_RETEST, TAG_GA_STEP, TAG_START = 1, 2, 3, 4, 5, 7


def learner_keys(root, learner_ids):
    """``u32[N, 2]``: ``fold_in(root, id)`` for every id (learner-first, as the API)."""
    return jax.vmap(jax.random.fold_in, in_axes=(None, 0))(root, learner_ids)


def trial_key(learner_key, t):
    """Trial t's key: ``fold_in(fold_in(learner_key, TAG_TRIAL), t)``."""
    return rng.fold_in(rng.fold_in(learner_key, TAG_TRIAL), t)


def trial_keys(key):
    """(k_ga, k_reset, k_noise) of a trial key: ``jax.random.split(key, 3)``."""
    k_ga, k_reset, k_noise = rng.split(key, 3)
    return k_ga, k_reset, k_noise


def start_key(key):
    """The key a trial's (or a test run's) start state is drawn from."""
    return rng.fold_in(key, TAG_START)


def step_key(k_noise, s):
    """The env's key for step s (envs that draw their own numbers)."""
    return rng.fold_in(k_noise, s)


def ga_step_key(k_ga, s):
    """The GA's key before step s with ``ga_period="step"`` (winners for s_{s+1})."""
    return rng.fold_in(rng.fold_in(k_ga, TAG_GA_STEP), s)


def test_key(learner_key, run):
    """Greedy-test run ``run`` of a learner: ``fold_in(fold_in(key, TAG_TEST), run)``."""
    return rng.fold_in(rng.fold_in(learner_key, TAG_TEST), run)


def retest_key(learner_key, run):
    """``best="retest"``: run ``run`` of the re-test that picks the best of the last
    block's FCSs (every FCS meets the same runs: common random numbers)."""
    return rng.fold_in(rng.fold_in(learner_key, TAG_RETEST), run)


def raw_key(key):
    """Raw ``u32[2]`` key data from a raw or typed (``jax.random.key``) key."""
    key = jnp.asarray(key) if not isinstance(key, jax.Array) else key
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jax.random.key_data(key)
    return key


def root_key(key):
    """The root key as raw ``u32[2]`` data, from an int seed or a key array (raw or
    typed); a ValueError names anything else."""
    if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
        return jax.random.PRNGKey(int(key))
    try:
        key = raw_key(key)
    except TypeError:
        raise ValueError(f"key must be an int seed or a PRNG key, got {key!r}") from None
    if key.shape != (2,) or key.dtype != jnp.uint32:
        raise ValueError(f"key must be an int seed or a PRNG key, got {key!r}")
    return key
