"""`fqjax bench`'s rows run (their figures are measured, not tested: speed.md)."""
import numpy as np

from fqjax import default_config, default_params, make_env
from fqjax.app import bench


def test_trainer_row_and_env_rows_report_what_they_measured():
    env = make_env("chase_ball")
    config = default_config(env).replace(trials_per_block=2)
    params = default_params(config, env)
    r = bench.trainer_row(3, config, params, env, repeats=1)
    assert r["learners"] == 3 and r["block_s"] > 0 and r["compile_s"] >= 0
    assert 0 < r["live_fraction"] <= 1
    assert r["live_steps_per_s"] <= r["padded_steps_per_s"]
    assert r["state_bytes_per_learner"] == 27 * 6 * 12 + 27 + 27 * 2
    rows = bench.env_rows(["chase_ball"], 3, 1, log=lambda *_: None)
    assert [(r["env"], r["stepping"]) for r in rows] == [("chase_ball", "lockstep"),
                                                          ("chase_ball", "lanes")]
    assert rows[0]["rules"] == 27 and np.isfinite(rows[0]["live_steps_per_s"])
    lanes = rows[1]
    # 3 learners on lanes of 16: most lane-steps idle, but each live one counted once
    assert 0 < lanes["live_fraction"] < 0.5
    assert lanes["lane_steps_per_s"] > lanes["live_steps_per_s"] > 0
    assert lanes["state_bytes_per_learner"] > 0 and lanes["program_temp_bytes_per_learner"] > 0


def test_retest_row_counts_the_distinct_fcss_and_their_steps():
    """The re-test row after the last block: its steps are those ``fqjax.retest`` counts
    for the same FCSs (each distinct one of a learner once)."""
    import fqjax
    env = make_env("chase_ball")
    config = default_config(env, selection="egreedy", best="retest").replace(
        blocks=2, trials_per_block=3)
    params = default_params(config, env)
    trained = fqjax.train(0, config.replace(blocks=1), params, 4, env)
    r = bench.retest_row(trained, config, params, env, repeats=1)
    seen = {}
    last = fqjax.train(None, config.replace(best="payoff"), None, init=trained, env=env,
                       callback=lambda b, out: seen.update(out=out))
    _, _, steps = fqjax.retest(last, seen["out"].winners)
    assert r["learners"] == 4 and r["fcs_per_learner"] == 3
    assert 1 <= r["distinct_per_learner"] <= 3 and r["retest_s"] > 0
    assert r["retest_steps_per_learner"] == steps.mean()
    assert r["block_live_steps_per_learner"] == seen["out"].steps.sum(1).mean()


def test_program_memory_is_per_learner_of_a_device():
    """XLA's memory_analysis is one device's: the bench divides it by one device's
    learners, so the figure per learner does not halve when the learners split over
    two devices. Catches: dividing by all the learners (2x too small on 2 devices)."""
    import jax
    import pytest
    if len(jax.devices()) < 2:
        pytest.skip("needs 2 devices")
    env = make_env("chase_ball")
    config = default_config(env).replace(trials_per_block=2)
    params = default_params(config, env)
    one = bench.trainer_row(32, config, params, env, 1, devices=jax.devices()[:1])
    two = bench.trainer_row(32, config, params, env, 1, devices=jax.devices()[:2])
    ratio = two["program_argument_bytes_per_learner"] / one["program_argument_bytes_per_learner"]
    assert 0.95 < ratio < 1.05, ratio
    assert 0.5 < two["program_temp_bytes_per_learner"] / one["program_temp_bytes_per_learner"] < 1.5
