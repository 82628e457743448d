"""Intervals across learners: bootstrap for means, Wilson for rates (design.md §10), and
the two-configuration comparisons of seed studies.

Host-side only (NumPy/SciPy); nothing here runs under jit.
"""
from __future__ import annotations

import numpy as np

#: Above this many learners the percentile bootstrap is replaced by the normal
#: (CLT) interval mean +- z s / sqrt(n): at n = 100,000 the two agree to 1e-5
#: (measured; ``tests/test_stats.py`` checks agreement at 20,000).
MAX_BOOTSTRAP = 10_000
_BATCH_ELEMENTS = 4_000_000      # resample indices held at once (bounds the memory: 48 MB)


def _scipy_stats():
    try:
        import scipy.stats
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError("intervals need scipy: pip install 'fqjax[cli]'") from err
    return scipy.stats


def bootstrap_means(data, n_resamples: int = 2000, seed: int = 0):
    """``f64[n_resamples, cols]``: the means of every column of ``data`` f64[N, cols]
    over ``n_resamples`` resamples of its N rows with replacement, vectorised: each
    batch of resamples draws N row indices per resample, counts them into a matrix C
    (how often each row was drawn), and its means are one matrix product
    ``C @ data / N``."""
    data = np.asarray(data, np.float64)
    n = data.shape[0]
    rng = np.random.default_rng(seed)
    batch = max(1, min(n_resamples, _BATCH_ELEMENTS // max(n, 1)))
    out = np.empty((n_resamples, data.shape[1]))
    for start in range(0, n_resamples, batch):
        b = min(batch, n_resamples - start)
        idx = rng.integers(0, n, (b, n), dtype=np.int64) + (np.arange(b) * n)[:, None]
        counts = np.bincount(idx.ravel(), minlength=b * n).reshape(b, n).astype(np.float64)
        out[start:start + b] = counts @ data / n
    return out


def bootstrap_mean_ci(x, confidence: float = 0.95, n_resamples: int = 2000, seed: int = 0,
                      max_bootstrap: int = MAX_BOOTSTRAP):
    """(mean, low, high) of ``x`` f[N, ...] over axis 0.

    Percentile bootstrap (:func:`bootstrap_means`, every column from the same
    resamples) for N <= ``max_bootstrap``, else the normal interval. Columns whose
    values are all equal (or N = 1) get a zero-width interval.
    """
    x = np.asarray(x, np.float64)
    flat = x.reshape(x.shape[0], -1)
    n = flat.shape[0]
    mean = flat.mean(axis=0)
    lo, hi = mean.copy(), mean.copy()
    varying = np.ptp(flat, axis=0) > 0 if n > 1 else np.zeros(flat.shape[1], bool)
    if varying.any() and n > max_bootstrap:
        st = _scipy_stats()
        half = st.norm.ppf(0.5 + confidence / 2) * flat[:, varying].std(axis=0, ddof=1) \
            / np.sqrt(n)
        lo[varying], hi[varying] = mean[varying] - half, mean[varying] + half
    elif varying.any():
        means = bootstrap_means(flat[:, varying], n_resamples, seed)
        tail = 100 * (1 - confidence) / 2
        lo[varying], hi[varying] = np.percentile(means, [tail, 100 - tail], axis=0)
    shape = x.shape[1:]
    return mean.reshape(shape), lo.reshape(shape), hi.reshape(shape)


def wilson_ci(successes, n, confidence: float = 0.95):
    """(rate, low, high): Wilson score interval of ``successes`` out of ``n``."""
    successes, n = int(successes), int(n)
    if n == 0:
        return float("nan"), 0.0, 1.0
    ci = _scipy_stats().binomtest(successes, n).proportion_ci(confidence, method="wilson")
    return successes / n, float(ci.low), float(ci.high)


def paired_difference_ci(a, b, confidence: float = 0.95, **kw):
    """(mean of b - a, low, high) for paired samples (the same seeds in both
    configurations: common random numbers), by :func:`bootstrap_mean_ci`."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"paired samples need equal 1-D shapes, got {a.shape} and {b.shape}")
    mean, lo, hi = bootstrap_mean_ci(b - a, confidence, **kw)
    return float(mean), float(lo), float(hi)


def probability_of_improvement(a, b, confidence: float = 0.95):
    """(P(B > A), low, high): the probability that a random learner of B ends
    above a random learner of A (ties count one half; the Mann-Whitney U / nm,
    as in Agarwal et al. 2021), with DeLong's normal interval. The interval
    treats the samples as independent; with common random numbers it is
    conservative when the pairs are positively correlated."""
    a, b = np.sort(np.asarray(a, np.float64)), np.sort(np.asarray(b, np.float64))
    if a.size < 2 or b.size < 2:
        raise ValueError("probability_of_improvement needs at least 2 learners per side")
    # Placement values: for each b, the share of a below it (+ half the ties); and back.
    v_b = (np.searchsorted(a, b, "left") + np.searchsorted(a, b, "right")) / (2 * a.size)
    v_a = 1 - (np.searchsorted(b, a, "left") + np.searchsorted(b, a, "right")) / (2 * b.size)
    p = float(v_b.mean())
    se = np.sqrt(v_b.var(ddof=1) / b.size + v_a.var(ddof=1) / a.size)
    half = float(_scipy_stats().norm.ppf(0.5 + confidence / 2) * se)
    return p, max(0.0, p - half), min(1.0, p + half)
