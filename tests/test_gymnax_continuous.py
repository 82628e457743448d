"""gymnax's continuous-action tasks through fqjax_envs.GymnaxContinuousEnv: the action
space, payoff and success (checked with hand-written controllers that do and do not
solve them), and a run through the trainer."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fqjax
from _optional import require

require("gymnax")

from fqjax_envs.gymnax_continuous import GymnaxContinuousEnv  # noqa: E402


def _episodes(env, policy, n=16):
    """n episodes of ``policy(obs) -> f32[1]`` from the env's random starts (key 0):
    (payoff, success, return, steps) per episode."""
    p = env.params

    def run(key):
        s, obs = env.reset(env.random_start(key, p), key, jnp.zeros(0), p)

        def body(c, k):
            s, obs = c
            s2, obs2, _, _ = env.step(s, policy(obs), k, jnp.zeros(0), p)
            s2 = jax.tree.map(lambda a, b: jnp.where(s.terminal, a, b), s, s2)
            return (s2, obs2), None
        (s, _), _ = jax.lax.scan(body, (s, obs), jax.random.split(key, env.max_steps))
        return env.payoff(s, p), env.success(s, p), s.ret, s.t
    out = jax.jit(jax.vmap(run))(jax.random.split(jax.random.PRNGKey(0), n))
    return tuple(np.asarray(x) for x in out)


def swing_up(obs):
    """Energy pumping to the top (E = w^2 / 2 + 15 cos(theta) reaches 15 there), then a
    PD law within 26 degrees of it."""
    c, s, w = obs[0], obs[1], obs[2]
    pump = 2.0 * jnp.sign((15.0 - (0.5 * w ** 2 + 15.0 * c)) * w + 1e-6)
    hold = jnp.clip(-8.0 * jnp.arctan2(s, c) - 1.5 * w, -2.0, 2.0)
    return jnp.where(c > 0.9, hold, pump)[None]


def test_make_env_gives_the_continuous_adapter():
    pend = fqjax.make_env("Pendulum-v1")
    assert isinstance(pend, GymnaxContinuousEnv) and not hasattr(pend, "command_names")
    assert pend.action_names == ("torque",) and pend.action_bounds(pend.params) == ((-2.0, 2.0),)
    assert pend.obs_names == ("cos_theta", "sin_theta", "theta_dot") and pend.max_steps == 200
    assert fqjax.make_env(**pend.spec) == pend
    mcc = fqjax.make_env("MountainCarContinuous-v0", hold_fraction=0.5)
    assert mcc.action_bounds(mcc.params) == ((-1.0, 1.0),) and mcc.max_steps == 999
    assert fqjax.make_env(**mcc.spec) == mcc and mcc.spec["hold_fraction"] == 0.5
    with pytest.raises(ValueError, match="hold_fraction"):
        fqjax.make_env("Pendulum-v1", hold_fraction=0.0)
    from fqjax_envs.gymnax_env import GymnaxEnv
    with pytest.raises(ValueError, match="Box actions"):       # the discrete adapter refuses it
        GymnaxEnv("Pendulum-v1")


def test_pendulum_success_is_held_upright_and_payoff_is_the_return():
    """A swing-up controller holds the pole within 0.3 rad of the top over the last 50
    steps from every start; no torque never does; payoff = 1 + R / (200 x 16.27)."""
    env = fqjax.make_env("Pendulum-v1")
    worst = math.pi ** 2 + 0.1 * 64 + 0.001 * 4
    for policy, solves in ((swing_up, True), (lambda o: jnp.zeros(1), False)):
        payoff, success, ret, steps = _episodes(env, policy)
        assert (steps == 200).all() and success.all() == solves and success.any() == solves
        np.testing.assert_allclose(payoff, 1 + ret / (200 * worst), rtol=1e-5)
    strict = fqjax.make_env("Pendulum-v1", hold_fraction=0.9)   # up from the 21st step on
    assert not _episodes(strict, swing_up)[1].all()


def test_mountain_car_continuous_pays_over_half_exactly_when_it_reaches_the_flag():
    env = fqjax.make_env("MountainCarContinuous-v0")
    payoff, success, ret, steps = _episodes(env, lambda o: jnp.sign(o[1] + 1e-6)[None])
    assert success.all() and (payoff > 0.5).all() and (steps < 999).all()
    np.testing.assert_allclose(payoff, (ret + 99.9) / 199.9, rtol=1e-5)
    payoff, success, _, steps = _episodes(env, lambda o: jnp.zeros(1))
    assert not success.any() and (payoff < 0.5).all() and (steps == 999).all()


def test_a_continuous_gymnax_task_trains_and_saves_its_fcs(tmp_path):
    env = fqjax.make_env("Pendulum-v1")
    config = fqjax.default_config(env, selection="optimistic", pilot=False, blocks=1,
                                  trials_per_block=2)
    assert config.actions == ((-2.0,), (0.0,), (2.0,)) and config.inference == "blend"
    result = fqjax.train(0, config, None, 3, env)
    payoff, success = fqjax.evaluate(result)
    assert payoff.shape == (3, env.num_test_starts) and ((0 <= payoff) & (payoff <= 1)).all()
    fqjax.save_fcs(tmp_path / "fcs.json", result, 0)
    from fqjax import deploy
    ctrl = deploy.Controller(deploy.load(tmp_path / "fcs.json"))
    u = ctrl.action(np.array([1.0, 0.0, 0.5], np.float32))
    assert u.shape == (1,) and -2.0 <= u[0] <= 2.0


def test_an_unseen_bonus_sets_the_optimism():
    """MountainCarContinuous-v0: random forces never reach the flag's +100, so q_init is
    one step of it (not the ~0 that the probe's returns give); the tasks whose top
    reward random play sees keep min(U, V)."""
    from fqjax.env.derived import derived_numbers, unseen_bonus
    assert derived_numbers(fqjax.make_env("MountainCarContinuous-v0"))["q_init"] == 100.0
    assert derived_numbers(fqjax.make_env("Pendulum-v1"))["q_init"] == -0.0331
    assert unseen_bonus(-0.1, 100.0, np.array([-0.05, 0.0]))
    assert not unseen_bonus(-0.1, 100.0, np.array([-0.05, 99.0]))
    assert not unseen_bonus(-1.0, 0.0, np.array([-1.0]))        # r_hi <= 0: no bonus


@pytest.mark.slow
def test_mountain_car_continuous_headline_reproduces():
    """docs/continuous.md: ``fqjax train --env MountainCarContinuous-v0 --selection
    optimistic --learners 1000 --seed 2027``: 98.7% [97.8, 99.2] reach the flag from all
    10 test starts (~40 s on 2 cores; lower bound checked)."""
    from fqjax.studies import stats
    env = fqjax.make_env("MountainCarContinuous-v0")
    config = fqjax.default_config(env, selection="optimistic")
    _, success = fqjax.evaluate(fqjax.train(2027, config, None, 1000, env))
    assert stats.wilson_ci(int(success.all(axis=1).sum()), 1000)[1] >= 0.95


def test_the_peers_harness_passes_a_swing_up_and_fails_zero_torque(monkeypatch):
    """sweeps/peers_continuous.py tests rejax's policies with the env's own test starts
    and success: the hand-written swing-up passes from all 10, the zero torque from none
    (a harness that read success or the starts wrongly fails one of the two)."""
    from pathlib import Path
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "sweeps"))
    import peers_continuous
    env = peers_continuous.test_env("Pendulum-v1")
    assert env == fqjax.make_env("Pendulum-v1")
    key = jax.random.PRNGKey(10_000)
    _, up = jax.jit(lambda k: peers_continuous.greedy_test(swing_up, env, k))(key)
    _, zero = jax.jit(lambda k: peers_continuous.greedy_test(
        lambda obs: jnp.zeros((1,), jnp.float32), env, k))(key)
    assert up.shape == zero.shape == (env.num_test_starts,)
    assert np.asarray(up).all() and not np.asarray(zero).any()
