"""Each equation on hand-computed cases."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fqjax
from fqjax.core import fcs, ga, sarsa
from fqjax.core.fitness import update_fitness
from fqjax.core.fuzzy import memberships

DEG = math.pi / 180
WIDE = ((20.0, 60.0, 120.0), (-60 * DEG, 0.0, 60 * DEG), (-60 * DEG, 0.0, 60 * DEG))


def test_triangle_partition_values():
    c = (20.0, 60.0, 120.0)
    np.testing.assert_allclose(memberships(0.0, c), [1, 0, 0])      # left shoulder
    np.testing.assert_allclose(memberships(20.0, c), [1, 0, 0])
    np.testing.assert_allclose(memberships(30.0, c), [0.75, 0.25, 0])
    np.testing.assert_allclose(memberships(60.0, c), [0, 1, 0])
    np.testing.assert_allclose(memberships(90.0, c), [0, 0.5, 0.5])
    np.testing.assert_allclose(memberships(500.0, c), [0, 0, 1])    # right shoulder


def test_trapezoid_and_gaussian_are_strong_partitions():
    c = (-1.0, 0.0, 1.0)
    np.testing.assert_allclose(memberships(-0.9, c, "trapezoid", 0.2), [1, 0, 0])
    np.testing.assert_allclose(memberships(-0.5, c, "trapezoid", 0.2), [0.5, 0.5, 0],
                               atol=1e-6)
    for x in np.linspace(-3, 3, 31):
        for shape in ("triangle", "trapezoid", "gaussian"):
            mu = np.asarray(memberships(x, c, shape))
            assert mu.min() >= 0 and abs(mu.sum() - 1) < 1e-6, (shape, x, mu)


def test_firing_strengths_product_and_order():
    config = fqjax.Config(centers=WIDE)
    # d = 40 (NEAR .5, MEDIUM .5), theta_b = 0 (AHEAD), theta_g = 30 deg (AHEAD .5, LEFT .5).
    phi = np.asarray(fqjax.firing_strengths(jnp.array([40.0, 0.0, 30 * DEG]), config))
    want = np.zeros(27)
    for i_d, md in ((0, 0.5), (1, 0.5)):
        for i_g, mg in ((1, 0.5), (2, 0.5)):
            want[9 * i_d + 3 * 1 + i_g] = md * mg
    np.testing.assert_allclose(phi, want, atol=1e-6)
    assert abs(phi.sum() - 1) < 1e-6


def test_firing_strengths_min_tnorm_normalised():
    config = fqjax.Config(tnorm="min", centers=WIDE)
    phi = np.asarray(fqjax.firing_strengths(jnp.array([40.0, 0.0, 30 * DEG]), config))
    # the four active rules each have min(.5, 1, .5) = .5, normalised to .25.
    assert sorted(phi[phi > 0].round(6)) == [0.25] * 4


def test_vote_max_blend_and_q_value():
    phi = jnp.array([0.6, 0.3, 0.1])
    winners = jnp.array([2, 1, 1])
    onehot = jax.nn.one_hot(winners, 6)
    assert int(fcs.vote(phi, onehot)) == 2       # 0.6 for command 2 against 0.4 for 1
    phi_tie = jnp.array([0.5, 0.25, 0.25])
    assert int(fcs.vote(phi_tie, onehot)) == 1   # ties go to the lowest command index
    assert int(fcs.max_rule(phi, winners)) == 2
    v, w = fcs.blend(phi, onehot, jnp.arange(6.0), jnp.arange(6.0) * 10)
    assert float(v) == pytest.approx(0.6 * 2 + 0.4 * 1)
    assert float(w) == pytest.approx(16.0)
    q = jnp.arange(18.0).reshape(3, 6)
    q_w = fcs.winner_values(q, onehot)
    np.testing.assert_allclose(q_w, [2, 7, 13])
    assert float(fcs.q_value(phi, q_w)) == pytest.approx(0.6 * 2 + 0.3 * 7 + 0.1 * 13)  # Eq. (3)


def test_td_step_terminal_and_truncation():
    # Eq. (12): terminal -> no bootstrap; a truncated (non-terminal) step bootstraps.
    assert float(sarsa.td_step(1.0, 0.5, 2.0, True, 0.1, 0.9)) == pytest.approx(0.1 * (1 - 0.5))
    assert float(sarsa.td_step(1.0, 0.5, 2.0, False, 0.1, 0.9)) == pytest.approx(
        0.1 * (1 + 0.9 * 2 - 0.5))


def test_replacing_traces_and_q_update():
    e = jnp.array([[0.4, 0.2], [0.0, 1.0]])
    phi = jnp.array([0.7, 0.0])
    mask = jnp.array([[False, True], [False, False]])   # rule 0 active, winner 1
    e2 = sarsa.replace_traces(e, phi[:, None], mask, 0.9, 0.5)  # Eq. (6)
    np.testing.assert_allclose(e2, [[0.4 * 0.45, 0.7], [0.0, 0.45]], rtol=1e-6)
    q2 = sarsa.update_q(jnp.ones((2, 2)), e2, 0.2, 0.5, 100.0)  # Eq. (7)
    np.testing.assert_allclose(q2, 1 + 0.5 * 0.2 * np.asarray(e2), rtol=1e-6)
    assert float(sarsa.update_q(jnp.array(99.0), 1.0, 10.0, 1.0, 100.0)) == 100.0  # guard
    assert float(sarsa.gradient_share(0.2, 0.25)) == pytest.approx(0.05)  # Eq. (5)


def test_accuracy_equation_9():
    p = fqjax.default_params().replace(eta=2.0, nu=3.0, dq0=0.01)
    assert float(fqjax.accuracy(0.005, p)) == pytest.approx(2.0)            # x <= dq0
    assert float(fqjax.accuracy(0.01, p)) == pytest.approx(2.0)
    assert float(fqjax.accuracy(0.11, p)) == pytest.approx(2 * math.exp(-3 * 0.1), rel=1e-6)
    assert float(fqjax.accuracy(0.04, p, "power")) == pytest.approx(2 * 4 ** -3, rel=1e-5)
    assert float(fqjax.accuracy(-0.5, p)) == pytest.approx(2.0)             # signed: negative ok
    kappa = fqjax.accuracy(jnp.array([0.0, 1e30, jnp.inf]), p)
    assert np.all(np.isfinite(np.asarray(kappa))) and np.all(np.asarray(kappa) >= 0)


def test_fitness_equation_10():
    assert float(update_fitness(0.5, 1.0, 0.2)) == pytest.approx(0.6)


def test_roulette_distribution_and_guards():
    u = jnp.linspace(0, 1, 10000, endpoint=False)
    w = jnp.array([1.0, 0.0, 3.0, 0.0])
    wheel = lambda x, weights: ga.roulette(x[None], weights[None])[0]  # one rule  # noqa: E731
    idx = np.asarray(jax.vmap(lambda x: wheel(x, w))(u))
    counts = np.bincount(idx, minlength=4) / len(idx)
    np.testing.assert_allclose(counts, [0.25, 0, 0.75, 0], atol=1e-3)
    bad = jnp.array([jnp.nan, -1.0, jnp.inf, 2.0])   # only the finite positive one
    assert set(np.asarray(jax.vmap(lambda x: wheel(x, bad))(u)).tolist()) == {3}
    zero = jnp.zeros(4)                                # all zero -> uniform
    counts = np.bincount(np.asarray(jax.vmap(lambda x: wheel(x, zero))(u)), minlength=4)
    np.testing.assert_allclose(counts / len(u), 0.25, atol=1e-3)
    assert int(wheel(jnp.float32(1 - 2 ** -24), w)) == 2   # never past the last positive


def test_roulette_with_weights_near_float32_max():
    """Fitness may be as large as eta (up to float32's max): the wheel still picks only
    positive-weight individuals, in proportion (its running sum would overflow to inf;
    without the clamp to the last positive weight the index falls off the row)."""
    big = np.float32(np.finfo(np.float32).max / 2)
    w = jnp.array([0.0, big, big, 0.0, big / 2, 0.0])
    u = jnp.concatenate([jnp.array([0.0, 1 - 2 ** -24]), jnp.linspace(0, 1, 4000, endpoint=False)])
    idx = np.asarray(jax.vmap(lambda x: ga.roulette(x[None], w[None])[0])(u))
    assert set(idx.tolist()) <= {1, 2, 4}
    counts = np.bincount(idx[2:], minlength=6) / 4000
    np.testing.assert_allclose(counts, [0, 0.4, 0.4, 0, 0.2, 0], atol=2e-3)


def test_mutation_and_egreedy():
    winners = jnp.array([0, 1, 2])
    out = ga.mutate(jnp.array([0.05, 0.5, 0.09]), jnp.array([0.99, 0.0, 0.5]), winners, 0.1, 6)
    np.testing.assert_array_equal(out, [5, 1, 3])
    config = fqjax.Config(selection="egreedy")
    q = jnp.array([[0.0, 2.0, 1.0], [3.0, 3.0, 0.0]])
    p = fqjax.default_params().replace(epsilon=0.0)
    np.testing.assert_array_equal(
        ga.select_winners(ga.draw_uniforms(jax.random.PRNGKey(0), 2), q, jnp.ones_like(q), p,
                          config), [1, 0])


def test_xcs_weights():
    f = jnp.array([[1.0, 0.5, 0.5]])
    q = jnp.array([[0.0, 1.0, 3.0]])
    np.testing.assert_allclose(ga.xcs_weights(f, q, 0.1), [[0.1, 0.55, 1.55]], rtol=1e-6)
