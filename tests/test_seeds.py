"""Seed studies and their statistics; sweep figures."""
import numpy as np
import pytest

from fqjax.studies import seeds, stats
from fqjax.studies import sweeps as sw
from _optional import require


def test_probability_of_improvement_matches_all_pairs():
    rng = np.random.default_rng(0)
    a = np.round(rng.random(300), 1)                 # many ties
    b = np.round(rng.random(200) * 1.2, 1)
    brute = ((b[:, None] > a[None]) + 0.5 * (b[:, None] == a[None])).mean()
    p, lo, hi = stats.probability_of_improvement(a, b)
    assert p == pytest.approx(brute, abs=1e-12) and lo < p < hi
    assert stats.probability_of_improvement(a, a + 10)[0] == 1.0
    # Coverage of DeLong's interval on a known shift: P(N(0.3, 1) > N(0, 1)).
    from scipy.stats import norm
    truth = norm.cdf(0.3 / np.sqrt(2))
    hits = sum(lo <= truth <= hi for lo, hi in (
        stats.probability_of_improvement(rng.normal(size=200), rng.normal(0.3, 1, 200))[1:]
        for _ in range(200)))
    assert 0.90 <= hits / 200 <= 0.99


def test_paired_difference_and_normal_fallback():
    rng = np.random.default_rng(1)
    a = rng.random(4000)
    b = a + 0.1 + 0.01 * rng.normal(size=4000)
    d, lo, hi = stats.paired_difference_ci(a, b)
    assert lo < 0.1 < hi and hi - lo < 0.002          # pairing removes the seed noise
    with pytest.raises(ValueError, match="equal 1-D shapes"):
        stats.paired_difference_ci(a, b[:-1])
    x = rng.random(20000)
    boot = stats.bootstrap_mean_ci(x, max_bootstrap=10 ** 9)
    normal = stats.bootstrap_mean_ci(x)
    assert np.allclose(boot, normal, atol=2e-4)


def test_study_file_and_errors():
    spec = seeds.study(10, set={"blocks": 2, "nu": 5.0}, vs={"selection": "egreedy"})
    assert [p for _, p, _, _ in spec.configs] == [{"selection": "paper"},
                                                  {"selection": "egreedy"}]
    assert all(float(params.nu) == 5.0 for _, _, _, params in spec.configs)
    assert seeds.parse_assignments(["a=1", "b=2.5", "c=true", "d=x"]) == {
        "a": 1, "b": 2.5, "c": True, "d": "x"}
    with pytest.raises(sw.SweepError, match="KEY=VALUE"):
        seeds.parse_assignments(["nu"])
    with pytest.raises(sw.SweepError, match="unknown key 'bogus'"):
        seeds.study(10, vs={"bogus": 1})
    with pytest.raises(sw.SweepError, match="learners must be an int >= 2"):
        seeds.study(1)
    with pytest.raises(sw.SweepError, match="alpha = 3"):
        seeds.study(10, vs={"alpha": 3.0})


def test_seed_study_report_and_plots(tmp_path):
    require("matplotlib")
    from fqjax.studies.figures import plot
    spec = seeds.study(12, chunk=8, set={"blocks": 2, "trials_per_block": 2},
                       vs={"selection": "egreedy"})
    sw.run(spec, tmp_path)
    rep = seeds.report(tmp_path)
    assert [c["learners"] for c in rep["configs"]] == [12, 12]
    cmp = rep["comparison"]
    assert cmp["paired"] and 0 <= cmp["probability_of_improvement"]["p"] <= 1
    text = seeds.format_report(rep)
    assert "probability of improvement" in text and "histogram" in text
    paths = plot(tmp_path)
    assert {p.name for p in paths} == {"curves.png", "final_distribution.png"}
    assert all(p.stat().st_size > 1000 for p in paths)
