"""gymnax tasks through fqjax_envs.GymnaxEnv: the protocol, payoff and success, and the
trainer's guarantees (vmap over params, determinism, no recompilation) on them."""
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fqjax
from _optional import require

require("gymnax")

TASKS = {"CartPole-v1": (4, 2, 500), "MountainCar-v0": (2, 3, 200), "Acrobot-v1": (6, 3, 500)}


@pytest.mark.parametrize("name", sorted(TASKS))
def test_tasks_describe_themselves(name):
    env = fqjax.make_env(name)
    n_obs, n_cmd, t = TASKS[name]
    assert isinstance(env, fqjax.Environment)
    assert len(env.obs_names) == n_obs and len(env.command_names) == n_cmd
    assert env.max_steps == t and env.num_test_starts == 10
    config = fqjax.default_config(env)
    assert config.num_rules == 3 ** n_obs and config.num_actions == n_cmd
    assert config.start == "random"
    assert fqjax.make_env(**env.spec) == env


def _run(env, commands, key=0):
    """Plays a fixed command sequence through the protocol (one env)."""
    params = env.params
    start = env.random_start(jax.random.PRNGKey(key), params)
    state, _ = env.reset(start, jax.random.PRNGKey(1), jnp.zeros(0), params)
    done = False
    for t, a in enumerate(commands):
        state, _, _, terminal = env.step(state, jnp.int32(a), jax.random.PRNGKey(t), jnp.zeros(0),
                                         params)
        if bool(terminal):
            done = True
            break
    return state, done


def test_terminal_and_truncation_are_kept_apart():
    cart = fqjax.make_env("CartPole-v1", max_steps=30)
    state, done = _run(cart, [1] * 30)        # always pushing right: the pole falls
    assert done and bool(cart.success(state, cart.params)) is False
    assert float(cart.payoff(state, cart.params)) == pytest.approx(int(state.t) / 30)
    state, done = _run(cart, [0, 1] * 15)     # alternating: survives 30 steps (truncated)
    assert not done and int(state.t) == 30 and not bool(state.terminal)
    assert bool(cart.success(state, cart.params)) and float(cart.payoff(state, cart.params)) == 1.0
    car = fqjax.make_env("MountainCar-v0")
    state, done = _run(car, [2] * 200)        # pushing right alone never reaches the flag
    assert not done and float(car.payoff(state, car.params)) == 0.0
    assert not bool(car.success(state, car.params))


def test_mountain_car_payoff_counts_steps_to_the_flag():
    car = fqjax.make_env("MountainCar-v0")
    # A swing: back left, then right (a classic bang-bang policy reaches the flag).
    state, done = _run(car, [0] * 30 + [2] * 170)
    assert done and bool(car.success(state, car.params))
    assert float(car.payoff(state, car.params)) == pytest.approx(1 - int(state.t) / 200, abs=1e-6)


CFG = dict(blocks=2, trials_per_block=2, selection="egreedy")


@pytest.fixture(scope="module")
def cart():
    env = fqjax.make_env("CartPole-v1", max_steps=60)
    config = fqjax.default_config(env, **CFG)
    return env, config, fqjax.train(0, config, None, 7, env)


def test_train_on_cartpole_is_deterministic_across_n_and_chunks(cart):
    env, config, r = cart
    assert r.payoff.shape == (7, 4) and np.all((r.payoff >= 0) & (r.payoff <= 1))
    one = fqjax.train(0, config, None, 1, env, learner_ids=[4])
    chunked = fqjax.train(0, config, None, 7, env, chunk_size=3)
    np.testing.assert_array_equal(one.payoff[0], r.payoff[4])
    np.testing.assert_array_equal(one.state.q[0], r.state.q[4])
    np.testing.assert_array_equal(chunked.state.fitness, r.state.fitness)
    np.testing.assert_array_equal(chunked.best_fcs, r.best_fcs)


def test_full_chunks_give_the_same_bits_as_small_ones():
    """1024 learners in one chunk (512 per device) and 48 of them alone: the same bits.

    Catches: the trainer's programs compiled without ``fqjax.xla_options`` (XLA:CPU
    then sums CartPole's 81 rules over 512 learners in YNNPACK's order, not its own:
    the q tables differ in the last bits and, over a protocol, decisions tip)."""
    env = fqjax.make_env("CartPole-v1", max_steps=40)
    config = fqjax.default_config(env, blocks=2, trials_per_block=2, selection="optimistic")
    full = fqjax.train(0, config, None, 1024, env, chunk_size=1024)
    ids = list(range(0, 1024, 1024 // 48))[:48]
    alone = fqjax.train(0, config, None, len(ids), env, learner_ids=ids)
    np.testing.assert_array_equal(alone.steps, full.steps[ids])
    for a, b in zip(jax.tree.leaves(alone.state), jax.tree.leaves(full.state)):
        np.testing.assert_array_equal(a, np.asarray(b)[ids])


def test_cartpole_no_recompilation_and_vmap_over_env_params(cart):
    env, config, r = cart
    from fqjax.population.programs import programs as _programs
    _, block = _programs(config, env)
    before = block._cache_size()
    params = fqjax.default_params(config, env)
    lengths = np.array([0.3, 0.5, 0.8, 0.3, 0.5, 0.8, 0.5], np.float32)
    batch = fqjax.train(0, config, params.replace(env=params.env.replace(length=lengths)), 7, env)
    assert block._cache_size() == before
    single = fqjax.train(0, config, params.replace(env=params.env.replace(length=0.8)), 1, env,
                         learner_ids=[2])
    np.testing.assert_array_equal(single.state.q[0], batch.state.q[2])
    pay, suc = fqjax.evaluate(batch)
    assert pay.shape == (7, 10) and suc.dtype == bool


@pytest.mark.slow   # 20 s; tests/test_trainer.py checks device counts on chase-ball by default
def test_results_identical_across_device_counts_on_a_gymnax_task(cart, tmp_path):
    env, config, r = cart
    out = tmp_path / "four.npz"
    code = textwrap.dedent(f"""
        import os
        os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
        import jax, numpy as np, fqjax
        assert len(jax.devices()) == 4
        env = fqjax.make_env("CartPole-v1", max_steps=60)
        r = fqjax.train(0, fqjax.default_config(env, **{CFG!r}), None, 7, env)
        np.savez({str(out)!r}, payoff=r.payoff, q=r.state.q, w=r.best_fcs)
    """)
    subprocess.run([sys.executable, "-c", code], check=True)
    one = fqjax.train(0, config, None, 7, env, devices=jax.devices()[:1])
    four = np.load(out)
    np.testing.assert_array_equal(four["payoff"], one.payoff)
    np.testing.assert_array_equal(four["q"], one.state.q)
    np.testing.assert_array_equal(four["w"], r.best_fcs)


@pytest.mark.parametrize("name", ["MountainCar-v0", "Acrobot-v1"])
def test_other_tasks_train(name):
    env = fqjax.make_env(name, max_steps=40)
    r = fqjax.train(1, fqjax.default_config(env, **CFG), None, 3, env)
    assert np.all(np.isfinite(r.state.q)) and r.best_fcs.shape == (3, 3 ** len(env.obs_names))


def test_any_other_gymnax_task_works_without_task_code():
    """FourRooms is not in the adapter's table: generic names, an estimated reward
    range, success = reaching a terminal state."""
    env = fqjax.make_env("FourRooms-misc", max_steps=50)
    assert env.obs_names == ("obs_0", "obs_1", "obs_2", "obs_3")
    assert env.command_names == ("action_0", "action_1", "action_2", "action_3")
    lo, hi = env.reward_range
    assert lo < hi and env.success_rule == "terminal"
    r = fqjax.train(0, fqjax.default_config(env, **CFG), None, 3, env)
    assert np.all((r.payoff >= 0) & (r.payoff <= 1))


def test_bad_names_and_numbers_are_refused():
    """(Continuous-action tasks have their own adapter: tests/test_gymnax_continuous.py.)"""
    with pytest.raises(ValueError, match="unknown env 'CartPole-v9'"):
        fqjax.make_env("CartPole-v9")
    env = fqjax.make_env("CartPole-v1")
    params = fqjax.default_params(None, env)
    with pytest.raises(ValueError, match="max_steps_in_episode = 100: the trial length is static"):
        fqjax.validate_params(params.replace(env=params.env.replace(max_steps_in_episode=100)),
                              env=env)


def test_equation_modules_import_no_environment():
    code = ("import sys, fqjax.core.fuzzy, fqjax.core.ga, fqjax.core.sarsa, fqjax.core.fitness, "
            "fqjax.core.fcs, fqjax.learner.trial, fqjax.population.train\n"
            "bad = [m for m in sys.modules if m.split('.')[0] in "
            "('brax', 'mujoco', 'gymnax', 'fqjax_envs', 'envs')]\n"
            "assert not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_a_folder_named_envs_on_sys_path_does_not_break_fqjax(tmp_path):
    (tmp_path / "envs").mkdir()
    (tmp_path / "envs" / "__init__.py").write_text("raise ImportError('a research repo envs/')\n")
    code = ("import sys; sys.path.insert(0, %r)\n"
            "import fqjax\n"
            "env = fqjax.make_env('chase_ball')\n"
            "r = fqjax.train(0, fqjax.Config(blocks=1, trials_per_block=1), None, 1, env)\n"
            "print(r.payoff.shape)\n") % str(tmp_path)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith("(1, 1)")
