"""Intervals across learners."""
import numpy as np

from fqjax.studies.stats import bootstrap_mean_ci, wilson_ci


def test_bootstrap_ci_covers_the_mean_and_shrinks_with_n():
    rng = np.random.default_rng(1)
    for shape in [(400,), (400, 3)]:
        x = rng.normal(0.5, 0.1, shape)
        mean, lo, hi = bootstrap_mean_ci(x)
        assert np.all(lo < mean) and np.all(mean < hi)
        assert np.all(hi - lo < 0.05) and np.all(hi - lo > 0.005)   # ~ 4 * 0.1 / sqrt(400)
        assert np.shape(mean) == shape[1:]


def test_bootstrap_ci_degenerate_columns():
    x = np.zeros((50, 2))
    x[:, 1] = np.linspace(0, 1, 50)
    mean, lo, hi = bootstrap_mean_ci(x)
    assert lo[0] == hi[0] == mean[0] == 0.0
    assert lo[1] < mean[1] < hi[1]
    m1, l1, h1 = bootstrap_mean_ci(np.array([0.3]))   # one learner
    assert float(m1) == float(l1) == float(h1) == 0.3


def test_wilson_ci():
    rate, lo, hi = wilson_ci(80, 100)
    assert rate == 0.8 and abs(lo - 0.7112) < 1e-3 and abs(hi - 0.8666) < 1e-3
    assert wilson_ci(0, 10)[1] == 0.0


def test_vectorised_bootstrap_agrees_with_scipys():
    """The same percentile interval as scipy.stats.bootstrap, up to Monte Carlo error
    (bounds within 10% of the interval's width), on skewed and binary columns."""
    from scipy.stats import bootstrap
    rng = np.random.default_rng(3)
    x = np.stack([rng.exponential(0.2, 3000), (rng.random(3000) < 0.1).astype(float)], 1)
    mean, lo, hi = bootstrap_mean_ci(x, n_resamples=4000)
    ref = bootstrap((x,), np.mean, axis=0, n_resamples=4000, method="percentile",
                    rng=np.random.default_rng(0)).confidence_interval
    width = ref.high - ref.low
    np.testing.assert_allclose(lo, ref.low, atol=0.1 * width.max())
    np.testing.assert_allclose(hi, ref.high, atol=0.1 * width.max())
    np.testing.assert_allclose(mean, x.mean(0))
