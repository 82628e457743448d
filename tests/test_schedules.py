"""Exploration schedules (``Config.explore``, ``Params.explore_final``): the factor at
named trials against closed forms written here (not optax), and the trainer applying
it trial by trial (against a trial-by-trial oracle that is given the rates of each
trial explicitly, computed from those closed forms)."""
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fqjax
from fqjax import keys
from fqjax.learner import schedules
from fqjax.learner.randoms import draw_trial, step_uniforms
from fqjax.learner.state import fired_dtype, init
from fqjax.learner.trial import trial, trial_start
from fqjax.population.params import broadcast_params


def closed_form(kind, t, config, final):
    """The documented factor on the exploration rate in trial ``t`` (float64): 1 at
    trial 0, ``final`` from the first trial of the last block (T = num_trials -
    trials_per_block) on; linearly, or along a half cosine, in between."""
    final = np.asarray(final, np.float64)
    if kind == "constant":
        return np.ones_like(final)
    T = config.num_trials - config.trials_per_block
    x = min(t, T) / T
    if kind == "linear":
        return 1.0 + (final - 1.0) * x
    return final + (1.0 - final) * (1.0 + math.cos(math.pi * x)) / 2.0


@pytest.mark.parametrize("final", [0.0, 0.3, 1.0])
@pytest.mark.parametrize("kind", ["linear", "cosine"])
def test_factor_at_named_trials(kind, final):
    """Trial 0: 1; the midpoint of the decay: (1 + final)/2 (both shapes); the first
    trial of the last block and every later one: exactly float32(final) (so
    explore_final = 0 makes the last block greedy, and 1 keeps the rate constant);
    every trial: the closed form. Python ints and traced int32 (the trainer's) alike.

    Catches: ``decay_trials`` returning ``config.num_trials`` (final only at the end);
    linear and cosine swapped."""
    config = fqjax.Config(explore=kind, blocks=5, trials_per_block=4)   # 20 trials
    T = config.num_trials - config.trials_per_block                    # 16
    params = fqjax.Params(explore_final=final)
    named = {0: 1.0, T // 2: (1.0 + final) / 2.0, T: final, config.num_trials - 1: final}
    for t, want in named.items():
        np.testing.assert_allclose(np.float32(schedules.explore_scale(t, params, config)),
                                   want, atol=2e-7, err_msg=f"t={t}")
    traced = jax.jit(lambda t: schedules.explore_scale(t, params, config))
    for t in range(config.num_trials):
        for got in (schedules.explore_scale(t, params, config), traced(jnp.int32(t))):
            got = np.float32(got)
            if t >= T:
                assert got == np.float32(final), (t, got)
            np.testing.assert_allclose(got, closed_form(kind, t, config, final), atol=2e-7,
                                       err_msg=f"t={t}")
    if kind == "cosine":   # the quarter point tells the shapes apart
        np.testing.assert_allclose(np.float32(schedules.explore_scale(T // 4, params, config)),
                                   final + (1 - final) * (1 + math.sqrt(0.5)) / 2, atol=2e-7)


def test_constant_keeps_params_as_they_are():
    """``explore="constant"`` (the default of every mode but optimistic): factor 1 and
    ``at_trial`` returns the params unchanged, at every trial.

    Catches: a constant schedule that decays (e.g. ``explore_scale`` without its
    constant branch)."""
    config = fqjax.Config(blocks=3, trials_per_block=2)
    assert config.explore == "constant"
    params = fqjax.Params(epsilon=0.3, p_mut=0.2, explore_final=0.0)
    for t in (0, 2, 5):
        assert schedules.explore_scale(t, params, config) == 1.0
        assert schedules.at_trial(params, t, config) is params


@pytest.mark.parametrize("kind", ["linear", "cosine"])
def test_at_trial_scales_epsilon_and_p_mut_and_nothing_else(kind):
    """``at_trial`` multiplies epsilon and p_mut (each learner's by its own
    explore_final's factor) and leaves every other leaf, env leaves included, as it
    was, with per-learner (f32[N]) leaves as the trainer passes them.

    Catches: ``at_trial`` scaling only epsilon (p_mut unscaled); scaling another
    field; using another learner's explore_final."""
    config = fqjax.Config(explore=kind, blocks=4, trials_per_block=3)
    n = 3
    base = fqjax.default_params().replace(
        alpha=0.3, beta=0.9, gamma=0.7, lambda_=0.6, chi=0.4, eta=2.0, nu=3.0, dq0=1e-3,
        p_mut=np.array([0.9, 0.5, 0.2]), epsilon=np.array([0.8, 0.4, 1.0]),
        xcs_eps=0.02, f_init=0.3, q_init=0.1, phi_min=0.01, q_max=50.0,
        explore_final=np.array([0.0, 0.5, 1.0]))
    params = jax.device_get(broadcast_params(base, n))
    T = config.num_trials - config.trials_per_block
    for t in (0, 1, T // 2, T - 1, T, config.num_trials - 1):
        got = jax.device_get(schedules.at_trial(params, t, config))
        factor = closed_form(kind, t, config, params.explore_final)
        np.testing.assert_allclose(got.epsilon, params.epsilon * factor, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(got.p_mut, params.p_mut * factor, rtol=1e-6, atol=1e-7)
        if 0 < t < T:    # a decaying trial: the rates really moved
            assert np.all(got.epsilon[:2] < params.epsilon[:2])
        assert jax.tree.structure(got) == jax.tree.structure(params)
        for (path, a), b in zip(jax.tree_util.tree_flatten_with_path(got)[0],
                                jax.tree.leaves(params)):
            name = jax.tree_util.keystr(path)
            if name not in (".epsilon", ".p_mut"):
                np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=name)


# --- the trainer, trial by trial -----------------------------------------------------


@functools.lru_cache(maxsize=8)
def _trial_program(config, env):
    """One trial of a batch of learners (vmap of learner.trial): the numbers
    ``fqjax.run_trial`` uses, with the trial's key and start from the protocol, and
    the trial's params given explicitly (no schedule inside)."""
    def one(lkey, state, t, p):
        tkey = keys.trial_key(lkey, t)
        rand = draw_trial(tkey, config, env)
        k_ga = keys.trial_keys(tkey)[0]
        start = trial_start(rand, t, p, config, env)
        state, out = trial(rand, lambda s: step_uniforms(k_ga, s, config), state, start, p,
                           config, env)
        return state, out, rand.u_ga
    return jax.jit(jax.vmap(one, in_axes=(0, 0, None, 0)))


def oracle_trials(config, params_b, lkeys, trials, state=None, env=None):
    """Plays ``trials`` (trial numbers of ``config``'s protocol) one by one, trial t
    with epsilon and p_mut = float32(rate x closed_form(t)) computed here; from
    ``state`` (learner-first) or a fresh init. Returns (final state, [(state before,
    TrialOutput, GA uniforms)] per trial), learner-first."""
    env = fqjax.make_env("chase_ball") if env is None else env
    program = _trial_program(config.replace(blocks=1, explore="constant", best="payoff"), env)
    if state is None:
        fired = fired_dtype(config.num_trials * env.max_steps)
        state = jax.vmap(lambda k, p: init(k, p, config, fired))(lkeys, params_b)
    per_trial = []
    for t in trials:
        factor = closed_form(config.explore, t, config, params_b.explore_final)
        p = params_b.replace(
            epsilon=np.asarray(params_b.epsilon, np.float32) * factor.astype(np.float32),
            p_mut=np.asarray(params_b.p_mut, np.float32) * factor.astype(np.float32))
        new, out, u_ga = jax.device_get(program(lkeys, state, jnp.int32(t), p))
        per_trial.append((jax.device_get(state), out, u_ga))
        state = new
    return jax.device_get(state), per_trial


def stack(per_trial, name):
    """[N, trials] (or [N, trials, rules]) of one TrialOutput field."""
    return np.stack([np.asarray(getattr(out, name)) for _, out, _ in per_trial], axis=1)


def assert_trials_match(result_rows, state, per_trial, first=0):
    """The trainer's trials from ``first`` on equal the oracle's: every decision and
    payoff exactly; the float tables to within last bits (vmap vs the trainer's
    learner-last layout reorders float sums: tests/test_pure.py measures it)."""
    r = result_rows
    n_t = len(per_trial)
    for name in ("payoff", "success", "steps"):
        np.testing.assert_array_equal(np.asarray(getattr(r, name))[:, first:first + n_t],
                                      stack(per_trial, name), err_msg=name)
    np.testing.assert_array_equal(r.state.winners, state.winners)
    np.testing.assert_array_equal(r.state.fired, state.fired)
    np.testing.assert_allclose(r.state.q, state.q, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(r.state.fitness, state.fitness, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(r.state.dq, state.dq, rtol=1e-4, atol=1e-6)


E2E = {
    # optimistic = egreedy with its defaults (explore="cosine"); the rate is epsilon
    "optimistic": fqjax.Config(selection="optimistic", blocks=4, trials_per_block=2),
    # paper: the rate is p_mut (the GA's mutation)
    "paper": fqjax.Config(selection="paper", explore="linear", blocks=4, trials_per_block=2),
}


@pytest.mark.parametrize("mode", list(E2E))
def test_trainer_applies_the_schedule_trial_by_trial(mode):
    """``fqjax.train`` with a decaying schedule, per-learner rates and explore_final
    (two learners decaying 1 -> 0, one 0.6 -> 0.15), against the oracle playing each
    trial with the rate of the closed form: equal payoffs, successes, steps, last
    block's FCSs and final winners and fire counts, tables to last bits, best FCS.
    Then the documented consequence, on the trainer's own FCSs: with explore_final 0
    every trial of the last block is greedy (optimistic: argmax q, ties to the lowest;
    paper: the roulette on fitness with no mutation), while trial 0 was not.

    Catches: the trainer calling ``schedules.at_trial(params_last, t + 1, config)``;
    the trainer not applying the schedule (``params_t = params_last``); ``_programs``
    sharing one blocks=1 program across lengths when a schedule spans them (the
    decay then ends after trial 0)."""
    config = E2E[mode]
    n = 3
    rate = {"epsilon": np.array([1.0, 1.0, 0.6])} if mode == "optimistic" else {
        "p_mut": np.array([1.0, 0.9, 0.6])}
    params = fqjax.default_params(config).replace(
        alpha=np.array([0.1, 0.3, 0.2]), explore_final=np.array([0.0, 0.0, 0.25]), **rate)
    last_fcs = []
    r = fqjax.train(7, config, params, n, callback=lambda b, o: last_fcs.append(o.winners))
    pb = jax.device_get(broadcast_params(params, n))
    lkeys = fqjax.keys.learner_keys(jnp.asarray(r.key), jnp.arange(n))
    state, per_trial = oracle_trials(config, pb, lkeys, range(config.num_trials))
    assert_trials_match(r, state, per_trial)
    tpb = config.trials_per_block
    winners = stack(per_trial, "winners")
    np.testing.assert_array_equal(last_fcs[-1], winners[:, -tpb:])
    np.testing.assert_array_equal(r.best_payoff, r.payoff[:, -tpb:].max(1))

    def exploit(before, u):
        """The FCS the mode picks with the rate 0 (per learner), in NumPy: optimistic
        the argmax of q (ties to the lowest), paper the roulette on fitness
        (f32[rules, actions] > 0 here) drawn with the wheel uniform u[0]."""
        if mode == "optimistic":
            return np.argmax(before.q, axis=-1)
        cum = np.cumsum(before.fitness, axis=-1, dtype=np.float32)
        return np.sum(cum <= (u[:, 0] * cum[..., -1])[..., None], axis=-1)

    for j in range(tpb):   # the last block, on the trainer's FCSs
        before, _, u = per_trial[config.num_trials - tpb + j]
        np.testing.assert_array_equal(last_fcs[-1][:2, j], exploit(before, u)[:2],
                                      err_msg=f"last block, trial {j}: not greedy")
    before, out, u = per_trial[0]   # trial 0 explores at full rate
    assert np.mean(np.asarray(out.winners)[:2] != exploit(before, u)[:2]) > 0.5
