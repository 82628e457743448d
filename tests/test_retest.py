"""The re-test of ``best="retest"``: each distinct FCS of a learner's block tested once,
the same pick and scores as testing all of them; and the test's runs, which stop when
they end, give the outcome of the full rollout."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fqjax
from fqjax import keys
from fqjax.learner.rollout import jit_test_run, score_test_run
from fqjax.population.evaluate import evaluate_fcs, first_copies

CFG = fqjax.Config(blocks=2, trials_per_block=3)


@pytest.fixture(scope="module")
def trained():
    """8 chase-ball learners and the FCSs of their last block."""
    seen = {}
    r = fqjax.train(0, CFG.replace(selection="egreedy"), None, 8,
                    callback=lambda b, out: seen.update(out=out))
    return r, np.asarray(seen["out"].winners)


def test_first_copies_points_each_fcs_at_its_first_equal():
    w = np.array([[[0, 1], [1, 1], [0, 1], [1, 1], [2, 0]],
                  [[3, 3], [3, 3], [3, 3], [3, 3], [3, 3]]], np.int32)
    np.testing.assert_array_equal(first_copies(w), [[0, 1, 0, 1, 4], [0, 0, 0, 0, 0]])
    np.testing.assert_array_equal(first_copies(w, block=1), first_copies(w))


def test_retest_of_repeated_fcss_picks_and_scores_as_testing_every_one(trained):
    """A block whose FCSs repeat (here, 6 FCSs per learner built from 3 with repeats and
    an order per learner): ``fqjax.retest`` gives the FCS and score that testing all 6
    on the re-test runs and picking the best mean (ties to the latest) gives, bit for
    bit, and counts the env steps of each distinct FCS's runs once.

    Catches: a repeat scored as another FCS (a wrong first copy), the scores not
    copied to the repeats, repeats counted in the steps, the pick's tie rule lost."""
    r, last = trained
    rng = np.random.default_rng(0)
    picks = np.stack([rng.choice(3, 6) for _ in range(r.num_learners)])     # i32[N, 6]
    block = last[np.arange(r.num_learners)[:, None], picks]                # i32[N, 6, rules]
    fcs, score, steps = fqjax.retest(r, block)
    devices = jax.local_devices()
    pay, _, run_steps = evaluate_fcs(jnp.asarray(r.key), r.learner_ids, block, r.params,
                                     r.config, r.env, devices, 512, retest=True)
    every = pay.mean(-1)                                                   # f32[N, 6]
    j = 5 - np.argmax(every[:, ::-1], axis=1)
    rows = np.arange(r.num_learners)
    np.testing.assert_array_equal(fcs, block[rows, j])
    np.testing.assert_array_equal(score, every[rows, j])
    distinct = first_copies(block) == np.arange(6)
    np.testing.assert_array_equal(steps, (run_steps.sum(-1) * distinct).sum(-1))
    assert (distinct.sum(1) < 6).all()       # the case has repeats, so it saves work


def test_trainer_reports_the_retests_steps_and_keeps_them_in_its_file(trained, tmp_path):
    r, last = trained
    ref = fqjax.train(0, CFG.replace(selection="egreedy", best="retest"), None, 8)
    fcs, score, steps = fqjax.retest(r, last)
    np.testing.assert_array_equal(ref.best_fcs, fcs)
    np.testing.assert_array_equal(ref.best_payoff, score)
    np.testing.assert_array_equal(ref.retest_steps, steps)
    assert r.retest_steps is None                  # best="payoff": no re-test ran
    ref.save(tmp_path / "r.npz")
    np.testing.assert_array_equal(fqjax.load_result(tmp_path / "r.npz").retest_steps, steps)
    r.save(tmp_path / "p.npz")
    assert fqjax.load_result(tmp_path / "p.npz").retest_steps is None


@pytest.mark.parametrize("name", ["chase_ball", "CartPole-v1"])
def test_a_test_run_that_stops_when_it_ends_gives_the_full_rollouts_outcome(name):
    """``score_test_run`` (a while loop that stops with the run) against ``test_run`` (all
    ``max_steps`` steps, the trajectory kept): payoff, success and steps equal for FCSs
    at random, from every test start.

    Catches: a run cut short (the loop's condition off by one) or run past its end."""
    env = fqjax.make_env(name)
    config = fqjax.defaults.derived_config(env, selection="egreedy")
    params = fqjax.default_params(config, env)
    rng = np.random.default_rng(1)
    score = jax.jit(score_test_run, static_argnums=(4, 5))
    for trial in range(4):
        w = jnp.asarray(rng.integers(0, config.num_actions, config.num_rules), jnp.int32)
        for i in range(env.num_test_starts):
            k = keys.test_key(jax.random.PRNGKey(trial), i)
            full = jit_test_run(k, w, jnp.int32(i), params, config, env)
            s = score(k, w, jnp.int32(i), params, config, env)
            assert (float(s.payoff), bool(s.success), int(s.steps)) == \
                (float(full.payoff), bool(full.success), int(full.steps))
