"""envs.trig: vectorisable sin, cos and atan2 against float64 NumPy."""
import jax
import numpy as np

from fqjax_envs import trig


def test_sincos_accuracy():
    x = np.linspace(-100, 100, 400_001).astype(np.float32)
    s, c = (np.asarray(v, np.float64) for v in jax.jit(trig.sincos)(x))
    x64 = x.astype(np.float64)
    assert np.max(np.abs(s - np.sin(x64))) < 1.2e-7
    assert np.max(np.abs(c - np.cos(x64))) < 1.2e-7
    # Relative error: at most 2 float32 ulps where the value is not tiny.
    for got, want in ((s, np.sin(x64)), (c, np.cos(x64))):
        m = np.abs(want) > 1e-3
        ulp = np.spacing(np.abs(want[m]).astype(np.float32)).astype(np.float64)
        assert np.max(np.abs(got[m] - want[m]) / ulp) <= 2.0


def test_atan2_accuracy_and_special_values():
    r = np.random.default_rng(0)
    mag = lambda n: 10 ** r.uniform(-4, 4, n)  # noqa: E731
    y = (r.normal(size=500_000) * mag(500_000)).astype(np.float32)
    x = (r.normal(size=500_000) * mag(500_000)).astype(np.float32)
    got = np.asarray(jax.jit(trig.atan2)(y, x), np.float64)
    assert np.max(np.abs(got - np.arctan2(y.astype(np.float64), x.astype(np.float64)))) < 3e-7
    # On the axes (and at 0, with the sign of zero) exactly the float32 of the answer.
    sy = np.array([0, -0.0, 1, -1, 0, -0.0, 3, np.nan], np.float32)
    sx = np.array([0, 0, 0, 0, -1, -1, 0, 1], np.float32)
    np.testing.assert_array_equal(np.asarray(trig.atan2(sy, sx)),
                                  np.arctan2(sy.astype(np.float64), sx).astype(np.float32))
    # On the diagonals within one float32 ulp of the true value.
    dy, dx = np.array([1, -1, 2, -2], np.float32), np.array([1, 1, -2, -2], np.float32)
    want = np.arctan2(dy.astype(np.float64), dx)
    ulp = np.spacing(np.abs(want).astype(np.float32))
    assert np.all(np.abs(np.asarray(trig.atan2(dy, dx), np.float64) - want) <= ulp)


def test_sincos_of_non_finite_is_nan():
    s, c = trig.sincos(np.array([np.nan, np.inf, -np.inf], np.float32))
    assert np.isnan(np.asarray(s)).all() and np.isnan(np.asarray(c)).all()
