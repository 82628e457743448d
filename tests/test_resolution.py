"""The resolution pilot (``fqjax/studies/resolution.py``): ``fqjax.default_config``
measures the ``optimistic`` mode's grid on the env where the budget rule has a coarser
alternative, keeps the better, and names a bad argument before anything trains.

The gymnax tasks keep their budget grids through it (MountainCar-v0 6x6, CartPole-v1
3^4): ``tests/test_learning.py`` checks the grid each learns at.
"""
import functools

import numpy as np
import pytest

import fqjax
from _optional import require
from fqjax.studies import resolution


@functools.cache
def _study_envs():
    """The defaults study's user envs (tests/_study_envs.py: a double integrator's stop,
    a swing-up)."""
    import _study_envs as envs
    return envs


@pytest.fixture
def no_training(monkeypatch):
    """Fails the test if a pilot would train."""
    def refuse(*args, **kwargs):
        raise AssertionError("a resolution pilot ran")
    monkeypatch.setattr(resolution, "_run_pilot", refuse)
    monkeypatch.setattr(resolution, "_MEMO", {})


def test_the_pilot_keeps_the_grid_more_learners_pass_on(monkeypatch):
    """``_run_pilot`` trains each candidate and keeps the coarser grid only where a
    larger share of its learners pass every test start (a tie keeps the budget rule's),
    and ``default_config`` builds the grid kept. The training is replaced by learners
    whose success is given per grid, so this runs in a second; the real pilot on Park
    is the slow ``test_a_user_env_that_wants_a_coarser_grid_gets_it_and_learns``.

    Catches: the comparison flipped, or the shares of the wrong candidate."""
    from fqjax.population import evaluate as evaluate_module
    from fqjax.population import train as train_module
    park = _study_envs().Park()
    monkeypatch.setattr(resolution, "_MEMO", {})
    passing = {}
    n = resolution.PILOT_LEARNERS

    def fake_train(seed, config, params, num_learners, env):
        assert (seed, num_learners, env) == (resolution.PILOT_SEED, n, park)
        return resolution.sets_of(config)

    def fake_evaluate(sets):
        k = passing[sets]
        return None, np.arange(n)[:, None].repeat(2, axis=1) < k
    monkeypatch.setattr(train_module, "train", fake_train)
    monkeypatch.setattr(evaluate_module, "evaluate", fake_evaluate)
    for fine, coarse, kept in ((10, 40, (4, 4)), (40, 10, (6, 6)), (20, 20, (6, 6))):
        passing.update({(6, 6): fine, (4, 4): coarse})
        monkeypatch.setattr(resolution, "_MEMO", {})
        pilot = fqjax.resolution_pilot(park)
        assert pilot.candidates == ((6, 6), (4, 4)) and pilot.sets == kept, pilot
        assert pilot.shares == (fine / n, coarse / n)
        config = fqjax.default_config(park, selection="optimistic")
        assert tuple(len(c) for c in config.centers) == kept


@pytest.mark.slow   # 35 s: the pilot's 2 x 64 learners and 64 more at the defaults
def test_a_user_env_that_wants_a_coarser_grid_gets_it_and_learns():
    """Park (2 inputs, 3 commands): the budget rule's 6x6 passes all test starts for
    about half the learners, 4x4 for 94-95% (docs/defaults_study/README.md,
    "Resolution"); the pilot keeps 4x4, and 64 other learners at the defaults it gives
    learn: measured 57 of 64 (89%) pass all 10 test starts on seed 0 (2-core AMD EPYC;
    93.8/95.3% on seeds 100/101); the bar, 80%, sits 4-5 standard errors below
    the study's 94% and far above the 6x6 grid's 47-52%.

    Catches: the pilot keeping the worse grid (a comparison flipped, the shares of
    the wrong candidate), or the public default_config ignoring what it measured."""
    park = _study_envs().Park()
    pilot = fqjax.resolution_pilot(park)
    assert pilot.candidates == ((6, 6), (4, 4)) and pilot.sets == (4, 4), pilot
    assert pilot.shares[1] >= 0.8 and pilot.shares[1] > pilot.shares[0] + 0.2, pilot
    assert pilot.learners == resolution.PILOT_LEARNERS
    config = fqjax.default_config(park, selection="optimistic")
    assert tuple(len(c) for c in config.centers) == (4, 4)
    again = _study_envs().Park()                      # another object of the same env
    assert fqjax.resolution_pilot(again) is pilot     # memoized on what the env is
    r = fqjax.train(0, config, fqjax.default_params(config, park), 64, park)
    _, suc = fqjax.evaluate(r)
    assert suc.all(axis=1).mean() >= 0.8, suc.all(axis=1).mean()


def test_the_pilot_runs_only_where_there_is_a_choice(no_training):
    """No pilot for other modes, given sets or centres, an env's own partitions, a
    grid already at the coarsest count, or ``pilot=False`` (the budget rule's grid)."""
    park = _study_envs().Park()
    assert len(fqjax.default_config(park, selection="egreedy").centers[0]) == 3
    assert len(fqjax.default_config(park, 6, selection="optimistic").centers[0]) == 6
    assert len(fqjax.default_config(park, selection="optimistic", pilot=False).centers[0]) == 6
    centers = ((-1.0, 0.0, 1.0), (-1.0, 1.0))
    assert fqjax.default_config(park, selection="optimistic", centers=centers).centers == centers
    assert fqjax.default_config("chase_ball", selection="optimistic").num_rules == 27
    assert fqjax.resolution_pilot("chase_ball") is None
    # 3 blocks x 10 trials: the budget rule gives 2x2 already, nothing coarser
    assert resolution.pilot_grids(park, blocks=3) is None
    assert fqjax.default_config(park, selection="optimistic", blocks=3).num_rules == 4
    assert resolution.pilot_grids(park) == ((6, 6), (4, 4))


def test_bad_arguments_are_named_before_a_pilot_trains(no_training):
    park = _study_envs().Park()
    with pytest.raises(ValueError, match="blocks"):
        fqjax.default_config(park, selection="optimistic", blocks=0)
    with pytest.raises(ValueError, match="selection"):
        fqjax.default_config(park, selection="optimistc")
    with pytest.raises(TypeError):
        fqjax.default_config(park, selection="optimistic", no_such_field=1)


def _fake_pilot(calls):
    def fake(env, configs):
        candidates = tuple(resolution.sets_of(c) for c in configs)
        calls.append(candidates)
        return resolution.Pilot(sets=candidates[1], candidates=candidates, shares=(0.5, 0.9),
                                learners=resolution.PILOT_LEARNERS, seconds=0.0)
    return fake


def test_the_memo_tells_envs_and_settings_apart(monkeypatch):
    """The memo follows what the outcome depends on, not the object: the same env and
    settings again (another object, the wrapper, a default spelt out) run no pilot;
    other numbers, settings, declared ranges, envs or test starts do."""
    mod = _study_envs()
    calls = []
    monkeypatch.setattr(resolution, "_run_pilot", _fake_pilot(calls))
    monkeypatch.setattr(resolution, "_MEMO", {})
    fqjax.resolution_pilot(mod.Park())
    fqjax.resolution_pilot(mod.Park())
    fqjax.default_config(mod.Park(), selection="optimistic")
    fqjax.default_config(mod.Park(), selection="optimistic", blocks=30)
    assert len(calls) == 1
    accel = mod.Park()
    accel.params = accel.params.replace(accel=0.5)
    fqjax.resolution_pilot(accel)
    assert len(calls) == 2
    fqjax.resolution_pilot(mod.Park(), blocks=20)
    assert len(calls) == 3
    fqjax.resolution_pilot(mod.Swing())
    assert len(calls) == 4
    wide = mod.Park()
    wide.obs_bounds = lambda params: ((-3.0, 3.0), (-np.inf, np.inf))
    fqjax.resolution_pilot(wide)
    assert len(calls) == 5


def test_the_memo_tells_a_gymnax_envs_test_starts_apart(monkeypatch):
    require("gymnax")
    calls = []
    monkeypatch.setattr(resolution, "_run_pilot", _fake_pilot(calls))
    monkeypatch.setattr(resolution, "_MEMO", {})
    fqjax.resolution_pilot(fqjax.make_env("MountainCar-v0"))
    fqjax.resolution_pilot(fqjax.make_env("MountainCar-v0"))
    assert len(calls) == 1
    fqjax.resolution_pilot(fqjax.make_env("MountainCar-v0", num_test_starts=3))
    assert len(calls) == 2


def test_a_sweep_gets_the_pilots_grid_after_every_point_is_checked(monkeypatch):
    """A sweep's ``optimistic`` configuration at default partitions runs at the grid
    ``fqjax.default_config`` gives (the pilot's); a bad point is named before any pilot
    runs."""
    mod = _study_envs()
    fqjax.register_env("park-resolution-test", mod.Park)
    calls = []
    monkeypatch.setattr(resolution, "_run_pilot", _fake_pilot(calls))
    monkeypatch.setattr(resolution, "_MEMO", {})
    head = '[sweep]\nseeds = 2\nenv = "park-resolution-test"\n[config]\nselection = "optimistic"\n'
    with pytest.raises(fqjax.SweepError, match="alpha"):
        fqjax.parse_sweep(head + "[[grid]]\nalpha = [0.1, -1.0]\n")
    assert calls == []
    sweep = fqjax.parse_sweep(head + "[[grid]]\nalpha = [0.1, 0.2]\n")
    assert calls == [((6, 6), (4, 4))]                    # one pilot for both points
    for _, _, config, _ in sweep.configs:
        assert tuple(len(c) for c in config.centers) == (4, 4)


def test_a_sweep_folder_keeps_its_grids(monkeypatch, tmp_path):
    """A sweep folder records each configuration's partitions (grids.json); a resume
    on other grids (the pilot choosing otherwise) is refused, and so is a folder
    started before the pilot (chunks, no grids.json) whose optimistic configuration
    would now change grid. ``fqjax report`` reads the recorded grids, training no
    pilot."""
    from fqjax.studies import sweeps
    mod = _study_envs()
    fqjax.register_env("park-resolution-test", mod.Park)
    monkeypatch.setattr(resolution, "_MEMO", {})
    calls = []
    monkeypatch.setattr(resolution, "_run_pilot", _fake_pilot(calls))     # keeps 4x4
    text = ('[sweep]\nseeds = 2\nenv = "park-resolution-test"\n[config]\n'
            'selection = "optimistic"\n[[grid]]\nalpha = [0.1, 0.2]\n')
    coarse = fqjax.parse_sweep(text)
    sweeps._open_folder(tmp_path / "a", coarse, 1)
    sweeps._open_folder(tmp_path / "a", coarse, 1)                # the same grids: fine
    got = sweeps.recorded(tmp_path / "a", text, "sweep.toml")
    assert [len(c.centers[0]) for _, _, c, _ in got.configs] == [4, 4]
    budget = fqjax.parse_sweep(text, pilot=False)                   # 6x6, as another choice
    with pytest.raises(fqjax.SweepError, match="grids.json differs"):
        sweeps._open_folder(tmp_path / "a", budget, 1)
    old = tmp_path / "old"
    (old / "chunks").mkdir(parents=True)
    (old / "chunks" / "g000_c00000.csv").write_text("config_id\n")
    with pytest.raises(fqjax.SweepError, match="before the resolution pilot"):
        sweeps._open_folder(old, coarse, 1)
    sweeps._open_folder(old, budget, 1)                             # its own grids: fine
    assert len(calls) == 1
