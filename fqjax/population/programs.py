"""The compiled programs of a population: a fresh population (``init``), one block of
the protocol (``block``) and the greedy test (``test``), one program per device
(``shard_map`` over the learner axis), cached per (config, env, devices).

Inside the block program the learner state lives with the learner axis *last*
(``q: f32[rules, actions, N]``): the per-learner functions of
:mod:`fqjax.learner` run directly on those arrays (their semantic axes lead, batch
axes trail), so every elementwise op and every reduction over rules runs along
contiguous learners. The random numbers are drawn learner-last too
(:mod:`fqjax.core.rng`, keys ``u32[2, N]``).
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.sharding import PartitionSpec as P

from fqjax import keys
from fqjax.config import Config
from fqjax.core import ga, rng
from fqjax.learner.protocol import greedy_test, protocol_trial
from fqjax.learner.state import LearnerState, fired_dtype, init
from fqjax.population.layout import mesh, to_last
from fqjax.xla_options import compiler_options


class BlockOutput(NamedTuple):
    payoff: jax.Array     # f32[N, trials_per_block]
    success: jax.Array    # bool[N, trials_per_block]
    steps: jax.Array      # i32[N, trials_per_block]
    winners: jax.Array    # i32[N, trials_per_block, rules] the FCS of each trial
    #                       (train keeps it, and callbacks see it, for the last block
    #                       only; None before)


def block_program_key(config: Config) -> Config:
    """The Config a block program is compiled for: its structure, and the number of
    blocks too when an exploration schedule spans them (runs that differ only in
    what this drops share the program)."""
    if config.explore != "constant":
        return config.replace(best="payoff")
    return config.structure()


def programs(config: Config, env, devices=None):
    """The jitted (init, block) programs for one (config, env, devices).

    ``init`` and ``block`` take and return the learner state learner-last. ``block``
    runs as one program per device: each device steps its own learners with no
    communication, and skips the rest of a trial once all of them have finished it.
    """
    devices = tuple(jax.local_devices() if devices is None else devices)
    fired = jnp.dtype(fired_dtype(config.num_trials * env.max_steps)).name
    return _compiled_programs(block_program_key(config), env, devices, fired)


def _block_uniforms(keys_last, block, config: Config):
    """The GA's uniforms of a block's trials ``f32[T, 3, rules, N]``, drawn before the
    trial loop so they enter it as a buffer (drawn inside, XLA fuses the hash into
    the roulette's reductions and recomputes it for every action)."""
    t_all = block * config.trials_per_block + jnp.arange(config.trials_per_block)[:, None]
    k_all = rng.fold_in(rng.fold_in(keys_last, keys.TAG_TRIAL)[:, None], t_all)  # u32[2, T, N]
    return jnp.moveaxis(ga.draw_uniforms(keys.trial_keys(k_all)[0], config.num_rules), 2, 0)


@functools.lru_cache(maxsize=64)
def _compiled_programs(config: Config, env, devices: tuple, fired: str):

    def init_all(learner_keys, params):
        return to_last(jax.vmap(lambda k, p: init(k, p, config, fired))(learner_keys, params))

    def block_all(learner_keys, state, block, params):
        params_last = to_last(params)
        keys_last = learner_keys.T        # u32[2, N]: the numbers come out learner-last

        def one_trial(state, xs):
            j, u_ga_j = xs
            # The trial key is re-derived inside rather than sliced from the block's
            # keys: two hashes per learner, and a sliced key made XLA leave the loops
            # that use it scalar (+13%).
            state, out = protocol_trial(keys_last, block * config.trials_per_block + j, state,
                                        params_last, config, env, u_ga=u_ga_j)
            return state, (out.payoff, out.success, out.steps, out.winners)

        # The winners are stored as u8 but carried through the trial loop as i32
        # (a u8 carry made the block 20% slower on XLA:CPU).
        stored = state.winners.dtype
        state = state.replace(winners=state.winners.astype(jnp.int32))
        state, outs = jax.lax.scan(one_trial, state, (jnp.arange(config.trials_per_block),
                                                      _block_uniforms(keys_last, block, config)))
        state = state.replace(winners=state.winners.astype(stored))
        # outs: [trials, N] and [trials, rules, N] -> learner-first for the host.
        return state, BlockOutput(*(jnp.moveaxis(o, -1, 0) for o in outs))

    first = P("learners")
    last = lambda ndim: P(*([None] * (ndim - 1)), "learners")  # noqa: E731
    state_spec = LearnerState(q=last(3), dq=last(3), fitness=last(3), winners=last(2),
                              fired=last(2))
    block = jax.shard_map(block_all, mesh=mesh(devices),
                          in_specs=(first, state_spec, P(), first),
                          out_specs=(state_spec, BlockOutput(first, first, first, first)),
                          check_vma=False)
    options = compiler_options()   # batch-independent sums (fqjax.xla_options)
    return (jax.jit(init_all, compiler_options=options),
            jax.jit(block, donate_argnums=(1,), compiler_options=options))


@functools.lru_cache(maxsize=64)
def test_program(config: Config, env, devices: tuple, runs: int, first_run: int):
    """Greedy payoff, success and env steps ``[n, F, runs]`` of F FCSs per learner
    (:func:`fqjax.learner.protocol.greedy_test`), sharded over the learners (one
    program per device). Its last argument, a bool scalar, picks the runs: the final
    test's (False) or ``best="retest"``'s (True), so one program serves both.
    ``config``: its structure (``Config.structure``)."""

    def test_all(learner_keys, winners, params, retest):
        return jax.vmap(lambda k, w, p: greedy_test(k, w, p, config, env, runs, first_run,
                                                    retest, True))(learner_keys, winners, params)

    first = P("learners")
    return jax.jit(jax.shard_map(test_all, mesh=mesh(devices), in_specs=(first, first, first, P()),
                                 out_specs=(first,) * 3, check_vma=False),
                   compiler_options=compiler_options())
