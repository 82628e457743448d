"""The paper's protocol for one learner: trial t from the learner's key, the best FCS
of the last block, and ``make_train`` (the whole protocol as one pure function,
PureJaxRL style).

``protocol_trial`` is the one home of "trial t of a learner": the population
trainer (:mod:`fqjax.population`) runs it on learner-last batches, ``make_train``
on one learner. ``greedy_test`` is the one home of a learner's greedy test (and of
``best="retest"``'s re-test), ``best_trial`` of the pick of the best trial (ties go
to the latest).

``train_fn = fqjax.make_train(config, env)`` gives ``train_fn(key, params) ->
TrainOutput``, which a user can ``jax.jit`` and ``jax.vmap`` (over keys, params, or
both) inside their own program: the trials are a ``lax.scan``, the steps a
``while_loop`` inside it, and nothing leaves JAX. ``key`` is the learner's key: learner i of
``fqjax.train(seed, ...)`` uses ``jax.random.fold_in(jax.random.PRNGKey(seed), i)``,
and then gets the same trials (``tests/test_pure.py``). ``fqjax.train`` stays the
fast path for big runs (learner-last batches, one program per device, chunks).
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from fqjax import keys
from fqjax.config import Config, Params
from fqjax.core import rng
from fqjax.defaults import derived_config
from fqjax.env.protocol import check_fits
from fqjax.env.registry import resolve
from fqjax.learner import schedules
from fqjax.learner.randoms import draw_trial, step_uniforms
from fqjax.learner.rollout import score_test_run
from fqjax.learner.state import LearnerState, fired_dtype, init
from fqjax.learner.trial import trial, trial_start


class TrainOutput(NamedTuple):
    payoff: jax.Array       # f32[trials] normalised trial payoff
    success: jax.Array      # bool[trials]
    steps: jax.Array        # i32[trials]
    best_fcs: jax.Array     # i32[rules] winners of the best trial of the last block
    best_payoff: jax.Array  # f32[] its payoff (best="retest": its mean re-test payoff)
    state: LearnerState     # the final learner state


def protocol_trial(learner_key, t, state: LearnerState, params, config: Config, env,
                   u_ga=None):
    """Trial ``t`` of the protocol for a learner with key ``learner_key`` (raw
    ``u32[2]``, or ``u32[2, B...]`` for learner-last batches): its random numbers
    from trial key t, its start (the test starts in turn or a random one), the
    exploration schedule's params for trial t; returns (LearnerState, TrialOutput).

    ``u_ga``: the GA's uniforms of the trial, if drawn already (the trainer draws a
    block's before its trial loop, so they enter it as a buffer: drawn inside, XLA
    fused the hash into the roulette's reductions and recomputed it per action)."""
    tkey = keys.trial_key(learner_key, t)
    rand = draw_trial(tkey, config, env)
    if u_ga is not None:
        rand = rand._replace(u_ga=u_ga)
    k_ga = keys.trial_keys(tkey)[0]
    start = trial_start(rand, t, params, config, env)
    return trial(rand, lambda s: step_uniforms(k_ga, s, config), state, start,
                 schedules.at_trial(params, t, config), config, env)


def greedy_test(learner_key, fcs_set, params, config: Config, env, runs: int,
                first_run: int = 0, retest=False, steps: bool = False):
    """Greedy payoff and success ``[F, runs]`` of F FCSs ``fcs_set`` i32[F, rules] of
    one learner. Run i (from ``first_run``) starts from the env's test start
    ``i % num_test_starts`` with key ``keys.test_key(learner_key, i)`` (the final
    test) or ``keys.retest_key(learner_key, i)`` (``best="retest"``'s selection); the
    same runs for each FCS. ``retest`` may be traced (a bool scalar): one compiled
    program then runs both. ``steps``: also each run's env steps ``i32[F, runs]``.

    With one FCS (the final test) its runs are the rows of one ``vmap``; JAX batches
    the step loop's body once per vmap level and pass, and a vmap for the single FCS
    made tracing the population's test 1.5x slower (docs/speed.md). With several (the
    re-test) the FCSs keep their own vmap: as rows, each run carried its FCS's winners
    and the re-test ran 7% slower. The params stay outside both (copied onto every
    row, XLA compiled Acrobot-v1's dynamics to other float bits)."""
    tag = jnp.where(retest, keys.TAG_RETEST, keys.TAG_TEST)   # keys.retest_key / test_key
    stream = rng.fold_in(learner_key, tag)
    index = first_run + jnp.arange(runs)
    run_keys = jax.vmap(lambda i: rng.fold_in(stream, i))(index)

    def per_fcs(w):
        r = jax.vmap(lambda k, i: score_test_run(k, w, i % env.num_test_starts, params,
                                                 config, env))(run_keys, index)
        return (r.payoff, jnp.asarray(r.success, bool)) + ((r.steps,) if steps else ())
    if fcs_set.shape[0] == 1:
        return tuple(o[None] for o in per_fcs(jnp.asarray(fcs_set)[0]))
    return jax.vmap(per_fcs)(fcs_set)


def best_trial(score):
    """Index of the best of a block's trials (last axis of ``score``); ties go to the
    latest trial. NumPy in, NumPy out; JAX in, JAX out."""
    xp = jnp if isinstance(score, jax.Array) else np
    n = score.shape[-1]
    return n - 1 - xp.argmax(score[..., ::-1], axis=-1)


def make_train(config: Config | None = None, env=None):
    """The pure ``train_fn(key, params) -> TrainOutput`` of one learner for ``config``
    (default :func:`fqjax.defaults.derived_config` of ``env``, which is also
    ``fqjax.default_config(env)``) on ``env`` (default chase-ball).

    ``params``: a :class:`fqjax.Params` of scalars (``vmap`` it for a batch);
    ``params.env = None`` means the env's own numbers. Checks the env and config
    once, here, before anything is traced. ``jax.jit(jax.vmap(train_fn),
    compiler_options=fqjax.compiler_options())`` gives ``fqjax.train``'s bits at any
    batch size (with XLA:CPU's defaults, sums over hundreds of learners may round
    differently: docs/speed.md).
    """
    env = resolve(env)
    config = derived_config(env) if config is None else config
    if not isinstance(config, Config):
        raise TypeError(f"config must be fqjax.Config, got {type(config).__name__}")
    check_fits(env, config)
    fired = fired_dtype(config.num_trials * env.max_steps)
    tpb = config.trials_per_block

    def train_fn(key, params: Params) -> TrainOutput:
        if not isinstance(params, Params):
            raise TypeError(f"params must be fqjax.Params, got {type(params).__name__}")
        if params.env is None:
            params = params.replace(env=env.params)
        lkey = keys.raw_key(key)
        state = init(lkey, params, config, fired)

        def one_trial(state, t):
            return protocol_trial(lkey, t, state, params, config, env)

        state, outs = jax.lax.scan(one_trial, state, jnp.arange(config.num_trials))
        last = jax.tree.map(lambda x: x[-tpb:], outs)
        if config.best == "retest":
            pay, _ = greedy_test(lkey, last.winners, params, config, env,
                                 env.num_test_starts, retest=True)
            score = pay.mean(axis=-1)
        else:
            score = last.payoff
        j = best_trial(score)
        return TrainOutput(payoff=outs.payoff, success=jnp.asarray(outs.success, bool),
                           steps=outs.steps, best_fcs=last.winners[j], best_payoff=score[j],
                           state=state)

    return train_fn
