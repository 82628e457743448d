"""fqjax.core.rng draws exactly jax.random's bits, for batches of learner-last keys."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fqjax.core import rng


def keys(n=40, seed=3):
    return jax.vmap(jax.random.fold_in, in_axes=(None, 0))(jax.random.PRNGKey(seed),
                                                           jnp.arange(n))


def per_key(fn, ks):
    """fn applied to each key, learner axis moved last."""
    return np.moveaxis(np.asarray(jax.vmap(fn)(ks)), 0, -1)


def same_bits(a, b):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and a.dtype == b.dtype
    np.testing.assert_array_equal(a.view(np.uint32), b.view(np.uint32))


@pytest.mark.parametrize("seed", [0, 3, 2 ** 31 - 1])
def test_key_operations_match_jax_random(seed):
    ks = keys(seed=seed)
    same_bits(rng.fold_in(ks.T, 7), per_key(lambda k: jax.random.fold_in(k, 7), ks))
    data = jnp.arange(ks.shape[0]) * 977
    same_bits(rng.fold_in(ks.T, data), np.asarray(jax.vmap(jax.random.fold_in)(ks, data)).T)
    same_bits(rng.split(ks.T, 3), per_key(lambda k: jax.random.split(k, 3), ks))


@pytest.mark.parametrize("shape", [(), (3,), (3, 27), (100, 5)])
def test_draws_match_jax_random(shape):
    ks = keys()
    same_bits(rng.bits(ks.T, shape), per_key(lambda k: jax.random.bits(k, shape), ks))
    same_bits(rng.uniform(ks.T, shape), per_key(lambda k: jax.random.uniform(k, shape), ks))
    same_bits(jax.jit(rng.normal, static_argnums=1)(ks.T, shape),
              per_key(lambda k: jax.random.normal(k, shape), ks))


def test_single_key_and_2d_batches():
    k = jax.random.PRNGKey(11)
    same_bits(rng.normal(k, (4, 5)), jax.random.normal(k, (4, 5)))
    ks = keys(12).reshape(3, 4, 2)
    got = rng.uniform(jnp.moveaxis(ks, -1, 0), (6,))
    want = np.moveaxis(np.asarray(jax.vmap(jax.vmap(lambda k: jax.random.uniform(k, (6,))))(ks)),
                       -1, 0)
    same_bits(got, want)


def test_offset_draws_rows_of_a_larger_draw():
    ks = keys().T
    full = np.asarray(rng.normal(ks, (100, 5)))
    row = jax.jit(lambda k, t: rng.normal(k, (5,), offset=5 * t))
    for t in (0, 1, 37, 99):
        same_bits(row(ks, t), full[t])


def test_bad_keys_raise():
    with pytest.raises(ValueError, match="u32"):
        rng.bits(jnp.zeros((3, 4), jnp.uint32), (2,))
    with pytest.raises(ValueError, match="u32"):
        rng.bits(jnp.zeros((2, 4), jnp.int32), (2,))
