"""make_train (the protocol for one learner as a pure function) and saving and
continuing runs."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fqjax
from _optional import require

CFG = fqjax.Config(blocks=3, trials_per_block=4)


def ulps(a, b):
    """Max distance in float32 units in the last place between ``a`` and ``b``."""
    def line(x):
        i = np.asarray(x, np.float32).view(np.int32).astype(np.int64)
        return np.where(i < 0, -(i & 0x7FFFFFFF), i)   # bits ordered like the floats
    return int(np.abs(line(a) - line(b)).max())


@pytest.mark.parametrize("extra", [{}, pytest.param({"selection": "optimistic"},
                                                   marks=pytest.mark.slow),
                                   {"best": "retest", "selection": "egreedy"}])
def test_make_train_under_users_jit_vmap_matches_train(extra):
    """Every output of ``jit(vmap(make_train))`` against ``fqjax.train``'s Result: the
    trials (payoff, success, steps), the best FCS and its payoff (incl. the re-test's
    mean), the final winners and fire counts bit for bit; q, Delta q and fitness to
    their last bits (below). Paper mode's data has a last-block payoff tie between
    different FCSs, so the tie rule (to the latest) is exercised.

    Catches: make_train's best pick ties going to the earliest (``jnp.argmax(score)``);
    its state's fire counts dropped; its best_payoff taken from the last trial."""
    config = CFG.replace(**extra)
    params = fqjax.default_params(config)
    n = 6
    alphas = np.linspace(0.05, 0.5, n).astype(np.float32)
    last_fcs = []
    ref = fqjax.train(0, config, params.replace(alpha=alphas), n,
                      callback=lambda b, o: last_fcs.append(o.winners))
    train_fn = fqjax.make_train(config)
    lkeys = jax.vmap(jax.random.fold_in, in_axes=(None, 0))(jax.random.key(0), jnp.arange(n))
    batch = jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x), (n,)), params.replace(
        alpha=alphas, env=params.env))
    out = jax.device_get(jax.jit(jax.vmap(train_fn))(lkeys, batch))
    exact = {"payoff": (out.payoff, ref.payoff), "success": (out.success, ref.success),
             "steps": (out.steps, ref.steps), "best_fcs": (out.best_fcs, ref.best_fcs),
             "best_payoff": (out.best_payoff, ref.best_payoff),
             "state.winners": (out.state.winners, ref.state.winners),
             "state.fired": (out.state.fired, ref.state.fired)}
    for name, (a, b) in exact.items():
        assert np.asarray(a).dtype == np.asarray(b).dtype, name
        np.testing.assert_array_equal(a, b, err_msg=name)
    # The float tables are not bit-identical: the two compiled programs round some
    # sums differently in the last place (XLA fuses/vectorises them differently; even
    # jit(train_fn) of one learner and jit(vmap(train_fn)) differ so for some
    # learners). Measured (this test's data, XLA:CPU): q <= 6 ulp (rel 5e-7), fitness
    # <= 1 ulp; Delta q up to 2e3 ulp but <= 3.5e-8 absolute (it is a difference of
    # nearly equal numbers, Eq. 5, so a q-ulp shows up as a large relative error).
    # Every decision above (steps, successes, FCSs, winners) is still equal.
    assert ulps(out.state.q, ref.state.q) <= 16
    assert ulps(out.state.fitness, ref.state.fitness) <= 4
    np.testing.assert_allclose(out.state.dq, ref.state.dq, rtol=0, atol=2e-7)
    if not extra:   # the tie rule is exercised: a tie of the best between different FCSs
        last = ref.payoff[:, -config.trials_per_block:]
        tied = [np.flatnonzero(row == row.max()) for row in last]
        assert any(len({tuple(last_fcs[-1][i, j]) for j in tied[i]}) > 1 for i in range(n))


def test_make_train_runs_a_gymnax_task():
    require("gymnax")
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
