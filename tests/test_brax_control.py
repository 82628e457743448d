"""brax's inverted_pendulum through fqjax_envs.brax_control.BraxControlEnv: the protocol,
payoff and success (a hand-written controller balances it, no force lets it fall), and a
short learning run (slow tier)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fqjax
from fqjax_envs.brax_control import BraxControlEnv


@pytest.fixture(scope="module")
def env():
    return fqjax.make_env("inverted_pendulum")


def _episodes(env, gains, n=6):
    """(payoff, success) of the linear law ``u = clip(gains . obs, -1, 1)`` from n of
    brax's random starts (key 0)."""
    p = env.params

    def run(key):
        s, obs = env.reset(env.random_start(key, p), key, jnp.zeros(0), p)

        def body(c, k):
            s, obs = c
            s2, obs2, _, _ = env.step(s, jnp.clip(gains @ obs, -1.0, 1.0)[None], k,
                                      jnp.zeros(0), p)
            s2 = jax.tree.map(lambda a, b: jnp.where(s.terminal, a, b), s, s2)
            return (s2, obs2), None
        (s, _), _ = jax.lax.scan(body, (s, obs), jax.random.split(key, env.max_steps))
        return env.payoff(s, p), env.success(s, p)
    out = jax.jit(jax.vmap(run))(jax.random.split(jax.random.PRNGKey(0), n))
    return tuple(np.asarray(x) for x in out)


def test_inverted_pendulum_is_a_continuous_task(env):
    assert isinstance(env, BraxControlEnv) and env.max_steps == 1000
    assert env.obs_names == ("cart_position", "pole_angle", "cart_velocity", "pole_velocity")
    assert env.action_names == ("force",) and env.action_bounds(env.params) == ((-1.0, 1.0),)
    assert fqjax.make_env(**env.spec) == env
    config = fqjax.default_config(env, selection="optimistic", pilot=False)
    assert config.inference == "blend" and config.actions == ((-1.0,), (0.0,), (1.0,))
    with pytest.raises(ValueError, match="not adapted"):
        BraxControlEnv("inverted_double_pendulum")


def test_a_pd_law_balances_it_and_no_force_does_not(env):
    """u = 0.2 x + 5 theta + 0.3 x' + theta' holds the pole all 1000 steps from every
    start (payoff 1, success); with no force it falls within 100 steps."""
    payoff, success = _episodes(env, jnp.array([0.2, 5.0, 0.3, 1.0]))
    assert success.all() and (payoff == 1.0).all()
    payoff, success = _episodes(env, jnp.zeros(4))
    assert not success.any() and (payoff < 0.1).all()


@pytest.mark.slow
def test_inverted_pendulum_learns_within_sixty_trials(env):
    """Most of 64 learners balance from all 10 test starts after 6 blocks (60 trials;
    96.5% of 256 at seed 100, docs/continuous.md); ~3 min on 2 cores."""
    config = fqjax.default_config(env, selection="optimistic", pilot=False, blocks=6)
    _, success = fqjax.evaluate(fqjax.train(7, config, None, 64, env))
    assert success.all(axis=1).mean() >= 0.8
