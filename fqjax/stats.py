"""Intervals across learners: bootstrap for means, Wilson for rates (SPEC §9).

Host-side only (NumPy/SciPy); nothing here runs under jit.
"""
from __future__ import annotations

import numpy as np


def _scipy_stats():
    try:
        import scipy.stats
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError("intervals need scipy: pip install 'fqjax[cli]'") from err
    return scipy.stats


def bootstrap_mean_ci(x, confidence: float = 0.95, n_resamples: int = 2000, seed: int = 0):
    """(mean, low, high) of ``x`` f[N, ...] over axis 0, percentile bootstrap.

    Columns whose values are all equal (or N = 1) get a zero-width interval.
    """
    x = np.asarray(x, np.float64)
    flat = x.reshape(x.shape[0], -1)
    mean = flat.mean(axis=0)
    lo, hi = mean.copy(), mean.copy()
    varying = np.ptp(flat, axis=0) > 0 if x.shape[0] > 1 else np.zeros(flat.shape[1], bool)
    if varying.any():
        res = _scipy_stats().bootstrap(
            (flat[:, varying],), np.mean, axis=0, confidence_level=confidence,
            n_resamples=n_resamples, method="percentile", rng=np.random.default_rng(seed))
        lo[varying] = res.confidence_interval.low
        hi[varying] = res.confidence_interval.high
    shape = x.shape[1:]
    return mean.reshape(shape), lo.reshape(shape), hi.reshape(shape)


def wilson_ci(successes, n, confidence: float = 0.95):
    """(rate, low, high): Wilson score interval of ``successes`` out of ``n``."""
    successes, n = int(successes), int(n)
    if n == 0:
        return float("nan"), 0.0, 1.0
    ci = _scipy_stats().binomtest(successes, n).proportion_ci(confidence, method="wilson")
    return successes / n, float(ci.low), float(ci.high)
