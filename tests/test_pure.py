"""make_train (the protocol for one learner as a pure function) and saving and
continuing runs."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fqjax

CFG = fqjax.Config(blocks=3, trials_per_block=4)


@pytest.mark.parametrize("extra", [{}, {"selection": "optimistic"}, {"best": "retest",
                                                                      "selection": "egreedy"}])
def test_make_train_under_users_jit_vmap_matches_train(extra):
    config = CFG.replace(**extra)
    params = fqjax.default_params(config)
    n = 6
    alphas = np.linspace(0.05, 0.5, n).astype(np.float32)
    ref = fqjax.train(0, config, params.replace(alpha=alphas), n)
    train_fn = fqjax.make_train(config)
    lkeys = jax.vmap(jax.random.fold_in, in_axes=(None, 0))(jax.random.key(0), jnp.arange(n))
    batch = jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x), (n,)), params.replace(
        alpha=alphas, env=params.env))
    out = jax.jit(jax.vmap(train_fn))(lkeys, batch)
    np.testing.assert_array_equal(np.asarray(out.steps), ref.steps)
    np.testing.assert_array_equal(np.asarray(out.success), ref.success)
    np.testing.assert_array_equal(np.asarray(out.payoff), ref.payoff)
    np.testing.assert_array_equal(np.asarray(out.best_fcs), ref.best_fcs)
    np.testing.assert_allclose(np.asarray(out.state.q), ref.state.q, rtol=1e-5, atol=1e-6)


def test_make_train_runs_a_gymnax_task():
    pytest.importorskip("gymnax")
    env = fqjax.make_env("CartPole-v1", max_steps=30)
    config = fqjax.default_config(env, blocks=1, trials_per_block=2, selection="egreedy")
    out = jax.jit(fqjax.make_train(config, env))(jax.random.PRNGKey(3), fqjax.Params())
    ref = fqjax.train(0, config, None, 1, env, learner_ids=[0])
    assert out.payoff.shape == (2,) and out.best_fcs.shape == (81,)
    lkey = jax.random.fold_in(jax.random.PRNGKey(0), 0)
    again = jax.jit(fqjax.make_train(config, env))(lkey, fqjax.Params())
    np.testing.assert_array_equal(np.asarray(again.steps), ref.steps[0])


def test_save_load_and_continue_is_bit_identical(tmp_path):
    whole = fqjax.train(5, CFG.replace(blocks=6), None, 7)
    first = fqjax.train(5, CFG, None, 7)
    first.save(tmp_path / "run.npz")
    loaded = fqjax.load_result(tmp_path / "run.npz")
    for name in ("payoff", "success", "steps", "best_fcs", "best_payoff", "key", "learner_ids"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(first, name))
    for a, b in zip(jax.tree.leaves(loaded.state), jax.tree.leaves(first.state)):
        np.testing.assert_array_equal(a, b)
    assert loaded.config == first.config and loaded.env == first.env
    more = fqjax.train(None, CFG, init=loaded)
    assert more.config.blocks == 6
    for name in ("payoff", "success", "steps", "best_fcs", "best_payoff"):
        np.testing.assert_array_equal(getattr(more, name), getattr(whole, name))
    for a, b in zip(jax.tree.leaves(more.state), jax.tree.leaves(whole.state)):
        np.testing.assert_array_equal(a, b)


def test_bad_result_files_and_continuations_are_refused(tmp_path):
    r = fqjax.train(0, CFG.replace(blocks=1), None, 2)
    path = tmp_path / "run.npz"
    r.save(path)
    data = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(fqjax.ResultFileError, match="not a readable .npz"):
        fqjax.load_result(tmp_path / "cut.npz")
    with pytest.raises(fqjax.ResultFileError, match="no such file"):
        fqjax.load_result(tmp_path / "absent.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(fqjax.ResultFileError, match="no header"):
        fqjax.load_result(tmp_path / "other.npz")
    with pytest.raises(ValueError, match="key 1 differs"):
        fqjax.train(1, CFG.replace(blocks=1), init=r)
    with pytest.raises(ValueError, match="the config differs"):
        fqjax.train(None, CFG.replace(blocks=1, selection="xcs"), init=r)
    with pytest.raises(ValueError, match="num_learners = 3"):
        fqjax.train(None, CFG.replace(blocks=1), num_learners=3, init=r)


def test_typed_keys_are_accepted_everywhere():
    key = jax.random.key(0)
    r = fqjax.train(key, CFG.replace(blocks=1), None, 2)
    raw = fqjax.train(0, CFG.replace(blocks=1), None, 2)
    np.testing.assert_array_equal(r.payoff, raw.payoff)
    config, env = fqjax.Config(), fqjax.make_env("chase_ball")
    state = fqjax.init(key, fqjax.default_params(), config)
    _, out = fqjax.run_trial(jax.random.key(1), state, jnp.asarray(env.test_poses[0]),
                             fqjax.default_params(), config, env)
    _, out_raw = fqjax.run_trial(jax.random.PRNGKey(1), state, jnp.asarray(env.test_poses[0]),
                                 fqjax.default_params(), config, env)
    assert int(out.steps) == int(out_raw.steps)
    roll = fqjax.rollout(env, r.best_fcs[0], key=jax.random.key(2))
    roll_raw = fqjax.rollout(env, r.best_fcs[0], key=jax.random.PRNGKey(2))
    np.testing.assert_array_equal(np.asarray(roll.poses), np.asarray(roll_raw.poses))
