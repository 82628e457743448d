"""The chase-ball environment: brax interface, wrappers, dynamics, camera, reward."""
import math

import brax.envs
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.wrappers import training

import fqjax_envs as envs
from fqjax_envs import PAPER_POSES, ChaseBall, EnvParams

DEG = math.pi / 180
QUIET = EnvParams(motion_noise=0.0, heading_noise=0.0, sense_noise_d=0.0,
                  sense_noise_angle=0.0)


def test_registered_with_brax():
    import fqjax  # noqa: F401  (importing fqjax registers it too)
    env = brax.envs.get_environment("chase_ball")
    assert isinstance(env, ChaseBall)
    assert env.observation_size == 3 and env.action_size == 6
    assert "Spec sheet" in envs.chase_ball.__doc__


def test_brax_training_wrappers_run():
    env = training.wrap(ChaseBall(), episode_length=20)
    state = jax.jit(env.reset)(jax.random.split(jax.random.PRNGKey(0), 8))
    step = jax.jit(env.step)
    for _ in range(30):   # past the episode length: auto-reset kicks in
        state = step(state, jnp.tile(jnp.eye(6)[0], (8, 1)))   # float preferences
    assert state.obs.shape == (8, 3) and state.reward.shape == (8,)
    assert np.all(np.isfinite(np.asarray(state.obs)))
    assert "truncation" in state.info and "steps" in state.info


def test_int_and_float_actions_agree():
    env = ChaseBall()
    s0 = env.reset(jax.random.PRNGKey(1))
    for k in range(6):
        a = env.step(s0, jnp.int32(k))
        b = env.step(s0, jnp.eye(6)[k] * 3.0 - 1.0)
        np.testing.assert_array_equal(a.obs, b.obs)
    nan = env.step(s0, jnp.full(6, jnp.nan))
    assert np.all(np.isfinite(np.asarray(nan.obs)))
    clipped = env.step(s0, jnp.int32(99))
    np.testing.assert_array_equal(clipped.obs, env.step(s0, jnp.int32(5)).obs)
    with pytest.raises(ValueError, match="shape"):
        env.step(s0, jnp.ones(4))


def test_commands_move_as_documented():
    noise = jnp.zeros(5)
    pose = jnp.array([100.0, 50.0, 0.0])
    for k, (dx, dh) in enumerate([(4.0, 0), (3.0, 4 * DEG), (3.0, -4 * DEG), (0, 9 * DEG),
                                  (0, -9 * DEG), (0, 0)]):
        s, _ = envs.reset_to(pose, QUIET, jnp.zeros(3))
        s, _, _, _ = envs.step_command(s, k, QUIET, noise)
        dist = float(jnp.hypot(s.pose[0] - 100.0, s.pose[1] - 50.0))
        assert dist == pytest.approx(dx, abs=1e-4), k
        assert float(s.pose[2]) == pytest.approx(dh, abs=1e-6), k


def test_test_poses_need_opposite_turns():
    for pose, sign, deg in zip(PAPER_POSES, (+1, -1), (42, 50)):
        _, obs = envs.reset_to(jnp.array(pose), QUIET, jnp.zeros(3))
        assert np.sign(float(obs[1])) == sign
        assert abs(float(obs[1])) / DEG == pytest.approx(deg, abs=1.0)


def test_success_reward_and_payoff():
    # Start just behind the ball, facing it and the goal: one step forward succeeds.
    s, _ = envs.reset_to(jnp.array([97.0, 125.0, 0.0]), QUIET, jnp.zeros(3))
    s, obs, r, term = envs.step_command(s, 0, QUIET, jnp.zeros(5))
    assert bool(term) and bool(s.success)
    # +1 for success; the step took the robot from 2 cm before p* to 6 cm past it.
    assert float(r) == pytest.approx(1.0 - 0.04, abs=1e-5)
    assert float(envs.payoff(s, QUIET, 100)) == pytest.approx(1 - 0.5 / 100)
    # From the wrong side: terminal but no success, payoff from progress only.
    s, _ = envs.reset_to(jnp.array([143.0, 125.0, math.pi]), QUIET, jnp.zeros(3))
    s, _, r, term = envs.step_command(s, 0, QUIET, jnp.zeros(5))
    assert bool(term) and not bool(s.success) and float(r) < 1.0
    assert 0.0 <= float(envs.payoff(s, QUIET, 100)) <= 0.5


def test_potential_reward_telescopes():
    env_params = QUIET
    s, _ = envs.reset_to(jnp.array(PAPER_POSES[0]), env_params, jnp.zeros(3))
    total = 0.0
    s0 = s
    for k in [3, 3, 0, 0, 0, 1, 0]:
        s, _, r, _ = envs.step_command(s, k, env_params, jnp.zeros(5))
        total += float(r)
    phi = lambda st: float(envs.chase_ball._potential(*envs.chase_ball._true_relative(  # noqa
        st.pose, env_params)))
    assert total == pytest.approx(phi(s) - phi(s0), abs=1e-5)


def test_camera_holds_last_seen_value():
    p = QUIET
    # Pose A: the ball is 42 deg left, outside the +-28 deg view.
    s, obs0 = envs.reset_to(jnp.array(PAPER_POSES[0]), p, jnp.zeros(3))
    s, obs1, _, _ = envs.step_command(s, 0, p, jnp.zeros(5))   # move forward, ball unseen
    assert float(obs1[1]) == pytest.approx(float(obs0[1]))     # held
    assert int(s.unseen[0]) == 1
    s_off, _ = envs.reset_to(jnp.array(PAPER_POSES[0]), p.replace(camera=False), jnp.zeros(3))
    _, obs_off, _, _ = envs.step_command(s_off, 0, p.replace(camera=False), jnp.zeros(5))
    assert float(obs_off[1]) != pytest.approx(float(obs0[1]))  # camera off: always seen
    # Out-of-view readings get noisier with time unseen.
    noisy = EnvParams()
    s, _ = envs.reset_to(jnp.array(PAPER_POSES[0]), noisy, jnp.zeros(3))
    n = jnp.array([0.0, 0.0, 0.0, 1.0, 0.0])
    s1, o1, _, _ = envs.step_command(s, 5, noisy, n)
    s2, o2, _, _ = envs.step_command(s1, 5, noisy, n)
    assert abs(float(o2[1] - s.memory[1])) > abs(float(o1[1] - s.memory[1])) > 0


@pytest.mark.slow   # 18 s: brax's PPO trainer, a peer, not fqjax
def test_ppo_smoke():
    """brax's own PPO trainer runs unchanged on chase_ball (tiny budget)."""
    from brax.training.agents.ppo import train as ppo
    _, params, metrics = ppo.train(
        environment=ChaseBall(), num_timesteps=2048, episode_length=50, num_envs=16,
        batch_size=16, num_minibatches=2, unroll_length=8, num_updates_per_batch=1,
        num_evals=2, seed=0)
    assert "eval/episode_reward" in metrics
