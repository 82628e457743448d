"""``fqjax.evaluate``: the greedy test of a population's FCSs, chunked and sharded like
training; its program compiled ahead in a background thread; and ``fqjax.retest``, the
pick of ``best="retest"`` (shared with the trainer)."""
from __future__ import annotations

import threading

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec

from fqjax import keys
from fqjax.env.registry import resolve
from fqjax.learner.protocol import best_trial
from fqjax.population.layout import (
    CHUNK_PER_DEVICE,
    chunks,
    mesh,
    pad_ids,
    pad_rows,
    padding,
    shard_first,
)
from fqjax.population.params import check_count
from fqjax.population.programs import test_program
from fqjax.results.result import Result


def evaluate_fcs(root, ids, winners, params_b, config, env, devices, chunk_size,
                 retest=False, runs=None, first_run=0, rows=None):
    """Greedy (payoff, success, env steps) ``[N, F, runs]`` of ``winners`` i32[N, F,
    rules], in chunks of ``chunk_size`` learners, each padded and split across the
    devices; ``rows``: chunks of exactly that many rows instead (the last padded), so a
    re-test's rows run in the final test's program shape."""
    devices = tuple(devices)
    runs = env.num_test_starts if runs is None else runs
    program = test_program(config.structure(), env, devices, runs, first_run)
    on = mesh(devices)
    n = len(ids)
    if rows is None:
        bounds, per = chunks(n, chunk_size)
    else:
        bounds, per = [(lo, min(n, lo + rows)) for lo in range(0, n, rows)], rows
    flag = jnp.asarray(bool(retest))
    parts = []
    for lo, hi in bounds:
        pad = padding(hi - lo, devices, per)
        run_ids = pad_ids(ids[lo:hi], pad, int(ids.max()) + 1)
        k = shard_first(keys.learner_keys(root, jnp.asarray(run_ids)), on)
        w = shard_first(pad_rows(np.asarray(winners[lo:hi], np.int32), pad), on)
        p = shard_first(pad_rows(jax.tree.map(lambda x: x[lo:hi], params_b), pad), on)
        parts.append([x[:hi - lo] for x in jax.device_get(program(k, w, p, flag))])
    return tuple(np.concatenate(column) for column in zip(*parts))


def chunk_rows(n: int, devices, chunk_size: int) -> int:
    """The rows of the test program's chunks for ``n`` learners: the final test's chunk,
    padded (:func:`evaluate_fcs`); the re-test runs its rows in the same shape."""
    _, per = chunks(n, chunk_size)
    return per + padding(per, devices, per)


def first_copies(winners, block: int | None = None):
    """``i32[N, F]``: for each of learner n's F FCSs ``winners`` i32[N, F, rules], the
    index of the first FCS of that learner equal to it (itself for a first copy).
    ``block``: learners compared at a time (default: 64 MB of booleans)."""
    winners = np.asarray(winners)
    n, f = winners.shape[:2]
    block = block or max(1, 2 ** 26 // (f * f * max(1, winners.shape[2])))
    out = np.empty((n, f), np.int32)
    for lo in range(0, n, block):       # [block, F, F, rules] booleans at a time
        w = winners[lo:lo + block]
        same = (w[:, :, None] == w[:, None, :]).all(axis=-1)
        out[lo:lo + block] = same.argmax(axis=-1)
    return out


def pick_by_retest(root, ids, winners, params_b, config, env, devices, chunk_size,
                   lengths=None):
    """``best="retest"``'s pick among each learner's FCSs ``winners`` i32[N, F, rules]:
    every FCS re-tested greedily on the learner's re-test runs (``keys.retest_key``,
    ``env.num_test_starts`` of them, from the test starts), the best mean payoff, ties
    to the latest. Returns (FCS i32[N, rules], its score f32[N], the re-test's env
    steps i64[N]).

    The runs of an FCS depend on the learner's key and params and on the FCS alone, so
    an FCS that repeats within a learner's block scores the same each time: each
    distinct one is tested once (:func:`first_copies`) and its score copied, the same
    pick as testing all F. The distinct (learner, FCS) pairs are tested as rows of
    their own, ordered by ``lengths`` i32[N, F] (the trials' steps in training, a
    guess at the test's: longest first) so that a chunk of short runs stops early
    (:func:`fqjax.learner.rollout.score`), in chunks of the final test's shape (the
    same compiled program: :func:`chunk_rows`)."""
    winners = np.asarray(winners, np.int32)
    n, f = winners.shape[:2]
    first = first_copies(winners)
    rows, cols = np.nonzero(first == np.arange(f, dtype=np.int32))
    if lengths is not None:
        order = np.argsort(-np.asarray(lengths)[rows, cols], kind="stable")
        rows, cols = rows[order], cols[order]
    pay, _, steps = evaluate_fcs(root, np.asarray(ids)[rows], winners[rows, cols][:, None],
                                 jax.tree.map(lambda x: np.asarray(x)[rows], params_b),
                                 config, env, devices, chunk_size, retest=True,
                                 rows=chunk_rows(n, devices, chunk_size))
    distinct = np.empty((n, f), np.float32)
    distinct[rows, cols] = pay[:, 0].mean(-1)
    score = distinct[np.arange(n)[:, None], first]
    j = best_trial(score)
    per_pair = steps[:, 0].astype(np.int64).sum(-1)      # < 2**53: exact as a float64 sum
    total = np.bincount(rows, weights=per_pair, minlength=n).astype(np.int64)
    everyone = np.arange(n)
    return winners[everyone, j], score[everyone, j], total


def retest(result: Result, winners, *, devices=None, chunk_size=None):
    """The pick ``best="retest"`` makes, run on FCSs of a trained population: each of
    learner n's F FCSs ``winners[n]`` (i32[N, F, rules], e.g. the last block's from
    ``fqjax.train``'s callback) re-tested greedily from the env's test starts on the
    learner's own re-test runs (``fqjax.keys.retest_key``: the runs ``fqjax.train``
    runs, never the final test's), and the FCS with the best mean payoff kept (ties to
    the latest). A run trained with ``best="payoff"`` and re-tested here picks what
    the same run with ``best="retest"`` picks.

    Returns (best FCS i32[N, rules], its mean re-test payoff f32[N], the env steps the
    re-test took i64[N]: each distinct FCS of a learner is tested once, its score
    copied to its repeats). Chunked and sharded as :func:`evaluate`.
    """
    winners = np.asarray(winners)
    n, rules = result.num_learners, result.config.num_rules
    if winners.ndim != 3 or winners.shape[0] != n or winners.shape[2] != rules:
        raise ValueError(f"winners must have shape ({n}, F, {rules}), got {winners.shape}")
    devices = list(jax.local_devices() if devices is None else devices)
    chunk_size = check_count("chunk_size", chunk_size) or CHUNK_PER_DEVICE * len(devices)
    env = resolve(result.env)
    return pick_by_retest(jnp.asarray(result.key), np.asarray(result.learner_ids), winners,
                          result.params, result.config, env, devices, chunk_size)


def warm_evaluate(result_like, *, devices=None, chunk_size=None, runs=None):
    """Traces and compiles the greedy-test program of ``fqjax.evaluate`` for these
    learners in a background thread, so that the test after training finds it ready
    (the command line starts it before training: the compile overlaps the run).
    ``result_like``: (config, env, num_learners, params broadcast to [N]). Returns the
    thread."""
    config, env, n, params_b = result_like
    devices = tuple(jax.local_devices() if devices is None else devices)
    chunk_size = chunk_size or CHUNK_PER_DEVICE * len(devices)
    runs = env.num_test_starts if runs is None else runs

    def work():
        program = test_program(config.structure(), env, devices, runs, 0)
        sharding = NamedSharding(mesh(devices), PartitionSpec("learners"))
        m = chunk_rows(n, devices, chunk_size)
        spec = lambda shape, dtype: jax.ShapeDtypeStruct(shape, dtype, sharding=sharding)  # noqa
        args = (spec((m, 2), jnp.uint32), spec((m, 1, config.num_rules), jnp.int32),
                jax.tree.map(lambda x: spec((m,) + np.shape(x)[1:], np.asarray(x).dtype),
                             jax.device_get(params_b)),
                jax.ShapeDtypeStruct((), jnp.bool_))
        program.lower(*args).compile()

    thread = threading.Thread(target=work, daemon=True, name="fqjax-warm-evaluate")
    thread.start()
    return thread


def evaluate(result: Result, fcs=None, env=None, *, runs: int | None = None,
             first_run: int = 0, devices=None, chunk_size=None):
    """Greedy test of each learner's FCS (default: ``best_fcs``) from every test start
    of the env it was trained on (``result.env``; chase-ball: both poses), noise on.

    Returns (payoff f32[N, runs], success bool[N, runs]). Run i (default: one per
    test start, i = 0 .. num_test_starts - 1) starts from test start
    ``i % num_test_starts`` with key ``fqjax.keys.test_key(learner_key, i)``;
    ``runs`` and ``first_run`` pick other runs (e.g. ``first_run=2`` re-tests
    chase-ball's two poses on fresh noise). Runs in chunks (default 512 learners
    per device) split across the devices, so memory is bounded by the chunk.
    """
    env = resolve(result.env if env is None else env)
    fcs = result.best_fcs if fcs is None else np.asarray(fcs)
    if fcs.shape != result.best_fcs.shape:
        raise ValueError(f"fcs must have shape {result.best_fcs.shape}, got {fcs.shape}")
    runs = check_count("runs", runs)
    if not isinstance(first_run, (int, np.integer)) or isinstance(first_run, bool) \
            or not 0 <= first_run < 2 ** 30:
        raise ValueError(f"first_run must be an int in [0, 2**30), got {first_run!r}")
    devices = list(jax.local_devices() if devices is None else devices)
    chunk_size = check_count("chunk_size", chunk_size) or CHUNK_PER_DEVICE * len(devices)
    params = result.params
    if env is not result.env and params.env is not None and \
            jax.tree.structure(params.env) != jax.tree.structure(env.params):
        raise ValueError("evaluate: the env differs in kind from the one the result was "
                         "trained on; its params do not fit")
    pay, suc, _ = evaluate_fcs(jnp.asarray(result.key), np.asarray(result.learner_ids),
                               np.asarray(fcs)[:, None], params, result.config, env, devices,
                               chunk_size, runs=runs, first_run=int(first_run))
    return pay[:, 0], suc[:, 0]


#: The first name of :func:`evaluate`, kept working. (pytest collects any ``test_*``
#: function in a test module's namespace; ``__test__ = False`` keeps it out.)
test_fcs = evaluate
evaluate.__test__ = False
