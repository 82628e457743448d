"""The defaults a task gets (``fqjax.default_config`` / ``fqjax.default_params``;
``fqjax/env/derived.py``): the rules against values worked out by hand or by an
independent oracle, an env's own recommendations first, the other modes unchanged,
and, at small scale, a user env learning at its derived defaults.

The rules' own values are read from ``fqjax.defaults.derived_config`` (the budget
rule's grid, what ``fqjax.default_config`` gives with ``pilot=False``), so that no
resolution pilot trains for them; only the last test, a user env learning at the
public defaults, runs one. The pilot and the grids it keeps:
``tests/test_resolution.py``. (The gymnax tasks learning at their derived defaults:
``tests/test_learning.py``.)
"""
import numpy as np
import pytest

import fqjax
from fqjax import defaults
from fqjax.env import derived
from fqjax.env.partitions import PROBE_EPISODES, probe_episodes, probe_observations
from test_user_env import Reach
from _optional import require

#: The numbers chase-ball's optimistic headline (95.8%, docs/best/ablation.json) ran with.
CHASE_BALL_OPTIMISTIC = {"alpha": 0.13, "gamma": 0.975, "lambda_": 0.75, "epsilon": 0.025,
                         "q_init": 0.75, "explore_final": 0.01, "q_max": 100.0}


def _numbers(params, names=derived.DERIVED + ("explore_final",)):
    return {n: float(np.asarray(getattr(params, n))) for n in names}


def _oracle_q_init(env, gamma, bound):
    """min(bound, the best discounted return-to-go of the probe), by direct power sums
    over each visited state's future (O(T^2); the module runs a backward recursion)."""
    _, _, rewards, _, ended = probe_episodes(env, PROBE_EPISODES, 0)
    live = ~ended
    T = rewards.shape[1]
    best = -np.inf
    for t in range(T):
        powers = gamma ** np.arange(T - t)
        g = (np.where(live[:, t:], rewards[:, t:].astype(np.float64), 0.0) * powers).sum(1)
        best = max(best, g[live[:, t]].max(initial=-np.inf))
    q = min(bound, best)
    return float(f"{q:.3g}")


@pytest.mark.parametrize("task, sets, q_bound", [
    ("CartPole-v1", (3, 3, 3, 3), 25.0),     # r in [0, 1]: (1 - 0.96^500) / 0.04
    ("MountainCar-v0", (6, 6), 0.0),         # r in [-1, 0]: at best 0
    ("Acrobot-v1", (2,) * 6, 0.0),
])
def test_gymnax_tasks_get_the_rules_values(task, sets, q_bound):
    """Sets per input (4 inputs x 2 commands at 300 trials: (120/2)^(1/4) = 2.8 -> 3;
    MountainCar sqrt(120/3) = 6.3 -> the even 6; Acrobot (120/3)^(1/6) = 1.85 -> 2),
    the discount of a 25-step horizon, q_init against an independent oracle, the q
    guard's floor, no epsilon.

    Catches: the horizon not capped (gamma 0.992 for T = 500), the return-to-go not
    discounted, the even rule applied to d > 2."""
    require("gymnax")
    env = fqjax.make_env(task)
    config = defaults.derived_config(env, selection="optimistic")
    assert tuple(len(c) for c in config.centers) == sets
    got = _numbers(fqjax.default_params(config, env))
    assert got["gamma"] == pytest.approx(0.96) and got["epsilon"] == 0.0
    assert got["alpha"] == pytest.approx(0.2) and got["lambda_"] == pytest.approx(0.9)
    assert got["q_max"] == 100.0
    assert got["q_init"] == pytest.approx(_oracle_q_init(env, 0.96, q_bound), rel=1e-6)
    if task == "CartPole-v1":     # random play survives ~22 steps: below the bound of 25
        assert 15 < got["q_init"] < 25
    else:       # -1 per step (MountainCar), 0 on the step that ends it (Acrobot)
        assert got["q_init"] == {"MountainCar-v0": -1.0, "Acrobot-v1": 0.0}[task]


@pytest.mark.parametrize("blocks, trials, sets", [
    (30, 10, (6, 6)), (3, 10, (2, 2)), (9, 10, (4, 4)), (100, 10, (6, 6))])
def test_the_grid_follows_the_trial_budget(blocks, trials, sets):
    """MountainCar (2 inputs, 3 commands): sqrt(0.4 N / 3) sets, the nearest even count
    within [2, 6]: N = 300 -> 6.3 -> 6, 30 -> 2, 90 -> 3.5 -> 4, 1000 -> 11.5 -> 6."""
    require("gymnax")
    env = fqjax.make_env("MountainCar-v0")
    config = defaults.derived_config(env, selection="optimistic", blocks=blocks,
                                  trials_per_block=trials)
    assert tuple(len(c) for c in config.centers) == sets


def test_more_inputs_round_to_the_nearest_count():
    """CartPole at 1000 trials: (400/2)^(1/4) = 3.76 -> 4 (no even rule above 2 inputs);
    a 1-input env: 0.4 x 300 / 3 = 40 -> capped at 6."""
    require("gymnax")
    assert derived.derived_sets(fqjax.make_env("CartPole-v1"), 1000) == (4, 4, 4, 4)
    assert derived.derived_sets(Reach(), 300) == (6,)
    assert derived.derived_sets(Reach(), 30) == (4,)       # 4 -> 4 (even)
    assert derived.derived_sets(Reach(), 15) == (2,)       # 2 -> 2


def test_a_user_env_without_a_reward_range_uses_the_probes():
    """Reach declares no reward range: the probe's smallest and largest step reward
    bound it. Its 40-step trials give a 10-step horizon (gamma 0.9)."""
    env = Reach()
    assert getattr(env, "reward_range", None) is None
    config = defaults.derived_config(env, selection="optimistic")
    assert tuple(len(c) for c in config.centers) == (6,)
    got = _numbers(fqjax.default_params(config, env))
    assert got["gamma"] == pytest.approx(0.9)
    _, _, rewards, _, ended = probe_episodes(env, PROBE_EPISODES, 0)
    r_hi = float(rewards[~ended].max())
    bound = r_hi * (1 - 0.9 ** 40) / (1 - 0.9)
    assert got["q_init"] == pytest.approx(_oracle_q_init(env, 0.9, bound), rel=1e-6)
    assert 0.5 < got["q_init"] < bound


def test_a_declared_reward_range_bounds_the_optimism_and_sets_the_guard():
    """An env that declares its per-step rewards in [-30, 0.01]: q_init is at most the
    best return that range allows, 0.01 (1 - 0.9^40) / 0.1 = 0.0985 (random play shows
    1.16), and the q guard covers 2 x 30 x 9.85 = 591.

    Catches: the reward bound ignored; the guard not following the reward scale."""
    class Declares(Reach):
        reward_range = (-30.0, 0.01)

    env = Declares()
    got = _numbers(fqjax.default_params(defaults.derived_config(env, selection="optimistic"), env))
    reach = (1 - 0.9 ** 40) / (1 - 0.9)
    assert got["q_init"] == pytest.approx(float(f"{0.01 * reach:.3g}"))
    assert got["q_max"] == pytest.approx(float(f"{2 * 30 * reach:.3g}"))


def test_chase_ball_keeps_its_own_numbers_and_partitions():
    """chase-ball recommends optimistic's numbers found by its search and its own
    partitions, so its 95.8% headline runs with exactly what it ran with before.

    Catches: the derived numbers put over an env's recommendations."""
    for env in (None, "chase_ball"):
        config = fqjax.default_config(env, selection="optimistic")
        assert config.centers == fqjax.default_config(env).centers
        assert _numbers(fqjax.default_params(config, env)) == pytest.approx(CHASE_BALL_OPTIMISTIC)
    assert _numbers(fqjax.default_params(fqjax.Config(selection="optimistic"))) == \
        pytest.approx(CHASE_BALL_OPTIMISTIC)


def test_the_best_fcs_is_retested_where_trials_start_at_random():
    """optimistic from random starts (gymnax, a user env): best="retest"; from the
    test starts in turn (chase-ball's paper schedule): the payoff pick; a given best
    or another mode: as given / the default.

    Catches: the re-test pick applied to chase-ball (its 95.8% ran with the payoff
    pick), or lost for random starts."""
    env = Reach()
    assert defaults.derived_config(env, selection="optimistic").best == "retest"
    assert defaults.derived_config(env, selection="optimistic", best="payoff").best == "payoff"
    assert defaults.derived_config(env, selection="egreedy").best == "payoff"
    assert defaults.derived_config("chase_ball", selection="optimistic").best == "payoff"
    assert defaults.derived_config("chase_ball", selection="optimistic",
                                start="random").best == "retest"


@pytest.mark.parametrize("selection", ["paper", "xcs", "egreedy"])
def test_the_other_modes_keep_three_sets_and_params_defaults(selection):
    env = Reach()
    config = defaults.derived_config(env, selection=selection)
    assert tuple(len(c) for c in config.centers) == (3,)
    assert _numbers(fqjax.default_params(config, env)) == _numbers(fqjax.Params())


def test_explicit_choices_win():
    """sets_per_input, centers, an env's recommended_params, and Params set afterwards."""
    env = Reach()
    assert len(defaults.derived_config(env, 4, selection="optimistic").centers[0]) == 4
    with pytest.raises(ValueError, match="not both"):
        defaults.derived_config(env, 4, centers=((0.0, 1.0),))

    class Recommends(Reach):
        recommended_params = {"optimistic": {"alpha": 0.5}, "egreedy": {"epsilon": 0.3}}

    mine = Recommends()
    opt = _numbers(fqjax.default_params(defaults.derived_config(mine, selection="optimistic"), mine))
    base = _numbers(fqjax.default_params(defaults.derived_config(env, selection="optimistic"), env))
    assert opt == {**base, "alpha": 0.5}
    eg = fqjax.default_params(defaults.derived_config(mine, selection="egreedy"), mine)
    assert float(eg.epsilon) == pytest.approx(0.3)


def _median_episode(env):
    """The probe's median episode length, counted step by step (an episode that
    reaches the time limit: T)."""
    _, _, _, terminal, _ = probe_episodes(env, PROBE_EPISODES, 0)
    lengths = []
    for row in terminal:
        hits = [t for t, done in enumerate(row) if done]
        lengths.append(hits[0] + 1 if hits else len(row))
    return float(np.median(lengths)), terminal.shape[1]


def test_an_unbounded_input_spans_the_middle_half_where_random_play_fails_fast():
    """CartPole: random play's median episode ends after 20 of 500 steps (under
    T / 4 = 125), so optimistic spans its two velocities (no declared bound) over the
    probe's 25-75% quantiles, evenly; the position and the angle keep their declared
    ranges, and the other modes keep the 2.5-97.5% rule. docs/defaults_study: 88.7/87.1%
    -> 97.7/96.1% of learners from all 10 starts on development seeds 0/1.

    Catches: the middle half not used where random play fails fast, or used on the
    declared inputs (x at +-2.4 instead of +-4.8: 29%)."""
    require("gymnax")
    env = fqjax.make_env("CartPole-v1")
    med, T = _median_episode(env)
    assert med < T / 4 and derived.fails_fast(env)
    obs = probe_observations(env)
    config = defaults.derived_config(env, selection="optimistic")
    for i in (1, 3):                                 # cart and pole velocity
        lo, hi = np.quantile(obs[:, i], (0.25, 0.75))
        want = np.float32([lo, (lo + hi) / 2, hi])
        np.testing.assert_allclose(config.centers[i], want, rtol=0, atol=1e-6)
    bounds = env.obs_bounds(env.params)
    for i in (0, 2):
        assert config.centers[i] == pytest.approx((bounds[i][0], 0.0, bounds[i][1]))
    wide = defaults.derived_config(env, selection="egreedy").centers
    assert wide[1][0] == pytest.approx(np.quantile(obs[:, 1], 0.025), abs=1e-6)
    assert wide[1][0] < config.centers[1][0]


class _EndsAt(Reach):
    """Reach with its input undeclared and every episode ending at a terminal after
    exactly ``ends`` steps, whatever the commands."""
    ends = 40

    def obs_bounds(self, params):
        return ((-np.inf, np.inf),)

    def step(self, state, command, key, noise, params):
        new, obs, reward, _ = super().step(state, command, key, noise, params)
        done = new.t >= self.ends
        return new.replace(done=done), obs, reward, done


def _wide_and_middle(env):
    """The optimistic centres of ``env``'s one input, and those of the probe's
    2.5-97.5% and 25-75% quantiles (6 sets, float32 as Config keeps them)."""
    obs = probe_observations(env)[:, 0]
    got = np.asarray(defaults.derived_config(env, selection="optimistic").centers[0])
    spread = [np.float32(np.linspace(*np.quantile(obs, q), 6)) for q in ((0.025, 0.975), (0.25, 0.75))]
    return got, spread


@pytest.mark.parametrize("ends, fails", [(9, True), (10, False), (40, False)])
def test_an_unbounded_input_keeps_the_wide_range_where_random_play_lasts(ends, fails):
    """An undeclared input spans the probe's 25-75% quantiles only where the median
    episode ends in fewer than T / 4 = 10 of Reach's 40 steps (9), and 2.5-97.5%, as
    in every other mode, where it lasts (10, 40): the middle half hurt the lasting
    tasks (a park env 45-48% -> 21-28%, MountainCar with its velocity undeclared
    69-73% -> 53-55%).

    Catches: the middle half applied whatever random play does, or the threshold
    moved off a quarter of the trial."""
    env = type("EndsAt", (_EndsAt,), {"ends": ends})()
    med, T = _median_episode(env)
    assert med == ends and T == 40
    assert derived.fails_fast(env) == fails
    got, (wide, middle) = _wide_and_middle(env)
    np.testing.assert_allclose(got, middle if fails else wide, rtol=0, atol=1e-6)
    assert not np.allclose(wide, middle)


def test_the_probe_is_kept_and_cannot_be_changed():
    """A sweep asks for every configuration's defaults: the probe runs once per env
    object, and what it keeps is read-only."""
    env = Reach()
    first = probe_episodes(env)
    assert all(a is b for a, b in zip(first, probe_episodes(env)))
    with pytest.raises(ValueError):
        first[2][0, 0] = 5.0
    assert probe_episodes(Reach())[2] is not first[2]      # another object, its own probe
    np.testing.assert_array_equal(probe_episodes(Reach())[2], first[2])


def test_a_user_env_learns_at_its_derived_defaults():
    """Reach at ``default_config(env, selection="optimistic")`` and ``default_params``,
    nothing set: the paper's protocol, 64 learners. docs/defaults_study: 99.2% of 1024
    fresh learners' best FCSs succeed from both test starts (payoff pick); measured
    here 64/64 (seed 0, re-test pick). The bar, 90%, is what issue 23 asks of a user's
    env.

    Catches: a derived default that stops a small task learning (e.g. an odd set count,
    which puts a centre on the target: 0% with 3 or 5 sets)."""
    env = Reach()
    config = fqjax.default_config(env, selection="optimistic")
    assert tuple(len(c) for c in config.centers) == (6,)     # the pilot keeps 6 (a tie with 4)
    r = fqjax.train(0, config, fqjax.default_params(config, env), 64, env)
    _, suc = fqjax.evaluate(r)
    assert suc.all(axis=1).mean() >= 0.9, suc.all(axis=1).mean()
