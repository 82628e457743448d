"""Every input is honoured or refused (before compiling, naming the field), and the
checks an audit found missing: the best FCS is the best trial's, something learns,
per-learner environment numbers reach their learner."""
import json

import jax
import numpy as np
import pytest

import fqjax
from fqjax.portable import deploy, rules
from fqjax_envs import ChaseBall, EnvParams

CFG = fqjax.Config(blocks=2, trials_per_block=3)


def test_env_constructor_refuses_unknown_keywords():
    with pytest.raises(TypeError, match="max_step"):
        ChaseBall(max_step=200)
    with pytest.raises(TypeError, match="params must be EnvParams"):
        ChaseBall(params={"fov": 0.3})


def test_seed_study_refuses_a_comparison_with_itself():
    with pytest.raises(fqjax.SweepError, match="changes nothing"):
        fqjax.seed_study(16, vs={"selection": "paper"})
    with pytest.raises(fqjax.SweepError, match="changes nothing"):
        fqjax.seed_study(16, set={"nu": 5.0}, vs={"nu": 5})


@pytest.mark.parametrize("field, value, match", [
    ("dt", True, r"params.env.dt must be a number, got the bool True"),
    ("camera", 1.0, r"params.env.camera must be a bool"),
    ("ball_x", 1e6, r"params.env.ball_x = 1000000.0 is off the pitch"),
    ("goal_y", -1.0, r"params.env.goal_y = -1.0 is off the pitch"),
    ("d_near", 0.0, r"params.env.d_near = 0.0 is outside its range \(0, inf\)"),
    ("fov", 4.0, r"params.env.fov = 4.0 is outside its range \(0, 3.14159\]"),
    ("v_forward", -1.0, r"params.env.v_forward = -1.0 is outside"),
    ("field_height", 100.0, r"params.env.ball_y = 125.0 is off the pitch"),
])
def test_env_numbers_are_range_checked_before_compiling(field, value, match):
    p = fqjax.default_params()
    with pytest.raises((ValueError, TypeError), match=match):
        fqjax.train(0, CFG, p.replace(env=p.env.replace(**{field: value})), 2)


def test_result_records_its_env_and_tests_on_it(tmp_path):
    """A run on ChaseBall(max_steps=50) with other partitions is tested, rolled out and
    saved with that env and those partitions, not the defaults."""
    env = ChaseBall(max_steps=50)
    config = CFG.replace(centers=((15.0, 50.0, 100.0, 150.0), (-0.3, 0.0, 0.3),
                                  (-0.3, 0.0, 0.3)))
    r = fqjax.train(0, config, None, 3, env)
    assert r.env is env
    pay, _ = fqjax.evaluate(r)
    roll = fqjax.rollout(r, 1)
    assert roll.poses.shape == (51, 3) and roll.commands.shape == (50,)
    np.testing.assert_allclose(float(roll.payoff), pay[1, 0], rtol=1e-6)
    fqjax.save_fcs(tmp_path / "fcs.json", r, 1)
    saved = json.loads((tmp_path / "fcs.json").read_text())
    assert saved["env"]["spec"] == {"name": "chase_ball", "max_steps": 50}
    assert saved["partitions"]["centers"][0] == [15.0, 50.0, 100.0, 150.0]


def test_rule_table_scores_xcs_with_the_learners_own_eps(tmp_path):
    config = CFG.replace(selection="xcs")
    r = fqjax.train(0, config, fqjax.default_params().replace(xcs_eps=50.0), 2)
    fqjax.save_fcs(tmp_path / "fcs.json", r, 0)
    f = deploy.load(tmp_path / "fcs.json")
    assert f.params["xcs_eps"] == 50.0
    score = rules._score(f)
    want = f.fitness * (f.q - f.q.min(axis=1, keepdims=True) + np.float32(50.0))
    np.testing.assert_array_equal(score, want)


def test_ga_step_stream_is_not_the_trial_start_stream():
    """With ga_period="step" the per-step GA uniforms come from their own branch of the
    GA key (fold_in(k_ga, TAG_GA_STEP)), never from k_ga's own draw or its fold_in(t)."""
    from fqjax import keys
    from fqjax.core import ga, rng
    k = jax.random.PRNGKey(4)
    start = np.asarray(ga.draw_uniforms(k, 27))
    for s in range(3):
        step = np.asarray(ga.draw_uniforms(keys.ga_step_key(k, s), 27))
        old = np.asarray(ga.draw_uniforms(rng.fold_in(k, s + 1), 27))
        want = np.asarray(jax.random.uniform(jax.random.fold_in(jax.random.fold_in(
            k, keys.TAG_GA_STEP), s), (3, 27)))
        np.testing.assert_array_equal(step, want)
        assert not np.array_equal(step, old) and not np.array_equal(step, start)


def test_env_params_with_array_leaves_are_compared_leaf_by_leaf():
    """An env whose numbers are arrays (one per learner) trains: nothing compares
    them with ``==`` as a whole."""
    env = ChaseBall(params=EnvParams(fov=np.array([0.3, 0.4], np.float32)))
    r = fqjax.train(0, CFG, None, 2, env)
    np.testing.assert_array_equal(r.params.env.fov, np.array([0.3, 0.4], np.float32))
    assert hash(env) == hash(ChaseBall(params=EnvParams(fov=np.array([0.3, 0.4], np.float32))))


def test_f_init_is_a_constant_as_documented():
    p = fqjax.default_params().replace(eta=4.0)
    assert float(p.f_init) == 0.5
    assert "does not follow eta" in fqjax.default_params.__doc__
    r = fqjax.train(0, CFG.replace(blocks=1, trials_per_block=1), p, 1)
    untouched = r.state.fitness[0][r.state.fired[0] == 0]
    np.testing.assert_array_equal(untouched, 0.5)


def test_best_fcs_is_the_best_trial_of_the_last_block():
    last = {}
    r = fqjax.train(2, CFG.replace(selection="egreedy"), None, 16,
                    callback=lambda b, out: last.update(out=out) if out.winners is not None
                    else None)
    pay = last["out"].payoff
    j = CFG.trials_per_block - 1 - np.argmax(pay[:, ::-1], axis=1)   # ties to the latest
    np.testing.assert_array_equal(r.best_fcs, last["out"].winners[np.arange(16), j])
    np.testing.assert_array_equal(r.best_payoff, pay[np.arange(16), j])
    assert not np.array_equal(r.best_fcs, last["out"].winners[:, -1])   # not just the last


def test_best_retest_scores_are_its_own_reruns():
    """best="retest": the best FCS's score is the mean payoff of its re-test runs j =
    0, 1 (chase-ball's two test starts) with ``keys.retest_key(learner key, j)``, a
    stream of their own: not the final test's keys (the slow
    ``test_retest_choice_does_not_see_the_final_tests_noise`` shows what that costs),
    and not the training trial's payoff.

    Catches: the re-test run on the final test's keys (``retest=False``)."""
    from fqjax import keys
    r = fqjax.train(0, CFG.replace(selection="egreedy", best="retest"), None, 8)
    assert np.all((r.best_payoff >= 0) & (r.best_payoff <= 1))
    assert not np.array_equal(r.best_payoff, r.payoff[:, -3:].max(axis=1))
    own, final = [], []
    for i in range(8):
        runs = [(fqjax.rollout(r, i, index=j, key=keys.retest_key(r.learner_key(i), j)),
                 fqjax.rollout(r, i, index=j)) for j in (0, 1)]
        own.append(np.mean([float(a.payoff) for a, _ in runs], dtype=np.float32))
        final.append(np.mean([float(b.payoff) for _, b in runs], dtype=np.float32))
    np.testing.assert_allclose(r.best_payoff, own, rtol=0, atol=1e-6)
    assert not np.allclose(r.best_payoff, final, rtol=0, atol=1e-6)


def test_random_starts_are_random_and_in_the_left_of_the_pitch():
    """start="random": every trial of every learner starts from its own pose, left of
    the ball (x in [0, ball_x - 2 d_near], any y, any heading), and training differs."""
    from fqjax import keys
    from fqjax.learner.randoms import draw_trial
    from fqjax.learner.trial import trial_start
    from fqjax.population.layout import to_last
    from fqjax.population.params import broadcast_params
    config, env = CFG.replace(start="random"), ChaseBall()
    lk = np.asarray(keys.learner_keys(jax.random.PRNGKey(0), np.arange(50))).T
    params = to_last(broadcast_params(fqjax.default_params(), 50))
    poses = np.stack([np.asarray(trial_start(draw_trial(keys.trial_key(lk, t), config, env),
                                             t, params, config, env)) for t in range(2)])
    x, y, h = poses[:, 0], poses[:, 1], poses[:, 2]
    assert np.all((x >= 0) & (x <= 80)) and np.all((y >= 0) & (y <= 200))
    assert np.all(np.abs(h) <= np.pi) and np.unique(np.round(x, 3)).size == 100
    paper = fqjax.train(0, CFG, None, 4)
    rand = fqjax.train(0, config, None, 4)
    assert not np.array_equal(paper.payoff, rand.payoff)


def test_something_learns():
    """optimistic learns chase-ball in 10 blocks: payoff rises and most best FCSs pass
    the test (a learner that never updates q, or whose GA ignores q, would not)."""
    r = fqjax.train(0, fqjax.Config(selection="optimistic", blocks=10), None, 64)
    pay = r.block_mean("payoff")
    assert pay[:, -1].mean() > pay[:, 0].mean() + 0.3, (pay[:, 0].mean(), pay[:, -1].mean())
    _, suc = fqjax.evaluate(r)
    assert suc.all(axis=1).mean() > 0.6


@pytest.mark.parametrize("field, values", [("fov", (0.1, 1.2)), ("camera", (False, True)),
                                           ("v_forward", (5.0, 30.0))])
def test_per_learner_env_numbers_reach_their_own_learner(field, values):
    p = fqjax.default_params()
    batch = fqjax.train(0, CFG, p.replace(env=p.env.replace(**{field: np.asarray(values)})), 2)
    for i, v in enumerate(values):
        own = fqjax.train(0, CFG, p.replace(env=p.env.replace(**{field: v})), 1,
                          learner_ids=[i])
        other = fqjax.train(0, CFG, p.replace(env=p.env.replace(**{field: values[1 - i]})), 1,
                            learner_ids=[i])
        np.testing.assert_array_equal(own.state.q[0], batch.state.q[i])
        assert not np.array_equal(other.state.q[0], batch.state.q[i])
