"""The gymnax adapter (``fqjax_envs.GymnaxEnv``) checked against gymnax itself.

The oracle here never calls the adapter: it derives every key from the layout that
``fqjax/keys.py`` documents (with ``jax.random`` directly), draws the start with
gymnax's own ``reset_env``, steps gymnax's own ``step_env``, picks each command
with the learner's fuzzy vote (``fqjax.core``, no env code) from gymnax's
observation, sums gymnax's rewards, and reads termination from gymnax's flag; and
it replays each of the adapter's steps through gymnax's ``step_env`` (long runs
are compared step by step, see ``check_runs``). The payoff and success it expects
are the formulas of the adapter's docstring, from those steps and that flag.
Hand-written FCSs (a bang-bang MountainCar car, an Acrobot pumping energy, a
balancing CartPole) give runs that gymnax itself says succeed, so success=True is
covered, not just failures.
"""
import functools
import itertools
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fqjax
from _optional import require

gymnax = require("gymnax")

from fqjax.core.fcs import one_hot, vote  # noqa: E402  (the learner's inference, no env)
from fqjax.core.fuzzy import firing_strengths  # noqa: E402

# Key tags of fqjax/keys.py's documented layout (written out, not imported).
TAG_TRIAL, TAG_TEST, TAG_START = 1, 2, 7
SEED = 0
RUNS = 10       # the greedy test's runs (num_test_starts)
TRIAL_CFG = dict(blocks=1, trials_per_block=2, selection="egreedy")

# Partitions chosen by hand (no probe of random episodes, one compile per task).
CART_CENTERS = ((-2.4, 2.4), (-1.0, 1.0), tuple(0.02 * k for k in (-3, -1, 1, 3)),
                tuple(0.1 * k for k in (-3, -1, 1, 3)))
CAR_CENTERS = ((-1.2, 0.6), (-1e-3, 1e-3))
ACRO_CENTERS = ((-1.0, 1.0),) * 4 + ((-1.0, 1.0), (-0.01, 0.01))

#: Per task: partitions, a hand-written rule of the FCS (winner from the centres of
#: a rule's sets) and the same policy written on gymnax's observations f32[n, inputs]
#: (None: the vote does not reduce to it exactly).
HAND = {
    # Push towards where the pole is heading (angle + 0.5 angular velocity).
    "CartPole-v1": (CART_CENTERS, lambda x, xd, a, ad: int(a + 0.5 * ad > 0), None),
    # Bang-bang: push the way the car moves (the classic swing to the flag).
    "MountainCar-v0": (CAR_CENTERS, lambda p, v: 2 if v > 0 else 0,
                       lambda o: np.where(o[:, 1] > 0, 2, 0)),
    # Torque with the second joint's velocity (pumps energy into the swing).
    "Acrobot-v1": (ACRO_CENTERS, lambda *o: 2 if o[5] > 0 else 0,
                   lambda o: np.where(o[:, 5] > 0, 2, 0)),
}


#: The per-step reward ranges the docstring gives (not read from the adapter).
REWARD_RANGE = {"CartPole-v1": (0.0, 1.0), "MountainCar-v0": (-1.0, 0.0),
                "Acrobot-v1": (-1.0, 0.0)}


def grid_fcs(centers, rule):
    """Winners i32[rules] of the row-major grid of sets (fqjax.core.fuzzy's order)."""
    return np.array([rule(*(c[i] for c, i in zip(centers, ix)))
                     for ix in itertools.product(*(range(len(c)) for c in centers))], np.int32)


def learner_key(i):
    return jax.random.fold_in(jax.random.PRNGKey(SEED), i)


def greedy_run_keys(lkey, runs=RUNS):
    """(start key, step-noise key) of greedy-test runs 0..runs-1, by the documented
    layout: run key = fold_in(fold_in(lk, TAG_TEST), i), split(2) = (k_reset,
    k_noise), start from fold_in(run key, TAG_START)."""
    rk = [jax.random.fold_in(jax.random.fold_in(lkey, TAG_TEST), i) for i in range(runs)]
    return (jnp.stack([jax.random.fold_in(k, TAG_START) for k in rk]),
            jnp.stack([jax.random.split(k, 2)[1] for k in rk]), rk)


def trial_run_keys(lkey, trials):
    """(start key, step-noise key) of training trials 0..trials-1: trial key =
    fold_in(fold_in(lk, TAG_TRIAL), t), split(3) = (k_ga, k_reset, k_noise)."""
    tk = [jax.random.fold_in(jax.random.fold_in(lkey, TAG_TRIAL), t) for t in range(trials)]
    return (jnp.stack([jax.random.fold_in(k, TAG_START) for k in tk]),
            jnp.stack([jax.random.split(k, 3)[2] for k in tk]))


@functools.lru_cache(maxsize=None)
def oracle(name, config):
    """Runs FCSs on gymnax alone: ``f(start_keys, noise_keys, winners)`` vmapped over
    runs, giving the start state, observations, commands, alive, return, steps and
    gymnax's terminated flag of each run."""
    genv, gp = gymnax.make(name)
    horizon = int(gp.max_steps_in_episode)

    def run(k_start, k_noise, winners):
        obs0, s0 = genv.reset_env(k_start, gp)
        obs0 = jnp.asarray(obs0, jnp.float32)
        mask = one_hot(winners, config.num_actions)

        def body(c, t):
            obs, s, done, ret, steps = c
            a = vote(firing_strengths(obs, config), mask)
            obs2, s2, r, term, _ = genv.step_env(jax.random.fold_in(k_noise, t), s, a, gp)
            live = ~done
            s = jax.tree.map(lambda o, n: jnp.where(live, n, o), s, s2)
            obs = jnp.where(live, jnp.asarray(obs2, jnp.float32), obs)
            c = (obs, s, done | term, ret + jnp.where(live, r, 0.0), steps + live)
            return c, (obs, a, live)

        (_, _, term, ret, steps), (obs, a, alive) = jax.lax.scan(
            body, (obs0, s0, jnp.zeros((), bool), jnp.zeros(()), jnp.zeros((), jnp.int32)),
            jnp.arange(horizon))
        return dict(start=s0, obs=jnp.concatenate([obs0[None], obs]), commands=a,
                    alive=alive, ret=ret, steps=steps, terminated=term)

    f = jax.jit(jax.vmap(run))

    def call(ks, kn, w):    # rows padded to 16: every call shares one compile
        n = len(ks)
        w = jnp.broadcast_to(jnp.asarray(w, jnp.int32), (n, config.num_rules))
        pad = lambda x: jnp.concatenate([x, jnp.repeat(x[:1], -n % 16, 0)])  # noqa: E731
        out = f(pad(jnp.asarray(ks)), pad(jnp.asarray(kn)), pad(w))
        return jax.device_get(jax.tree.map(lambda x: x[:n], out))
    return call


def documented(name, steps, terminated):
    """(payoff, success) by the adapter's docstring, from gymnax's steps and flag."""
    steps, terminated = np.asarray(steps, np.float64), np.asarray(terminated, bool)
    if name == "CartPole-v1":      # steps survived / 500; success: all 500 (truncated)
        return steps / 500, (steps == 500) & ~terminated
    if name == "MountainCar-v0":   # 1 - steps / 200; success: reached the flag
        return 1 - steps / 200, terminated
    # Acrobot: -1 per step, 0 on the last: 1 - (steps - 1) / 500 once it swings up;
    # a run the time limit ends earned -500, payoff 0.
    return np.where(terminated, 1 - (steps - 1) / 500, 0.0), terminated


@functools.lru_cache(maxsize=None)
def one_step_oracle(name):
    """gymnax's step_env on each of a run's states: ``f(states, commands, k_noise)``
    gives (next states, rewards, terminated) for every step t (key fold_in(k_noise, t))
    and gymnax's observation of every state."""
    genv, gp = gymnax.make(name)

    def f(states, commands, k_noise):
        def one(t):
            s = jax.tree.map(lambda x: x[t], states)
            _, s2, r, term, _ = genv.step_env(jax.random.fold_in(k_noise, t), s, commands[t], gp)
            return s2, r, term
        obs = jax.vmap(lambda s: jnp.asarray(genv.get_obs(s, gp), jnp.float32))(states)
        return jax.vmap(one)(jnp.arange(len(commands))) + (obs,)
    return jax.jit(f)


#: Two compiled programs of the same gymnax step round differently (another
#: fusion): Acrobot's chaotic dynamics grow that 1e-7 to 1e-3 within 40 steps, and a
#: policy that chatters at its boundary (the balancing CartPole) flips a command
#: after ~200 steps. So every run is checked step by step (each adapter step against
#: gymnax's step from the adapter's state), and short runs also against one whole
#: gymnax run (``whole``).


def check_runs(name, rollouts, expect, kn, whole=False, payoff=None, success=None):
    """Each fqjax rollout against gymnax: its start (``expect``, from :func:`oracle`)
    and each step (``kn``: the runs' step keys); with ``whole``, also the whole run
    of ``expect``. ``payoff``, ``success`` f32/bool[runs]: evaluate's, checked too."""
    step = one_step_oracle(name)
    lo, hi = REWARD_RANGE[name]
    t_max = expect["alive"].shape[1]
    for j, r in enumerate(rollouts):
        n = int(r.steps)
        states = jax.device_get(r.states.env)
        # The start is gymnax's reset from the documented key, exactly.
        for a, b in zip(jax.tree.leaves(jax.tree.map(lambda x: x[0], states)),
                        jax.tree.leaves(expect["start"])):
            np.testing.assert_array_equal(a, np.asarray(b)[j])
        # Step by step: each state, reward and flag is gymnax's from the one before.
        nxt, rew, term, obs = jax.device_get(step(r.states.env, r.commands, kn[j]))
        for a, b in zip(jax.tree.leaves(states), jax.tree.leaves(nxt)):
            np.testing.assert_allclose(np.asarray(a)[1:n + 1], np.asarray(b)[:n],
                                       rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(np.asarray(r.obs)[:n + 1], np.asarray(obs)[:n + 1],
                                   rtol=1e-5, atol=1e-6)
        assert not term[:n - 1].any(), f"run {j}: gymnax terminated before step {n}"
        terminated = bool(term[n - 1])
        assert terminated or n == t_max, f"run {j}: {n} steps, neither terminal nor the limit"
        assert bool(r.states.terminal[-1]) == terminated
        ret = float(np.sum(rew[:n], dtype=np.float64))
        assert float(r.states.ret[-1]) == pytest.approx(ret, abs=1e-4)
        np.testing.assert_array_equal(np.asarray(r.alive), np.arange(t_max) < n)
        if whole:     # and the whole run is gymnax's own run
            assert n == int(expect["steps"][j]), f"run {j}: {n} steps, gymnax's run took " \
                f"{int(expect['steps'][j])}"
            assert terminated == bool(expect["terminated"][j])
            np.testing.assert_array_equal(np.asarray(r.commands)[:n], expect["commands"][j][:n])
            np.testing.assert_allclose(np.asarray(r.obs)[:n + 1], expect["obs"][j][:n + 1],
                                       rtol=1e-5, atol=1e-6)
            assert ret == pytest.approx(float(expect["ret"][j]), abs=1e-4)
        # The payoff is the return's normalisation ...
        assert float(r.payoff) == pytest.approx(
            float(np.clip((ret - t_max * lo) / (t_max * (hi - lo)), 0, 1)), abs=1e-6)
        # ... which is the docstring's formula of the steps; success is gymnax's.
        pay_doc, suc_doc = documented(name, n, terminated)
        assert float(r.payoff) == pytest.approx(float(pay_doc), abs=1e-6), \
            f"run {j}: payoff {float(r.payoff)} vs documented {float(pay_doc)} ({n} steps)"
        assert bool(r.success) == bool(suc_doc), f"run {j}: success vs gymnax"
    if payoff is not None:
        pay_doc, suc_doc = documented(name, expect["steps"], expect["terminated"])
        np.testing.assert_allclose(payoff, pay_doc, atol=1e-6)
        np.testing.assert_array_equal(success, suc_doc)


@pytest.fixture(scope="module")
def cart():
    """A tiny CartPole run (8 learners: the trainer pads to 16 per device anyway) with
    every trial's FCS, and its greedy test."""
    env = fqjax.make_env("CartPole-v1")
    config = fqjax.default_config(env, centers=CART_CENTERS, **TRIAL_CFG)
    blocks = []
    result = fqjax.train(SEED, config, None, 8, env, callback=lambda b, out: blocks.append(out))
    rolls = [[fqjax.rollout(result, i, index=j) for j in range(RUNS)] for i in range(2)]
    return env, config, result, blocks[-1].winners, fqjax.evaluate(result), rolls


def test_greedy_test_of_a_trained_cartpole_matches_gymnax(cart):
    """fqjax.rollout(result, i, index=j) and fqjax.evaluate(result) of a trained FCS
    are gymnax's runs: same start, observations, commands, steps, terminal, return;
    payoff = steps / 500, success = survived all 500.

    (The rollouts of learners 0 and 1; evaluate's payoff and success of all 8.)

    Catches: the payoff normalised by one step too many (``max_steps + 1``)."""
    env, config, result, _, (pay, suc), rollouts = cart
    run = oracle("CartPole-v1", config)
    for i in range(result.num_learners):
        ks, kn, _ = greedy_run_keys(learner_key(i))
        expect = run(ks, kn, result.best_fcs[i])
        assert expect["terminated"].all()        # a tiny run's FCS drops the pole
        check_runs("CartPole-v1", rollouts[i] if i < 2 else [], expect, kn, True, pay[i],
                   suc[i])


@pytest.mark.parametrize("name", sorted(HAND))
def test_hand_written_and_random_fcs_match_gymnax(name, cart):
    """A hand-written FCS that gymnax says succeeds from all 10 starts, and a random
    FCS, through fqjax.rollout: every run is gymnax's (start, observations, commands,
    steps, terminal flag, return), its payoff the docstring's formula (CartPole
    steps / 500, MountainCar 1 - steps / 200, Acrobot 1 - (steps - 1) / 500) and its
    success gymnax's (CartPole: survived, truncated not terminated; the others:
    gymnax's terminated flag).

    Catches: CartPole's "survive" success with ``>`` for ``>=`` (never true);
    MountainCar's return not summed (``ret=state.ret``); Acrobot's reward range
    wrong (``(-1.0, 1.0)``)."""
    centers, rule, policy = HAND[name]
    env = fqjax.make_env(name)
    config = cart[1] if name == "CartPole-v1" else fqjax.default_config(env, centers=centers)
    run = oracle(name, config)
    lkey = learner_key(3)
    ks, kn, rks = greedy_run_keys(lkey)
    hand = grid_fcs(centers, rule)
    rand = np.random.default_rng(1).integers(0, config.num_actions, config.num_rules)
    for w, good in ((hand, True), (rand, False)):
        expect = run(ks, kn, w)
        if good:   # gymnax alone says so
            if name == "CartPole-v1":
                assert (expect["steps"] == 500).all() and not expect["terminated"].any()
            else:
                assert expect["terminated"].all() and (expect["steps"] < 500).all()
            if policy is not None:   # the FCS is the hand policy on gymnax's states
                for j in range(RUNS):
                    n = int(expect["steps"][j])
                    want = policy(expect["obs"][j][:n])
                    np.testing.assert_array_equal(expect["commands"][j][:n], want)
        rolls = [fqjax.rollout(env, w, key=rks[j], config=config, index=j) for j in range(RUNS)]
        check_runs(name, rolls, expect, kn)
        if good:
            assert all(bool(r.success) for r in rolls)


def test_the_ten_test_starts_are_gymnax_resets_all_different(cart):
    """The greedy test's 10 starts of a learner are gymnax's reset_env from the
    documented keys (fold_in(test_key(lk, i), TAG_START)), pairwise different, and
    another learner's are others.

    Catches: test_start ignoring its key (``key = jax.random.PRNGKey(0)``)."""
    rollouts = cart[-1]
    genv, gp = gymnax.make("CartPole-v1")
    fields = ("x", "x_dot", "theta", "theta_dot")
    reset = jax.jit(jax.vmap(lambda k: genv.reset_env(k, gp)[1]))
    starts = []
    for i, rolls in enumerate(rollouts):
        ks, _, _ = greedy_run_keys(learner_key(i))
        got = np.array([[float(getattr(r.states.env, f)[0]) for f in fields] for r in rolls])
        s0 = reset(ks)
        want = np.stack([np.asarray(getattr(s0, f)) for f in fields], 1)
        np.testing.assert_array_equal(got, want)
        assert len({tuple(row) for row in got}) == RUNS, "the 10 test starts repeat"
        starts.append(got)
    assert not (starts[0][:, None] == starts[1][None]).all(-1).any(), \
        "two learners share a test start"


def test_training_trials_match_gymnax(cart):
    """Every training trial of the tiny CartPole run (its FCS from the trainer's
    callback, its start and step keys from the documented trial-key layout) is
    gymnax's run: Result.steps, .payoff (= steps / 500, the return / 500) and .success
    (16 trials: 8 learners x 2).

    Catches: random_start drawing from another key (``key = jax.random.fold_in(key, 1)``)."""
    env, config, result, winners, _, _ = cart
    n, trials = result.steps.shape
    keys = [trial_run_keys(learner_key(i), trials) for i in range(n)]
    expect = oracle("CartPole-v1", config)(jnp.concatenate([k[0] for k in keys]),
                                           jnp.concatenate([k[1] for k in keys]),
                                           winners.reshape(n * trials, -1))
    expect = {k: v.reshape((n, trials) + v.shape[1:]) for k, v in expect.items()
              if k in ("steps", "ret", "terminated")}
    np.testing.assert_array_equal(result.steps, expect["steps"])
    pay, suc = documented("CartPole-v1", expect["steps"], expect["terminated"])
    np.testing.assert_allclose(result.payoff, pay, atol=1e-6)
    np.testing.assert_allclose(result.payoff, expect["ret"] / 500, atol=1e-6)
    np.testing.assert_array_equal(result.success, suc)
    np.testing.assert_allclose(result.payoff * 500, result.steps, atol=1e-3)


@pytest.mark.parametrize("required", [False, True])
def test_a_missing_gymnax_skips_unless_required(required):
    """With gymnax unimportable (``sys.modules["gymnax"] = None``), ``require("gymnax")``
    skips, or with FQJAX_REQUIRE_GYMNAX=1 (CI) raises.

    Catches: the helper ignoring the variable (always ``pytest.importorskip``)."""
    code = textwrap.dedent(f"""
        import sys
        sys.modules["gymnax"] = None
        sys.path.insert(0, {os.path.dirname(os.path.abspath(__file__))!r})
        import pytest
        from _optional import require
        try:
            require("gymnax")
        except pytest.skip.Exception:
            print("skipped")
        except RuntimeError as e:
            print("raised", e)
    """)
    env = {k: v for k, v in os.environ.items() if k != "FQJAX_REQUIRE_GYMNAX"}
    if required:
        env["FQJAX_REQUIRE_GYMNAX"] = "1"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    if required:
        assert out.stdout.startswith("raised FQJAX_REQUIRE_GYMNAX=1"), out.stdout
    else:
        assert out.stdout.strip() == "skipped", out.stdout
