"""The population trainer: shapes, jit/vmap behaviour, determinism, validation."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fqjax
import fqjax_envs
from fqjax_envs import ChaseBall
from fqjax.learner.state import init
from fqjax.learner.trial import run_trial
from fqjax.population.programs import programs as _programs

CFG = fqjax.Config(blocks=2, trials_per_block=3)


@pytest.fixture(scope="module")
def result():
    return fqjax.train(0, CFG, num_learners=7)


def test_result_shapes_and_dtypes(result):
    n, trials, rules = 7, CFG.num_trials, CFG.num_rules
    assert result.payoff.shape == (n, trials) and result.payoff.dtype == np.float32
    assert result.success.shape == (n, trials) and result.success.dtype == bool
    assert result.steps.shape == (n, trials) and result.steps.dtype == np.int32
    assert result.best_fcs.shape == (n, rules) and result.best_fcs.dtype == np.int32
    assert result.state.q.shape == (n, rules, 6)
    assert np.all((result.payoff >= 0) & (result.payoff <= 1))
    assert np.all((result.steps >= 1) & (result.steps <= 100))
    assert np.all((result.best_fcs >= 0) & (result.best_fcs < 6))
    assert result.state.winners.shape == (n, rules) and result.state.winners.dtype == np.uint8
    assert np.all(result.state.winners < 6)


def test_paper_protocol_state_fits_2_kb_per_learner():
    """Issue 5's target: q, dq, f f32[27, 6], winners u8[27], fire counts u16[27]."""
    from fqjax.learner.state import fired_dtype
    config = fqjax.Config()
    state = init(jax.random.PRNGKey(0), fqjax.default_params(), config,
                 fired_dtype(config.num_trials * ChaseBall().max_steps))
    assert sum(x.nbytes for x in jax.tree.leaves(state)) == 2025 <= 2048


def test_best_fcs_is_a_best_trial_of_the_last_block(result):
    last = result.payoff[:, -CFG.trials_per_block:]
    np.testing.assert_array_equal(result.best_payoff, last.max(axis=1))


def test_learner_independent_of_batch_size(result):
    """Learner i's results are bit-identical whatever N (1, 7, 64) and order."""
    one = fqjax.train(0, CFG, num_learners=1, learner_ids=[4])
    many = fqjax.train(0, CFG, num_learners=64)
    for other, i in ((one, 0), (many, 4)):
        for name in ("payoff", "success", "steps", "best_fcs"):
            np.testing.assert_array_equal(getattr(other, name)[i], getattr(result, name)[4])
        for a, b in zip(jax.tree.leaves(other.state), jax.tree.leaves(result.state)):
            np.testing.assert_array_equal(a[i], b[4])
    perm = np.array([6, 2, 0, 5, 1, 4, 3])
    shuffled = fqjax.train(0, CFG, num_learners=7, learner_ids=perm)
    np.testing.assert_array_equal(shuffled.payoff, result.payoff[perm])
    np.testing.assert_array_equal(shuffled.state.fitness, result.state.fitness[perm])


def test_same_seed_same_result_and_other_seed_differs(result):
    again = fqjax.train(0, CFG, num_learners=7)
    np.testing.assert_array_equal(again.payoff, result.payoff)
    np.testing.assert_array_equal(again.state.q, result.state.q)
    other = fqjax.train(1, CFG, num_learners=7)
    assert not np.array_equal(other.payoff, result.payoff)


def test_no_recompilation_on_second_call(result):
    _, block_all = _programs(CFG, ChaseBall())
    before = block_all._cache_size()
    fqjax.train(3, CFG, fqjax.default_params().replace(alpha=0.3), num_learners=7)
    assert block_all._cache_size() == before


def test_vmap_over_params_equals_loop():
    alphas = np.array([0.05, 0.2, 0.5], np.float32)
    nus = np.array([1.0, 20.0, 200.0], np.float32)
    params = fqjax.default_params().replace(alpha=alphas, nu=nus)
    batch = fqjax.train(0, CFG, params, num_learners=3)
    for i in range(3):
        single = fqjax.train(0, CFG, fqjax.default_params().replace(alpha=float(alphas[i]),
                                                                   nu=float(nus[i])),
                             num_learners=1, learner_ids=[i])
        np.testing.assert_array_equal(single.payoff[0], batch.payoff[i])
        np.testing.assert_array_equal(single.state.q[0], batch.state.q[i])


def test_env_params_batched_too():
    fov = np.array([0.3, 0.5], np.float32)
    p = fqjax.default_params()
    p = p.replace(env=p.env.replace(fov=fov, camera=np.array([True, False])))
    r = fqjax.train(0, CFG, p, num_learners=2)
    assert r.params.env.fov.shape == (2,) and r.params.env.camera.dtype == bool


def test_state_tree_shapes_dtypes_unchanged_by_a_trial():
    config, env = fqjax.Config(), ChaseBall()
    params = fqjax.default_params()
    state = init(jax.random.PRNGKey(0), params, config)
    trial = jax.jit(run_trial, static_argnums=(4, 5))
    new, _ = trial(jax.random.PRNGKey(1), state, jnp.array(env.test_poses[0]), params, config, env)
    assert jax.tree.structure(new) == jax.tree.structure(state)
    for a, b in zip(jax.tree.leaves(new), jax.tree.leaves(state)):
        assert a.shape == b.shape and a.dtype == b.dtype


@pytest.mark.parametrize("fn", ["jit", "vmap"])
def test_core_functions_jit_and_vmap(fn):
    config = fqjax.Config()
    obs = jnp.array([[40.0, 0.1, -0.3], [150.0, 1.0, 2.0], [10.0, -2.0, 0.0]])
    plain = np.stack([np.asarray(fqjax.firing_strengths(o, config)) for o in obs])
    if fn == "jit":
        f = jax.jit(fqjax.firing_strengths, static_argnums=1)
        got = np.stack([np.asarray(f(o, config)) for o in obs])
    else:
        got = np.asarray(jax.vmap(lambda o: fqjax.firing_strengths(o, config))(obs))
    np.testing.assert_allclose(got, plain, rtol=1e-6)
    p = fqjax.default_params()
    x = jnp.array([0.0, 1e-3, 0.5])
    kap = jax.jit(fqjax.accuracy)(x, p) if fn == "jit" else jax.vmap(
        lambda v: fqjax.accuracy(v, p))(x)
    np.testing.assert_allclose(kap, [float(fqjax.accuracy(v, p)) for v in x], rtol=1e-6)


@pytest.mark.parametrize("extra", [{"best": "retest"}, {"start": "random"},
                                   {"selection": "egreedy", "ga_period": "step"}])
def test_protocol_options_run(extra):
    r = fqjax.train(0, CFG.replace(**extra), num_learners=3)
    assert np.all(np.isfinite(r.state.q)) and np.all(np.isfinite(r.state.fitness))
    assert r.best_fcs.shape == (3, 27)


def test_rollout_and_test_fcs(result):
    roll = fqjax.rollout(ChaseBall(), result.best_fcs[0], (50.0, 110.0, -0.52))
    assert roll.poses.shape == (101, 3) and roll.commands.shape == (100,)
    assert int(roll.steps) == int(np.asarray(roll.alive).sum())
    pay, suc = fqjax.test_fcs(result)
    assert pay.shape == (7, 2) and suc.shape == (7, 2)
    with pytest.raises(ValueError, match="shape"):
        fqjax.rollout(ChaseBall(), np.zeros(5, np.int32), (50.0, 110.0, 0.0))


def test_evaluate_tests_the_given_fcs_from_every_test_start(result):
    """``evaluate(result, fcs)``'s run j of learner i is ``rollout(result, i, index=j)``
    of that FCS: chase-ball's two test starts, learner i's test keys.

    Catches: evaluate testing ``best_fcs`` whatever fcs it is given; every test run
    starting from test start 0."""
    import dataclasses
    other = np.roll(result.best_fcs, 1, axis=0)
    other[:, :5] = np.arange(5) % 6                   # an FCS no learner found
    pay, suc = fqjax.evaluate(result, other)
    mixed = dataclasses.replace(result, best_fcs=other)
    runs = [[fqjax.rollout(mixed, i, index=j) for j in (0, 1)] for i in range(7)]
    np.testing.assert_array_equal(pay, [[float(r.payoff) for r in row] for row in runs])
    np.testing.assert_array_equal(suc, [[bool(r.success) for r in row] for row in runs])
    assert not np.array_equal(pay[:, 0], pay[:, 1])     # the two starts tell apart
    assert not np.array_equal(runs[0][0].poses[0], runs[0][1].poses[0])


def test_best_trial_ties_go_to_the_latest_trial():
    """The best-FCS pick (``best="payoff"`` and the re-test's score) breaks ties
    towards the latest trial, in NumPy and in JAX."""
    from fqjax.learner.protocol import best_trial
    score = np.array([[0.5, 0.7, 0.7, 0.1], [0.2, 0.2, 0.2, 0.2], [0.9, 0.1, 0.3, 0.3]],
                     np.float32)
    expect = [2, 3, 0]
    np.testing.assert_array_equal(best_trial(score), expect)
    np.testing.assert_array_equal(np.asarray(best_trial(jnp.asarray(score))), expect)


@pytest.mark.parametrize("change, match", [
    ({"alpha": 1.5}, r"params.alpha = 1.5 is outside its range \(0.0, 1.0\]"),
    ({"gamma": np.nan}, r"params.gamma = nan is not finite"),
    ({"p_mut": -0.1}, r"params.p_mut"),
    ({"chi": np.ones(4)}, r"params.chi must be a scalar or have shape \(3,\)"),
    ({"nu": "x"}, r"params.nu must be numeric"),
])
def test_bad_params_rejected_before_compiling(change, match):
    with pytest.raises((ValueError, TypeError), match=match):
        fqjax.train(0, CFG, fqjax.default_params().replace(**change), num_learners=3)


@pytest.mark.parametrize("kwargs, match", [
    ({"selection": "greedy"}, "Config.selection must be one of"),
    ({"centers": ((20.0, 10.0, 30.0), (0.0, 1.0), (0.0, 1.0))}, "strictly ascending"),
    ({"blocks": 0}, "Config.blocks must be a positive int"),
    ({"credit": "action_set", "inference": "blend"}, "action_set"),
])
def test_bad_config_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        fqjax.Config(**kwargs)


def test_bad_train_arguments():
    with pytest.raises(ValueError, match="num_learners"):
        fqjax.train(0, CFG, num_learners=0)
    with pytest.raises(ValueError, match="learner_ids"):
        fqjax.train(0, CFG, num_learners=2, learner_ids=[1, -1])
    with pytest.raises(ValueError, match="start schedule"):
        fqjax.train(0, CFG, num_learners=1, env=ChaseBall(start="random"))


def test_env_params_of_the_env_object_are_honoured():
    """ChaseBall(params=...) with default learner params trains on those numbers."""
    env = ChaseBall(params=fqjax_envs.EnvParams(fov=0.2))
    r = fqjax.train(0, CFG, num_learners=2, env=env)
    np.testing.assert_allclose(r.params.env.fov, [0.2, 0.2])
    assert r.env is env


def chase_fcs(config):
    """A hand-written FCS: ball LEFT -> LEFT_TURN, AHEAD -> MOVE_FORWARD, RIGHT -> RIGHT_TURN."""
    n_d, n_b, n_g = (len(c) for c in config.centers)
    by_ball_set = {0: 4, 1: 0, 2: 3}   # sets ascending: RIGHT, AHEAD, LEFT
    return np.array([by_ball_set[(m // n_g) % n_b] for m in range(n_d * n_b * n_g)], np.int32)


def test_default_partitions_can_express_chase_ball():
    """The default FCS structure can solve the task: a hand-written chase FCS gets
    behind the ball from both test poses in (nearly) every noisy rollout. (With the
    first-draft +-60 deg angle centres it succeeded in 0 of 200: the fuzzy vote
    switches from turning to forward at half the centre, 30 deg, outside the 20 deg
    behind-the-ball cone.)"""
    from fqjax.learner.rollout import play
    config, env = fqjax.Config(), ChaseBall()
    params = fqjax.default_params()
    w = jnp.asarray(chase_fcs(config))
    test = jax.jit(jax.vmap(lambda k, pose: play(k, w, pose, params, config, env),
                            in_axes=(0, None)))
    for i, pose in enumerate(env.test_poses):
        r = test(jax.random.split(jax.random.PRNGKey(i), 100), jnp.asarray(pose))
        assert np.mean(r.success) >= 0.95, (i, np.mean(r.success))


def test_results_identical_across_device_counts(tmp_path):
    """Bit-identical results with 1 device and with 4 forced CPU devices (N = 7,
    so the learners are padded to a multiple of 4)."""
    import subprocess
    import sys
    import textwrap
    out = tmp_path / "four.npz"
    code = textwrap.dedent(f"""
        import os
        os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
        import jax, numpy as np, fqjax
        assert len(jax.devices()) == 4
        r = fqjax.train(0, fqjax.Config(blocks=2, trials_per_block=3), num_learners=7)
        np.savez({str(out)!r}, payoff=r.payoff, q=r.state.q, f=r.state.fitness, w=r.best_fcs)
    """)
    subprocess.run([sys.executable, "-c", code], check=True)
    one = fqjax.train(0, CFG, num_learners=7, devices=jax.devices()[:1])
    four = np.load(out)
    np.testing.assert_array_equal(four["payoff"], one.payoff)
    np.testing.assert_array_equal(four["q"], one.state.q)
    np.testing.assert_array_equal(four["f"], one.state.fitness)
    np.testing.assert_array_equal(four["w"], one.best_fcs)


def test_results_identical_across_chunk_sizes(result):
    """Chunks of 3 learners (3 chunks, the last padded) give the same bits as one."""
    chunked = fqjax.train(0, CFG, num_learners=7, chunk_size=3)
    for name in ("payoff", "success", "steps", "best_fcs", "best_payoff"):
        np.testing.assert_array_equal(getattr(chunked, name), getattr(result, name))
    for a, b in zip(jax.tree.leaves(chunked.state), jax.tree.leaves(result.state)):
        np.testing.assert_array_equal(a, b)


@pytest.mark.slow   # 20 s: 256 learners, for the statistics; the default suite checks the
# re-test's keys exactly (tests/test_honoured.py::test_best_retest_scores_are_its_own_reruns)
def test_retest_choice_does_not_see_the_final_tests_noise():
    """best="retest" picks among the last block's FCSs on runs of its own stream, so
    the FCSs it picks pass the final test (runs 0, 1) as often as a re-test from the
    same poses on fresh noise (runs 2, 3): the paired difference is within its
    sampling noise. (With the re-test on the final test's own keys this setup gave
    95% against 71%.)"""
    config = fqjax.Config(selection="egreedy", credit="action_set", best="retest")
    params = fqjax.default_params().replace(epsilon=0.2, alpha=0.1)
    r = fqjax.train(777, config, params, num_learners=256)
    _, final = fqjax.evaluate(r)
    _, fresh = fqjax.evaluate(r, first_run=2)
    d = final.all(axis=1).astype(float) - fresh.all(axis=1)
    se = d.std(ddof=1) / np.sqrt(d.size)
    assert final.all(axis=1).mean() > 0.3          # it learned: the comparison means something
    assert abs(d.mean()) <= 4 * se + 1e-9, (final.all(axis=1).mean(), fresh.all(axis=1).mean())


@pytest.mark.slow   # 15 s: two programs for this test alone; the default suite's parity
# cases signed_average and power_average check dq_estimate="average" step by step
# against the NumPy reference (tests/test_parity.py)
def test_dq_estimate_average_changes_the_model():
    """With dq_estimate="average" accuracy is computed from the averaged error, so
    fitness (and what the GA does with it) differs from "latest"."""
    base = fqjax.Config(blocks=1, trials_per_block=3, accuracy="power")
    p = fqjax.default_params().replace(nu=5.0, dq0=1e-3)
    latest = fqjax.train(0, base, p, num_learners=4)
    average = fqjax.train(0, base.replace(dq_estimate="average"), p, num_learners=4)
    assert not np.array_equal(latest.state.fitness, average.state.fitness)
    assert np.all(average.state.dq >= 0)          # the mean of |share|
