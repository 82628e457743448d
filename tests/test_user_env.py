"""A new environment written only from the protocol's documentation (fqjax.env and
the README's "Writing an environment"), trained through fqjax.train, fqjax sweep
and fqjax.deploy."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

import fqjax
from fqjax.portable import deploy
from fqjax.studies import tables as results
from fqjax.studies import sweeps as sw
from _optional import require


@struct.dataclass
class ReachParams:
    target: float = 0.5      # where the cart must stop
    step: float = 0.1        # how far LEFT/RIGHT move it
    noise: float = 0.02      # std of the motion noise
    tolerance: float = 0.1   # |x - target| below this ends the trial


@struct.dataclass
class ReachState:
    x: jax.Array
    t: jax.Array
    done: jax.Array


class Reach:
    """A cart on [-1, 1] must reach ``target``. Observation (offset to the target,);
    commands LEFT / STAY / RIGHT; terminal at the target (a success); random starts."""

    name = "reach"
    obs_names = ("offset",)
    command_names = ("LEFT", "STAY", "RIGHT")
    max_steps = 40
    num_test_starts = 2
    params = ReachParams()

    def obs_bounds(self, params):
        return ((-1.5, 1.5),)

    def check_params(self, params):
        if np.any(np.asarray(params.step) <= 0):
            raise ValueError(f"params.env.step = {params.step!r} must be > 0")

    def random_start(self, key, params):
        return jax.random.uniform(key, (), minval=-1.0, maxval=1.0)

    def test_start(self, index, key, params):
        return jnp.where(index == 0, -0.8, 0.9)

    def reset(self, start, key, noise, params):
        state = ReachState(x=jnp.asarray(start, jnp.float32), t=jnp.zeros((), jnp.int32),
                           done=jnp.zeros((), bool))
        return state, jnp.stack([state.x - params.target])

    def step(self, state, command, key, noise, params):
        move = (jnp.asarray(command, jnp.float32) - 1.0) * params.step
        x = jnp.clip(state.x + move + params.noise * jax.random.normal(key), -1.0, 1.0)
        done = jnp.abs(x - params.target) < params.tolerance
        reward = jnp.abs(state.x - params.target) - jnp.abs(x - params.target) + done * 1.0
        new = ReachState(x=x, t=state.t + 1, done=done)
        return new, jnp.stack([x - params.target]), reward, done

    def payoff(self, state, params):
        return jnp.where(state.done, 1.0 - 0.5 * state.t / self.max_steps, 0.0)

    def success(self, state, params):
        return state.done


CFG_KW = dict(blocks=6, trials_per_block=5, selection="egreedy")


@pytest.fixture(scope="module")
def trained():
    env = Reach()
    config = fqjax.default_config(env, sets_per_input=4, **CFG_KW)
    params = fqjax.default_params(config, env).replace(gamma=0.9)
    return fqjax.train(0, config, params, num_learners=64, env=env)


def test_protocol_members_and_partitions():
    env = Reach()
    assert isinstance(env, fqjax.Environment)
    config = fqjax.default_config(env, sets_per_input=4)
    assert config.centers == ((-1.5, -0.5, 0.5, 1.5),)      # evenly over obs_bounds
    assert config.num_actions == 3 and config.num_rules == 4 and config.start == "random"


def test_it_learns_and_its_tests_pass(trained):
    first, last = trained.block_mean("success")[:, 0], trained.block_mean("success")[:, -1]
    assert last.mean() > first.mean() + 0.2, (first.mean(), last.mean())
    pay, suc = fqjax.evaluate(trained)
    rand = np.random.default_rng(0).integers(0, 3, trained.best_fcs.shape)
    _, suc_random = fqjax.evaluate(trained, fcs=rand)
    assert pay.shape == (64, 2) and suc.mean() > suc_random.mean() + 0.2, (
        suc.mean(), suc_random.mean())


def test_determinism_across_batch_size_and_chunks(trained):
    env = Reach()
    config, params = trained.config, trained.params
    one = fqjax.train(0, config, jax.tree.map(lambda x: x[5], params), num_learners=1,
                      env=env, learner_ids=[5])
    chunked = fqjax.train(0, config, jax.tree.map(lambda x: x[:9], params), num_learners=9,
                          env=env, chunk_size=4)
    np.testing.assert_array_equal(one.payoff[0], trained.payoff[5])
    np.testing.assert_array_equal(one.state.q[0], trained.state.q[5])
    np.testing.assert_array_equal(chunked.payoff, trained.payoff[:9])
    np.testing.assert_array_equal(chunked.best_fcs, trained.best_fcs[:9])


def test_env_params_per_learner_reach_their_learner():
    """A per-learner env number (the step size) is the one each learner trains with."""
    env = Reach()
    config = fqjax.default_config(env, blocks=1, trials_per_block=6, selection="egreedy")
    steps = np.array([0.05, 0.3], np.float32)
    params = fqjax.default_params(config, env)
    batch = fqjax.train(0, config, params.replace(env=params.env.replace(step=steps)), 2, env)
    for i in range(2):
        own, other = (fqjax.train(0, config, params.replace(env=params.env.replace(
            step=float(s))), 1, env, learner_ids=[i]) for s in (steps[i], steps[1 - i]))
        np.testing.assert_array_equal(own.state.q[0], batch.state.q[i])
        assert not np.array_equal(other.state.q[0], batch.state.q[i])


def test_bad_env_params_are_refused_before_compiling():
    env = Reach()
    params = fqjax.default_params(None, env)
    with pytest.raises(ValueError, match=r"params.env.step = -1.0 must be > 0"):
        fqjax.train(0, fqjax.default_config(env), params.replace(env=params.env.replace(
            step=-1.0)), 2, env)
    with pytest.raises(TypeError, match=r"params.env.noise must be a number, got the bool"):
        fqjax.train(0, fqjax.default_config(env), params.replace(env=params.env.replace(
            noise=True)), 2, env)
    with pytest.raises(ValueError, match=r"Config.num_actions = 6"):
        fqjax.train(0, fqjax.Config(centers=((0.0, 1.0),)), None, 2, env)


def test_deploy_runs_the_trained_fcs_in_numpy(trained, tmp_path):
    fqjax.save_fcs(tmp_path / "fcs.json", trained, 3)
    fcs = deploy.load(tmp_path / "fcs.json")
    assert fcs.inputs == ["offset"] and fcs.commands == ["LEFT", "STAY", "RIGHT"]
    assert fcs.env["spec"]["name"] == "reach" and fcs.env["params"]["target"] == 0.5
    ctrl = deploy.Controller(fcs)
    obs = np.linspace(-2.5, 2.5, 2001, dtype=np.float32)[:, None]
    w = jnp.asarray(trained.best_fcs[3])
    onehot = fqjax.core.fcs.one_hot(w, 3)
    want = jax.vmap(lambda o: fqjax.core.fcs.vote(fqjax.firing_strengths(o, trained.config),
                                                  onehot))(jnp.asarray(obs))
    np.testing.assert_array_equal(ctrl.command(obs), np.asarray(want))
    rows = fqjax.portable.rules.rule_table(fcs)
    assert rows[0]["if"] == "offset is VERY_LOW" and rows[0]["then"] in fcs.commands
    # It learned to drive towards the target: RIGHT when far left, LEFT when far right.
    assert ctrl.command([-1.2]) == 2 and ctrl.command([1.2]) == 0


def test_the_policy_figure_of_a_one_input_env(trained, tmp_path):
    """``fqjax train``'s policy.png for a 1-input env: a band of commands along the
    input. Catches: the band drawn with a colour array one row short of its y edges
    (matplotlib 3.11 refuses it, and ``fqjax train --env`` a 1-input env stopped
    after writing its results)."""
    require("matplotlib")
    from fqjax.app.figures import policy_map
    fqjax.save_fcs(tmp_path / "fcs.json", trained, 3)
    policy_map(tmp_path / "policy.png", deploy.load(tmp_path / "fcs.json"))
    assert (tmp_path / "policy.png").stat().st_size > 1000


def test_sweep_over_a_registered_env(tmp_path):
    fqjax.register_env("reach", Reach)
    text = ('[sweep]\nenv = "reach"\nseeds = 8\nchunk = 8\n[config]\nblocks = 2\n'
            'trials_per_block = 3\nselection = "egreedy"\n[[grid]]\n"env.step" = [0.05, 0.2]\n')
    spec = sw.parse(text)
    assert spec.configs[0][2].centers == ((-1.5, 0.0, 1.5),)
    fqjax.sweep(spec, tmp_path)
    table = results.read_results(tmp_path, "summary")
    assert list(table["env.step"]) == [0.05, 0.2]
    with pytest.raises(sw.SweepError, match=r"env.step must be a number"):
        sw.parse(text.replace("[0.05, 0.2]", "[true]"))
    with pytest.raises(sw.SweepError, match=r"params.env.step = -1.0 must be > 0"):
        sw.parse(text.replace("[0.05, 0.2]", "[-1.0]"))
