"""The study scripts' own arithmetic (sweeps/why_paper.py, sweeps/mode_search.py)."""
import importlib.util
from pathlib import Path

import jax
import numpy as np

import fqjax
from fqjax.core import ga
from _optional import require


def _script(name):
    path = Path(__file__).parents[1] / "sweeps" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_wheel_probabilities_match_the_ga():
    why = _script("why_paper")
    fitness = np.array([[0.1, 0.2, 0.0, 0.3, 0.4, 0.0],
                        [np.nan, -1.0, 0.5, 0.5, np.inf, 1.0],
                        [0.0] * 6], np.float32)
    p_mut = 0.1
    got = why.wheel(fitness[None], p_mut)[0]
    # By hand: the wheel over the guarded weights (NaN, -1, inf count as 0; an
    # all-zero row is uniform), then mutation to a uniform action with p_m.
    guarded = [[0.1, 0.2, 0.0, 0.3, 0.4, 0.0], [0, 0, 0.5, 0.5, 0, 1.0], [1.0] * 6]
    expected = np.array([(1 - p_mut) * np.array(r) / sum(r) + p_mut / 6 for r in guarded])
    np.testing.assert_allclose(got, expected, rtol=1e-6)
    n = 200_000
    u = jax.random.uniform(jax.random.PRNGKey(0), (3, 3, n))
    params = fqjax.default_params().replace(p_mut=p_mut)
    q = np.zeros((3, 6, n), np.float32)
    w = np.asarray(ga.select_winners(u, q, np.repeat(fitness[..., None], n, -1), params,
                                     fqjax.Config()))
    freq = np.stack([(w == k).mean(-1) for k in range(6)], -1)
    np.testing.assert_allclose(freq, expected, atol=4 * np.sqrt(0.25 / n))
    np.testing.assert_allclose(expected.sum(-1), 1.0, rtol=1e-12)


def test_rank_correlation_is_spearman():
    stats = require("scipy.stats")
    why = _script("why_paper")
    rng = np.random.default_rng(0)
    a = rng.integers(0, 4, (50, 6)).astype(float)   # ties included
    b = rng.normal(size=(50, 6))
    got = why.rank_corr(a, b)
    want = np.array([stats.spearmanr(x, y).statistic if np.ptp(x) > 0 else np.nan
                     for x, y in zip(a, b)])
    np.testing.assert_allclose(got, want, rtol=1e-12)
    assert np.isnan(why.rank_corr(np.ones((1, 6)), b[:1]))[0]


def test_factorial_variants_are_48_distinct_valid_configs():
    variants = _script("mode_search").factorial()
    assert len(variants) == len({tuple(sorted(v.items())) for v in variants}) == 48
    for v in variants:
        fqjax.Config(**v)
