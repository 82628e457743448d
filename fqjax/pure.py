"""``make_train``: the whole protocol for one learner as a pure function (PureJaxRL style).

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

from fqjax import env as envcall
from fqjax import keys, schedules
from fqjax.config import Config, Params
from fqjax.learner import (
    LearnerState,
    as_raw_key,
    draw_trial,
    fired_dtype,
    init,
    step_uniforms,
    trial,
    trial_start,
)


class TrainOutput(NamedTuple):
    payoff: jax.Array       # f32[trials] normalised trial payoff
    success: jax.Array      # bool[trials]
    steps: jax.Array        # i32[trials]
    best_fcs: jax.Array     # i32[rules] winners of the best trial of the last block
    best_payoff: jax.Array  # f32[] its payoff (best="retest": its mean re-test payoff)
    state: LearnerState     # the final learner state


def make_train(config: Config | None = None, env=None):
    """The pure ``train_fn(key, params) -> TrainOutput`` of one learner for ``config``
    (default ``fqjax.default_config(env)``) on ``env`` (default chase-ball).

    ``params``: a :class:`fqjax.Params` of scalars (``vmap`` it for a batch);
    ``params.env = None`` means the env's own numbers. Checks the env and config
    once, here, before anything is traced.
    """
    from fqjax.partitions import default_config
    from fqjax.trainer import _check_env
    env = envcall.resolve(env)
    config = default_config(env) if config is None else config
    if not isinstance(config, Config):
        raise TypeError(f"config must be fqjax.Config, got {type(config).__name__}")
    _check_env(env, config)
    fired = fired_dtype(config.num_trials * env.max_steps)
    tpb = config.trials_per_block

    def train_fn(key, params: Params) -> TrainOutput:
        if not isinstance(params, Params):
            raise TypeError(f"params must be fqjax.Params, got {type(params).__name__}")
        if params.env is None:
            params = params.replace(env=env.params)
        lkey = as_raw_key(key)
        state = init(lkey, params, config, fired)

        def one_trial(state, t):
            tkey = keys.trial_key(lkey, t)
            rand = draw_trial(tkey, config, env)
            k_ga = keys.trial_keys(tkey)[0]
            start = trial_start(rand, t, params, config, env)
            state, out = trial(rand, lambda s: step_uniforms(k_ga, s, config), state, start,
                               schedules.at_trial(params, t, config), config, env)
            return state, out

        state, outs = jax.lax.scan(one_trial, state, jnp.arange(config.num_trials))
        last = jax.tree.map(lambda x: x[-tpb:], outs)
        if config.best == "retest":
            from fqjax.greedy import test_run
            runs = jnp.arange(env.num_test_starts)
            run_keys = jax.vmap(lambda i: keys.retest_key(lkey, i))(runs)
            score = jax.vmap(lambda w: jax.vmap(
                lambda k, i: test_run(k, w, i, params, config, env).payoff)(run_keys, runs)
                .mean())(last.winners)
        else:
            score = last.payoff
        # The best trial of the last block; ties go to the latest.
        j = tpb - 1 - jnp.argmax(score[::-1])
        return TrainOutput(payoff=outs.payoff, success=jnp.asarray(outs.success, bool),
                           steps=outs.steps, best_fcs=last.winners[j], best_payoff=score[j],
                           state=state)

    return train_fn
