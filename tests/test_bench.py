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
    assert rows[0]["env"] == "chase_ball" and rows[0]["rules"] == 27
    assert np.isfinite(rows[0]["live_steps_per_s"])
