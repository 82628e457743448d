"""Continuous actions (docs/design.md, "Continuous actions"): an env that declares an
action space, the learner's command points in it, the blended step, its credit, and the
same actions in fqjax.deploy (NumPy) and in fuzzylite's engine (the Takagi-Sugeno
export)."""
import dataclasses

import numpy as np
import pytest

import fqjax
from fqjax.env import actions
from fqjax.portable import deploy, rules
from fqjax.results.fcs import fcs_dict
from continuous_envs import Dock
from _optional import require


@pytest.fixture(scope="module")
def dock():
    return Dock()


def test_default_config_spreads_levels_and_blends(dock):
    """An env with continuous actions gets 3 levels over each action dimension's
    bounds as its commands, the blend, and credit to every active rule."""
    config = fqjax.default_config(dock, selection="optimistic", pilot=False)
    assert config.actions == ((-1.0,), (0.0,), (1.0,)) and config.num_actions == 3
    assert config.inference == "blend" and config.credit == "all"
    assert actions.command_names(dock, config) == ("thrust=-1", "thrust=+0", "thrust=+1")
    assert actions.level_points(((-1.0, 1.0), (0.0, 2.0)), (2, 3)) == (
        (-1.0, 0.0), (-1.0, 1.0), (-1.0, 2.0), (1.0, 0.0), (1.0, 1.0), (1.0, 2.0))
    vote = fqjax.default_config(dock, selection="optimistic", inference="vote", pilot=False)
    assert vote.credit == "action_set"
    assert config.replace(inference="vote").credit == "action_set"
    assert vote.replace(inference="blend").credit == "all"


@pytest.mark.parametrize("kw, match", [
    (dict(actions=((0.0,),)), "at least 2 points"),
    (dict(actions=((0.0,), (1.0, 2.0))), "same number"),
    (dict(actions=((0.0,), (float("nan"),))), "finite"),
    (dict(actions=((0.0,), (0.0,))), "repeated"),
    (dict(actions=((0.0,), (1.0,)), num_actions=3), "2 points but Config.num_actions = 3"),
    (dict(inference="blend", credit="action_set"), "credit='all'"),
])
def test_bad_actions_are_refused_by_name(kw, match):
    with pytest.raises(ValueError, match=match):
        fqjax.Config(**kw)


def test_points_must_fit_the_env(dock):
    """Before anything compiles: a continuous env needs points of its dimension count
    within its bounds; a discrete env takes none."""
    config = fqjax.default_config(dock, pilot=False)
    for bad, match in (({"actions": ((-1.0, 0.0), (1.0, 0.0))}, "2 values"),
                       ({"actions": ((-2.0,), (1.0,))}, "outside env.action_bounds")):
        with pytest.raises(ValueError, match=match):
            fqjax.train(0, config.replace(**bad, num_actions=2), None, 2, dock)
    with pytest.raises(ValueError, match="Config.actions must give"):
        fqjax.train(0, config.replace(actions=None, num_actions=3), None, 2, dock)
    with pytest.raises(ValueError, match="discrete commands"):
        fqjax.train(0, fqjax.Config(actions=((0.0,), (1.0,))), None, 2)


def _trained(dock, inference):
    """A short run on Dock (4 sets per input), its best FCSs replaced by random ones,
    so that neighbouring rules pick different thrusts."""
    config = fqjax.default_config(dock, selection="optimistic", inference=inference,
                                  sets_per_input=4, blocks=1, trials_per_block=3)
    result = fqjax.train(3, config, None, 4, dock)
    winners = np.random.default_rng(1).integers(0, 3, result.best_fcs.shape)
    return dataclasses.replace(result, best_fcs=winners.astype(result.best_fcs.dtype))


@pytest.fixture(scope="module")
def blended(dock):
    return _trained(dock, "blend")


@pytest.mark.parametrize("inference", ["blend", "vote"])
def test_the_env_steps_on_the_mix_deploy_computes(dock, blended, inference, tmp_path):
    """Each step's thrust (recorded by the env) is ``fqjax.deploy``'s action for that
    step's observation: the phi-weighted mix of the winners' points (blend, within
    float32 rounding), or the voted command's point (bit for bit); the blend is not
    the point of the command with the largest share."""
    result = blended if inference == "blend" else _trained(dock, "vote")
    fqjax.save_fcs(tmp_path / "fcs.json", result, 1)
    ctrl = deploy.Controller(deploy.load(tmp_path / "fcs.json"))
    for run in range(dock.num_test_starts):
        roll = fqjax.rollout(result, 1, index=run)
        obs = np.asarray(roll.obs)[:-1]
        thrust = np.asarray(roll.states.u)[1:]
        want = ctrl.action(obs)[:, 0]
        if inference == "blend":    # XLA and NumPy sum the rules in their own orders
            np.testing.assert_allclose(thrust, want, rtol=0, atol=3e-7)
        else:
            np.testing.assert_array_equal(thrust, want)
            np.testing.assert_array_equal(thrust, ctrl.fcs.actions[ctrl.command(obs), 0])
    if inference == "blend":
        assert not np.array_equal(want, ctrl.fcs.actions[np.argmax(ctrl.blend_weights(obs),
                                                                   axis=1), 0])
        with pytest.raises(ValueError, match="action"):
            ctrl.command(obs[0])


def test_the_fll_export_is_a_takagi_sugeno_blend(dock, blended, tmp_path):
    """fuzzylite's own engine, on the exported FLL (a constant per rule, weighted
    average), gives deploy's blended thrust within float32 rounding, on observations
    across the inputs' ranges."""
    fl = require("fuzzylite")
    fqjax.save_fcs(tmp_path / "fcs.json", blended, 2)
    fcs = deploy.load(tmp_path / "fcs.json")
    text = rules.to_fll(fcs)
    assert "WeightedAverage TakagiSugeno" in text and "term: c2 Constant 1" in text
    engine = fl.FllImporter().from_string(text)
    ctrl = deploy.Controller(fcs)
    obs = np.random.default_rng(0).uniform([-1.2, -1.2], [1.2, 1.2], (2000, 2))
    obs = obs.astype(np.float32)
    for i, name in enumerate(fcs.inputs):
        engine.input_variable(name).value = obs[:, i].astype(np.float64)
    engine.process()
    got = np.asarray(engine.output_variable("thrust").value, np.float64)
    want = ctrl.action(obs)[:, 0]
    assert np.unique(np.round(want, 3)).size > 100          # a blend, not three levels
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-6)


def test_a_continuous_fcs_file_records_its_points(dock, blended, tmp_path):
    fqjax.save_fcs(tmp_path / "fcs.json", blended, 0)
    fcs = deploy.load(tmp_path / "fcs.json")
    assert fcs.action_names == ["thrust"] and fcs.commands == ["thrust=-1", "thrust=+0",
                                                               "thrust=+1"]
    np.testing.assert_array_equal(fcs.actions, np.array([[-1.0], [0.0], [1.0]], np.float32))
    bad = fcs_dict(blended, 0)
    bad = dict(bad, config=dict(bad["config"], actions=[[0.0]]))
    with pytest.raises(deploy.FCSFileError, match="config.actions"):
        deploy.from_dict(bad)


def _passes(env, seed, n):
    config = fqjax.default_config(env, selection="optimistic")
    _, success = fqjax.evaluate(fqjax.train(seed, config, None, n, env))
    return success.all(axis=1)


def test_dock_learns_at_its_defaults_with_the_blend(dock):
    """Fine actuation at the defaults (a cost every step, no early end, success = held
    within 0.05 of the set-point): most of 128 learners pass from every test start
    (93.8% of 1000 on a fresh seed, docs/continuous.md); stepping on the voted command's
    point instead, none does (0 of 256)."""
    assert _passes(dock, 11, 128).mean() >= 0.8


@pytest.mark.slow
def test_dock_headline_reproduces(dock):
    """docs/continuous.md: Dock at its defaults, 1000 learners, seed 2027: 93.8%
    [92.1, 95.1] pass from all 4 test starts (lower bound checked)."""
    from fqjax.studies import stats
    passed = int(_passes(dock, 2027, 1000).sum())
    assert stats.wilson_ci(passed, 1000)[1] >= 0.90, passed
