"""Threefry-2x32 random numbers for a batch of keys, bit for bit ``jax.random``'s.

On CPU, JAX evaluates its Threefry hash as a rolled loop of five steps over
whole arrays (small programs, fast compiles), which XLA cannot fuse with the
code that uses the numbers: drawing a trial's noise cost more than the
learning it fed. Here the same hash (Salmon et al. 2011, 20 rounds, the key
schedule and rotations of ``jax._src.prng``) is written out round by round in
plain ``jnp`` ops, for keys laid out ``u32[2, B...]`` (key words first, batch
axes last: the trainer's learner-last layout), so XLA fuses it into the loops
that consume the numbers and vectorises it over the batch.

Every function gives exactly the bits of its ``jax.random`` counterpart with the
default ``threefry2x32`` implementation (``jax_threefry_partitionable``, the
default since JAX 0.5): ``fold_in``, ``split``, ``bits``, ``uniform`` and
``normal`` here, applied to ``keys[:, i]``, equal ``jax.random.fold_in`` ...
applied to key i (``tests/test_rng.py`` checks it).
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))
_PARITY = np.uint32(0x1BD11BDA)


def _rotl(x, r: int):
    return (x << np.uint32(r)) | (x >> np.uint32(32 - r))


def threefry2x32(k1, k2, x1, x2):
    """The Threefry-2x32 hash of counters (x1, x2) under key (k1, k2), all u32,
    broadcast together; returns the two output words."""
    ks = (k1, k2, k1 ^ k2 ^ _PARITY)
    x1, x2 = x1 + ks[0], x2 + ks[1]
    for i in range(5):
        for r in _ROTATIONS[i % 2]:
            x1 = x1 + x2
            x2 = _rotl(x2, r) ^ x1
        x1 = x1 + ks[(i + 1) % 3]
        x2 = x2 + ks[(i + 2) % 3] + np.uint32(i + 1)
    return x1, x2


def _check(keys):
    keys = jnp.asarray(keys)
    if keys.dtype != jnp.uint32 or keys.ndim < 1 or keys.shape[0] != 2:
        raise ValueError(f"keys must be u32[2, B...] raw key data, got {keys.dtype}{keys.shape}")
    return keys


def fold_in(keys, data):
    """``jax.random.fold_in`` of every key ``u32[2, B...]`` with ``data`` (an
    int, or u32/i32 broadcasting against ``B...``)."""
    keys = _check(keys)
    d = jnp.asarray(data).astype(jnp.uint32)
    o1, o2 = threefry2x32(keys[0], keys[1], jnp.zeros_like(d), d)
    return jnp.stack(jnp.broadcast_arrays(o1, o2))


def split(keys, num: int = 2):
    """``jax.random.split(key, num)`` of every key: ``u32[num, 2, B...]``."""
    keys = _check(keys)
    c = jnp.arange(num, dtype=jnp.uint32).reshape((num,) + (1,) * (keys.ndim - 1))
    o1, o2 = threefry2x32(keys[0], keys[1], jnp.zeros_like(c), c)
    return jnp.stack([o1, o2], axis=1)


def bits(keys, shape=(), offset=0):
    """``jax.random.bits(key, shape)`` (u32) of every key: ``u32[*shape, B...]``.

    With ``offset`` (an int or a traced integer scalar), the elements
    ``offset ... offset + prod(shape) - 1`` of a larger draw in row-major order:
    ``bits(k, (5,), offset=5 * t)`` is row t of ``bits(k, (T, 5))``, so a loop
    can draw its step's numbers inside the step.
    """
    keys = _check(keys)
    shape = tuple(shape)
    if math.prod(shape) >= 2 ** 32:
        raise ValueError(f"shape {shape} has 2**32 or more elements")
    batch = keys.ndim - 1
    c = jnp.arange(math.prod(shape), dtype=jnp.uint32).reshape(shape + (1,) * batch)
    c = c + jnp.asarray(offset).astype(jnp.uint32)
    k1 = keys[0].reshape((1,) * len(shape) + keys.shape[1:])
    k2 = keys[1].reshape((1,) * len(shape) + keys.shape[1:])
    o1, o2 = threefry2x32(k1, k2, jnp.zeros_like(c), c)
    return o1 ^ o2


def _unit(b):
    """Uniform f32 in [0, 1) from u32 bits: 23 mantissa bits, as jax.random does."""
    f = jax.lax.bitcast_convert_type((b >> np.uint32(9)) | np.uint32(0x3F800000), jnp.float32)
    return f - jnp.float32(1.0)


def uniform(keys, shape=(), minval=0.0, maxval=1.0, offset=0):
    """``jax.random.uniform(key, shape, float32, minval, maxval)`` of every key:
    ``f32[*shape, B...]`` (``minval``/``maxval`` Python floats; ``offset`` as in
    :func:`bits`)."""
    lo, hi = np.float32(minval), np.float32(maxval)
    return jnp.maximum(lo, _unit(bits(keys, shape, offset)) * (hi - lo) + lo)


def normal(keys, shape=(), offset=0):
    """``jax.random.normal(key, shape, float32)`` of every key: ``f32[*shape, B...]``
    (``offset`` as in :func:`bits`)."""
    lo = np.nextafter(np.float32(-1.0), np.float32(0.0))
    u = uniform(keys, shape, lo, 1.0, offset)
    return np.float32(np.sqrt(2)) * jax.lax.erf_inv(u)
