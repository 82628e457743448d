"""How a population sits on the devices: learner-last arrays, 16-lane padding, chunks,
and sharding over the devices' mesh."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

#: Learners per device are padded to a multiple of this (16 f32 = one AVX-512 vector).
LANES = 16
#: Default learners per device in one chunk (``fqjax bench``: throughput per
#: learner falls once a chunk's state outgrows the caches).
CHUNK_PER_DEVICE = 512


def to_last(tree):
    """Moves every leaf's leading (learner) axis to the end."""
    return jax.tree.map(lambda x: jnp.moveaxis(x, 0, -1), tree)


def mesh(devices):
    """The devices as a one-axis mesh ``("learners",)``."""
    return Mesh(np.asarray(devices), ("learners",))


def shard_last(tree, on: Mesh):
    """Places every leaf with its last (learner) axis split across the mesh ``on``."""
    put = lambda x: jax.device_put(  # noqa: E731
        x, NamedSharding(on, PartitionSpec(*([None] * (x.ndim - 1)), "learners")))
    return jax.tree.map(put, tree)


def shard_first(tree, on: Mesh):
    """Places every leaf with its first (learner) axis split across the mesh ``on``."""
    return jax.tree.map(lambda x: jax.device_put(x, NamedSharding(on, PartitionSpec(
        "learners"))), tree)


def padding(n: int, devices, pad_to=None) -> int:
    """Extra learners that make ``n`` at least ``pad_to`` and a whole number of
    16-lane vectors per device. (Then every learner's arithmetic runs in XLA's
    vectorised loops: a remainder loop may compute transcendental functions with
    other code, a last-bit difference that would make a learner's results depend
    on N.)"""
    target = max(n, pad_to or 0)
    return target - n + (-target % (len(devices) * LANES))


def pad_ids(ids, pad, pad_from=None):
    """Padding learners take ids past every real one; their results are dropped."""
    return np.concatenate([ids, (ids.max() if pad_from is None else pad_from - 1) + 1
                           + np.arange(pad, dtype=np.int32)]).astype(np.int32)


def pad_rows(tree, pad):
    """Every leaf padded along axis 0 with copies of its last row (host NumPy: one
    eager jnp op per leaf and chunk cost more than the copy)."""
    return jax.tree.map(lambda x: np.concatenate([x, np.repeat(x[-1:], pad, 0)]),
                        jax.device_get(tree))


def chunks(n: int, chunk_size: int):
    """[(lo, hi)]: ``n`` learners in equal chunks of at most ``chunk_size``, and the
    chunk length."""
    n_chunks = -(-n // chunk_size)
    per = -(-n // n_chunks)
    return [(c * per, min(n, (c + 1) * per)) for c in range(n_chunks)], per
