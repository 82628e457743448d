"""A learner's state between trials, and a fresh learner (:func:`init`)."""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from fqjax import keys


@struct.dataclass
class LearnerState:
    """What a learner keeps between trials (traces are cleared at every trial)."""

    q: jax.Array        # f32[rules, actions]  q_m^k
    dq: jax.Array       # f32[rules, actions]  latest (or averaged) Delta q_m^k (Eq. 5)
    fitness: jax.Array  # f32[rules, actions]  accuracy fitness f_m^k (Eq. 10)
    winners: jax.Array  # u8[rules]            the FCS in use: w_m (i32 inside a trial)
    fired: jax.Array    # u16 or i32[rules]    steps on which rule m was active


def fired_dtype(total_steps: int):
    """The smallest exact counter for ``fired``: u16 if no rule can fire more than
    ``total_steps`` <= 65535 times (the paper protocol: 30000), else i32."""
    return jnp.uint16 if total_steps <= jnp.iinfo(jnp.uint16).max else jnp.int32


def init(key, params, config, fired=jnp.int32) -> LearnerState:
    """A fresh learner: q = q_init, Delta q = 0, f = f_init, random winners.

    ``config``: a :class:`fqjax.Config`. ``fired``: dtype of the fire counts (the
    trainer picks :func:`fired_dtype` of its protocol: u16 for the paper protocol).
    """
    shape = (config.num_rules, config.num_actions)
    q = jnp.full(shape, params.q_init, jnp.float32)
    winners = jax.random.randint(jax.random.fold_in(key, keys.TAG_INIT), shape[:1], 0, shape[1])
    return LearnerState(q=q, dq=jnp.zeros(shape, jnp.float32),
                        fitness=jnp.full(shape, params.f_init, jnp.float32),
                        winners=winners.astype(jnp.uint8),
                        fired=jnp.zeros(shape[:1], fired))
