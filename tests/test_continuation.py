"""Continuing a saved run (``fqjax.train(None, config, init=result)``) over several
chunks with padding, in a mode with a decaying exploration schedule (optimistic:
cosine), compared field by field with oracles.

``train``'s docstring: a continuation equals one run of the total length only with
constant exploration; with a schedule the first run decayed over its own length and
the new trials follow the total length's schedule. So: with explore_final = 1 the
cosine schedule is the constant 1 (checked) and the continuation must be one longer
run bit for bit; with explore_final < 1 the new trials must be the trials the
trial-by-trial oracle plays from the saved state with the total length's rates
(tests/test_schedules.py), the history the first run's, every learner's results
independent of how the learners are chunked, and the whole not one longer run.
"""
import dataclasses

import jax
import numpy as np
import pytest
from test_schedules import assert_trials_match, oracle_trials, stack

import fqjax
from fqjax.learner import schedules
from fqjax.learner.state import LearnerState

CFG = fqjax.Config(selection="optimistic", blocks=2, trials_per_block=2)   # cosine
TOTAL = CFG.replace(blocks=4)        # the programs of tests/test_schedules.py's optimistic
N = 21                               # not a multiple of 16
FIRST_CHUNK, MORE_CHUNK = 8, 13      # 3 chunks of 7, then 2 of 11 (each padded to 32)


def _params(final):
    """Per-learner alpha, epsilon and env fov (none of them the defaults)."""
    p = fqjax.default_params(CFG)
    return p.replace(alpha=np.linspace(0.05, 0.4, N), epsilon=np.linspace(0.3, 0.7, N),
                     explore_final=final,
                     env=p.env.replace(fov=np.radians(np.linspace(24.0, 32.0, N))))


def _runs(final, tmp_path_factory):
    params = _params(final)
    first = fqjax.train(11, CFG, params, N, chunk_size=FIRST_CHUNK)
    path = tmp_path_factory.mktemp("continuation") / "run.npz"
    first.save(path)
    loaded = fqjax.load_result(path)
    more = fqjax.train(None, CFG, init=loaded, chunk_size=MORE_CHUNK)
    whole = fqjax.train(11, TOTAL, params, N)
    return {"first": first, "loaded": loaded, "more": more, "whole": whole, "params": params}


@pytest.fixture(scope="module")
def no_decay(tmp_path_factory):
    return _runs(1.0, tmp_path_factory)


@pytest.fixture(scope="module")
def decay(tmp_path_factory):
    return _runs(0.2, tmp_path_factory)


def rows_of(result, rows):
    """The Result of some of its learners."""
    take = lambda x: np.asarray(x)[rows]  # noqa: E731
    return dataclasses.replace(
        result, payoff=take(result.payoff), success=take(result.success),
        steps=take(result.steps), best_fcs=take(result.best_fcs),
        best_payoff=take(result.best_payoff), state=jax.tree.map(take, result.state),
        params=jax.tree.map(take, result.params), learner_ids=take(result.learner_ids))


def _named_leaves(tree):
    return [(jax.tree_util.keystr(p), np.asarray(x))
            for p, x in jax.tree_util.tree_flatten_with_path(tree)[0]]


def assert_results_equal(got, want):
    """Every field bit for bit, dtypes included: the trials, the best FCSs, every state
    leaf, every params leaf (env's too), key, learner ids, config and env."""
    for name in ("payoff", "success", "steps", "best_fcs", "best_payoff", "key",
                 "learner_ids"):
        a, b = np.asarray(getattr(got, name)), np.asarray(getattr(want, name))
        assert a.dtype == b.dtype, (name, a.dtype, b.dtype)
        np.testing.assert_array_equal(a, b, err_msg=name)
    for f in dataclasses.fields(LearnerState):
        a, b = np.asarray(getattr(got.state, f.name)), np.asarray(getattr(want.state, f.name))
        assert a.dtype == b.dtype, (f.name, a.dtype, b.dtype)
        np.testing.assert_array_equal(a, b, err_msg=f"state.{f.name}")
    pa, pb = _named_leaves(got.params), _named_leaves(want.params)
    assert [n for n, _ in pa] == [n for n, _ in pb]
    for (name, a), (_, b) in zip(pa, pb):
        assert a.dtype == b.dtype, (name, a.dtype, b.dtype)
        np.testing.assert_array_equal(a, b, err_msg=f"params{name}")
    assert got.config == want.config
    assert got.env == want.env


@pytest.mark.parametrize("runs", ["no_decay", "decay"])
def test_saved_run_loads_back_field_by_field(runs, request):
    """``Result.save`` + ``fqjax.load_result`` give back every field, the params
    (per-learner learner and env leaves) leaf by leaf.

    Catches: ``load_result`` building the params with the env's defaults
    (``env=env.params``) instead of the saved env leaves."""
    r = request.getfixturevalue(runs)
    assert_results_equal(r["loaded"], r["first"])


def test_continuation_without_decay_equals_one_longer_run(no_decay):
    """explore_final = 1: the cosine factor is exactly 1 at every trial of both lengths,
    so 2 + 2 blocks (3 chunks, then 2 other ones, from the loaded file) must be the
    4-block run (one chunk) bit for bit in every field, although the programs differ
    (a schedule's program depends on the length).

    Catches: the continuation numbering its trials from 0 (``jnp.int32(b - done)``);
    ``_continuation`` ignoring the run's params (``params`` for
    ``init.params if params is None else params``: the defaults instead)."""
    for config in (CFG, TOTAL):
        params = no_decay["params"]
        for t in range(config.num_trials):
            assert np.all(np.asarray(schedules.explore_scale(t, params, config)) == 1.0)
    more, whole = no_decay["more"], no_decay["whole"]
    assert more.config == TOTAL
    assert_results_equal(more, whole)


def test_continuation_with_decay_follows_the_total_schedule(decay):
    """explore_final = 0.2: the continuation keeps the first run's history, key, ids,
    params, env; its new trials (4..7: 4 and 5 still decaying in the 4-block
    schedule, 6 and 7 at the final rate) are what the trial-by-trial oracle plays from
    the saved state with the 4-block closed-form rates (learners from each chunk:
    decisions and payoffs exactly, tables to last bits, best FCS with ties to the
    latest); a continuation of three of the learners alone, in chunks of 2, gives
    their rows bit for bit; and it is not the one longer run (documented).

    Catches: ``_programs`` sharing one blocks=1 program across lengths with a schedule
    (the new trials then run at the final rate from trial 1); a chunk continuing from
    the wrong learners' state (``x[:hi - lo]`` for ``x[lo:hi]``)."""
    first, loaded, more, whole = decay["first"], decay["loaded"], decay["more"], decay["whole"]
    done = CFG.num_trials
    for name in ("payoff", "success", "steps"):
        np.testing.assert_array_equal(getattr(more, name)[:, :done], getattr(first, name))
    assert more.config == TOTAL and more.env == first.env
    np.testing.assert_array_equal(more.key, first.key)
    np.testing.assert_array_equal(more.learner_ids, first.learner_ids)
    for (name, a), (_, b) in zip(_named_leaves(more.params), _named_leaves(first.params)):
        np.testing.assert_array_equal(a, b, err_msg=f"params{name}")

    rows = np.array([0, 10, 20])     # one from each first chunk, both second chunks
    start = rows_of(loaded, rows)
    lkeys = fqjax.keys.learner_keys(np.asarray(loaded.key), loaded.learner_ids[rows])
    state, per_trial = oracle_trials(TOTAL, start.params, lkeys, range(done, TOTAL.num_trials),
                                     state=start.state)
    got = rows_of(more, rows)
    assert_trials_match(got, state, per_trial, first=done)
    tpb = CFG.trials_per_block
    last_pay, last_fcs = stack(per_trial, "payoff")[:, -tpb:], stack(per_trial, "winners")[:, -tpb:]
    best_j = tpb - 1 - np.argmax(last_pay[:, ::-1], axis=1)
    np.testing.assert_array_equal(got.best_fcs, last_fcs[np.arange(3), best_j])
    np.testing.assert_array_equal(got.best_payoff, last_pay[np.arange(3), best_j])

    some = np.array([2, 9, 20])
    alone = fqjax.train(None, CFG, init=rows_of(loaded, some), chunk_size=2)
    assert_results_equal(alone, rows_of(more, some))

    assert not np.array_equal(whole.payoff[:, :done], first.payoff)   # decayed otherwise
    assert not np.array_equal(more.payoff[:, done:], whole.payoff[:, done:])
