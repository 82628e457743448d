"""The JAX learner against the plain-NumPy reference, trial by trial and step by step."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fqjax
from fqjax_envs import ChaseBall
from fqjax.testing import reference as ref
from fqjax.keys import TAG_GA_STEP
from fqjax.learner.state import init
from fqjax.learner.trial import run_trial

CONFIGS = {
    "default": {},
    "egreedy": {"selection": "egreedy"},
    "xcs": {"selection": "xcs"},
    "ga_step": {"ga_period": "step"},
    "target_q": {"target": "q"},
    "action_set": {"credit": "action_set"},
    "max": {"inference": "max"},
    "blend": {"inference": "blend"},
    "weighted_power": {"fitness_update": "weighted", "accuracy": "power"},
    "signed_average": {"accuracy": "signed", "dq_estimate": "average"},
    "power_average": {"accuracy": "power", "dq_estimate": "average", "credit": "action_set"},
    "min_trapezoid": {"tnorm": "min", "membership": "trapezoid"},
    "gaussian_step_q": {"membership": "gaussian", "ga_period": "step", "target": "q"},
}


def random_inputs(key, config, max_steps):
    """Exactly the random numbers run_trial draws from ``key``."""
    k_ga, k_reset, k_noise = jax.random.split(key, 3)
    m = config.num_rules
    u_ga = jax.random.uniform(k_ga, (3, m), jnp.float32)
    reset_noise = jax.random.normal(k_reset, (3,), jnp.float32)
    step_noise = jax.random.normal(k_noise, (max_steps, 5), jnp.float32)
    k_step = jax.random.fold_in(k_ga, TAG_GA_STEP)   # the GA's per-step stream (fqjax.keys)
    u_step = jnp.stack([jax.random.uniform(jax.random.fold_in(k_step, t), (3, m), jnp.float32)
                        for t in range(max_steps)])
    return [np.asarray(x) for x in (u_ga, reset_noise, step_noise, u_step)]


def params_for_test():
    # Sharp accuracy and a visible dq0 so fitness really varies across actions.
    return fqjax.default_params().replace(nu=50.0, dq0=1e-3, epsilon=0.3, alpha=0.3)


def run_both(config, params, max_steps, trials, seed=0):
    env = ChaseBall(max_steps=max_steps)
    trial = jax.jit(run_trial, static_argnums=(4, 5))
    key = jax.random.PRNGKey(seed)
    state = init(key, params, config)
    learner = ref.Learner(config, ref.params_dict(params), max_steps)   # its own init
    np.testing.assert_array_equal(np.asarray(state.q), learner.q)
    np.testing.assert_array_equal(np.asarray(state.fitness), learner.f)
    np.testing.assert_array_equal(np.asarray(state.dq), learner.dq)
    for t in range(trials):
        tkey = jax.random.fold_in(key, t)
        pose = ref.PAPER_POSES[t % 2]
        state, out = trial(tkey, state, jnp.asarray(pose, jnp.float32), params, config, env)
        u_ga, reset_noise, step_noise, u_step = random_inputs(tkey, config, max_steps)
        r = learner.trial(pose, u_ga, reset_noise, step_noise, u_step)
        yield t, state, out, learner, r


def assert_same(state, out, learner, r, where):
    np.testing.assert_array_equal(np.asarray(out.winners), r["winners"], err_msg=where)
    assert int(out.steps) == r["steps"], where
    assert bool(out.success) == r["success"], where
    np.testing.assert_allclose(float(out.payoff), r["payoff"], rtol=1e-4, atol=1e-5, err_msg=where)
    np.testing.assert_allclose(np.asarray(state.q), learner.q, rtol=1e-4, atol=1e-5, err_msg=where)
    np.testing.assert_allclose(np.asarray(state.fitness), learner.f, rtol=1e-4, atol=1e-5,
                               err_msg=where)
    np.testing.assert_allclose(np.asarray(state.dq), learner.dq, rtol=1e-3, atol=1e-6,
                               err_msg=where)
    np.testing.assert_array_equal(np.asarray(state.fired), learner.fired, err_msg=where)
    np.testing.assert_array_equal(np.asarray(state.winners), learner.winners, err_msg=where)


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_trials_match_reference(name):
    config = fqjax.Config(**CONFIGS[name])
    for t, state, out, learner, r in run_both(config, params_for_test(), 100, trials=4):
        assert_same(state, out, learner, r, f"{name}, trial {t}")


#: Numbers the default parity cases never reach: initial q and fitness of their own,
#: a threshold on rule activity, q pressed against its clip, the camera off.
EDGES = {
    "init_values": dict(q_init=0.02, f_init=0.3),
    "phi_min": dict(phi_min=0.05),
    "q_clip": dict(q_max=0.005, q_init=0.004, alpha=0.9, beta=1.0),
    "camera_off": dict(camera=False),
}


@pytest.mark.parametrize("name", sorted(EDGES))
@pytest.mark.parametrize("selection", ["paper", "egreedy"])
def test_edge_params_match_reference(name, selection):
    kw = dict(EDGES[name])
    camera = kw.pop("camera", True)
    params = params_for_test().replace(**kw)
    params = params.replace(env=params.env.replace(camera=camera))
    config = fqjax.Config(selection=selection)
    clipped = False
    for t, state, out, learner, r in run_both(config, params, 100, trials=3, seed=11):
        assert_same(state, out, learner, r, f"{name}, {selection}, trial {t}")
        clipped |= bool(np.any(np.abs(learner.q) >= float(params.q_max) - 1e-9))
    if name == "q_clip":
        assert clipped, "the q guard was never reached"


@pytest.mark.parametrize("name", ["default", "ga_step"])
def test_step_by_step_matches_reference(name):
    """After step k of a trial (a trial cut at k steps: the first step, the first
    trace carried over, and two longer ones), the tables agree. (Each k is a program
    of its own: the trial length is static.)"""
    config = fqjax.Config(**CONFIGS[name])
    params = params_for_test()
    for k in (1, 2, 5, 13):
        for t, state, out, learner, r in run_both(config, params, k, trials=2, seed=k):
            assert_same(state, out, learner, r, f"{name}, {k} steps, trial {t}")


def test_firing_strengths_match_reference():
    config = fqjax.Config()
    rng = np.random.default_rng(0)
    obs = np.stack([rng.uniform(0, 300, 200), rng.uniform(-np.pi, np.pi, 200),
                    rng.uniform(-np.pi, np.pi, 200)], 1).astype(np.float32)
    got = np.asarray(jax.vmap(lambda o: fqjax.firing_strengths(o, config))(obs))
    want = np.stack([ref.firing(o, config) for o in obs])
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("name", ["default", "ga_step", "target_q"])
def test_trainer_matches_per_learner_trials_and_reference(name):
    """The trainer's learner-last batched program against the per-learner path and
    the NumPy reference, with the trainer's own keys (learner i, trial t)."""
    from fqjax.keys import TAG_TRIAL
    config = fqjax.Config(blocks=1, trials_per_block=4, **CONFIGS[name])
    params = params_for_test()
    result = fqjax.train(0, config, params, num_learners=3)
    env = ChaseBall()
    trial = jax.jit(run_trial, static_argnums=(4, 5))
    root = jax.random.PRNGKey(0)
    for i in range(3):
        lkey = jax.random.fold_in(root, i)
        state = init(lkey, params, config)
        learner = ref.Learner(config, ref.params_dict(params), 100)
        for t in range(4):
            tkey = jax.random.fold_in(jax.random.fold_in(lkey, TAG_TRIAL), t)
            pose = env.test_poses[t % 2]
            state, out = trial(tkey, state, jnp.asarray(pose, jnp.float32), params, config, env)
            u_ga, reset_noise, step_noise, u_step = random_inputs(tkey, config, 100)
            r = learner.trial(pose, u_ga, reset_noise, step_noise, u_step)
            assert int(result.steps[i, t]) == int(out.steps) == r["steps"]
            np.testing.assert_allclose(result.payoff[i, t], float(out.payoff), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(result.state.q[i], np.asarray(state.q), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(result.state.q[i], learner.q, rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(result.state.fitness[i], learner.f, rtol=1e-4, atol=1e-5)
        np.testing.assert_array_equal(result.state.fired[i], learner.fired)
        np.testing.assert_array_equal(result.best_fcs[i].shape, (27,))
