"""A population's arguments checked and shaped on the host: params broadcast to every
learner, learner ids, counts."""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from fqjax.config import Params, env_defaults, env_leaves
from fqjax.env.registry import resolve
from fqjax.env.validate import validate_params


def broadcast_params(params: Params, num_learners: int, env=None) -> Params:
    """Checks ``params`` (against ``env``, default chase-ball) and gives every leaf a
    leading learner axis of ``num_learners``; ``params.env = None`` becomes ``env.params``.
    Learner leaves become f32; env leaves keep the kind of the env's default (bool,
    int32 or f32)."""
    env = resolve(env)
    validate_params(params, num_learners, env)
    if params.env is None:
        params = params.replace(env=env.params)
    kinds = [np.asarray(x) for _, x in env_leaves(env_defaults(env))]

    def cast(x, default):
        x, dtype = np.asarray(x), default.dtype
        if dtype == np.bool_:
            dtype = np.bool_
        elif np.issubdtype(dtype, np.integer):
            dtype = np.int32
        else:
            dtype = np.float32
        return jnp.asarray(np.broadcast_to(x.astype(dtype), (num_learners,) + default.shape))

    scalar = np.float32(0)
    learner = {f.name: cast(getattr(params, f.name), scalar)
               for f in dataclasses.fields(params) if f.name != "env"}
    leaves, tree = jax.tree.flatten(params.env)
    env_b = jax.tree.unflatten(tree, [cast(x, k) for x, k in zip(leaves, kinds)])
    return params.replace(**learner, env=env_b)


def check_learner_ids(learner_ids, num_learners):
    """i32[N] learner ids (default ``arange(N)``), checked."""
    if learner_ids is None:
        return np.arange(num_learners, dtype=np.int32)
    ids = np.asarray(learner_ids)
    if ids.shape != (num_learners,) or not np.issubdtype(ids.dtype, np.integer):
        raise ValueError(f"learner_ids must be ints of shape ({num_learners},), "
                         f"got {ids.dtype} {ids.shape}")
    if ids.min() < 0 or ids.max() >= 2 ** 31 - 2 ** 20:
        raise ValueError("learner_ids must be non-negative and below 2**31 - 2**20")
    return ids.astype(np.int32)


def check_count(name, value, allow_none=True):
    """A positive int (or None where allowed); a ValueError names anything else."""
    if value is None and allow_none:
        return None
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{name} must be a positive int, got {value!r}")
    return int(value)
