"""A chunk of learners placed on the devices: keys, initial state and params, padded
to whole 16-lane vectors per device."""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from fqjax import keys
from fqjax.config import Config, Params
from fqjax.population.layout import (
    mesh,
    pad_ids,
    pad_rows,
    padding,
    shard_first,
    shard_last,
)
from fqjax.population.programs import programs


class Chunk(NamedTuple):
    """A chunk of learners on the devices: keys, state (learner-last), params."""

    keys: Any
    state: Any
    params: Any
    programs: tuple   # (init, block)


def prepare(root, config: Config, params_b: Params, ids, env, devices=None, pad_to=None,
            pad_from=None, state0=None) -> Chunk:
    """Keys, initial state (learner-last) and params, padded and placed on the devices.

    Learners are padded with extra ids to at least ``pad_to`` and to a whole
    number of 16-lane vectors per device. ``state0`` (a learner-first
    :class:`LearnerState` on the host) continues from that state instead of a fresh
    one.
    """
    devices = list(jax.local_devices() if devices is None else devices)
    if not devices:
        raise ValueError("devices must name at least one device")
    on = mesh(devices)
    pad = padding(len(ids), devices, pad_to)
    run_ids = pad_ids(ids, pad, pad_from)
    run_params = pad_rows(params_b, pad)
    progs = programs(config, env, devices)
    learner_keys = shard_first(keys.learner_keys(root, jnp.asarray(run_ids)), on)
    run_params = shard_first(run_params, on)
    if state0 is None:
        state = shard_last(progs[0](learner_keys, run_params), on)
    else:
        state = shard_last(jax.tree.map(lambda x: np.moveaxis(x, 0, -1),
                                        pad_rows(state0, pad)), on)
    return Chunk(learner_keys, state, run_params, progs)
