"""The population trainer: the paper's protocol for N learners of any environment.

``train`` runs ``config.blocks`` blocks of ``config.trials_per_block`` trials
for ``num_learners`` independent learners. One compiled program plays one block
for the whole batch (trials and steps ``lax.scan``-ed); a host loop calls it
once per block, which is where progress is reported. Learner i's randomness is
``fold_in(key, learner_ids[i])`` (:mod:`fqjax.keys`), so its results depend only
on its own id and params: not on N or its batch position.

Layout: the public API has the learner axis first. Inside the compiled program
the learner state lives with the learner axis *last* (``q: f32[rules, actions,
N]``): the per-learner functions of ``learner.trial`` run directly on those
arrays (their semantic axes lead, batch axes trail), so every elementwise op and
every reduction over rules runs along contiguous learners. The random numbers
are drawn learner-last too (:mod:`fqjax.core.rng`, keys ``u32[2, N]``), and each
device runs its share of the learners as its own program (``shard_map``).
"""
from __future__ import annotations

import dataclasses
import functools
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from fqjax import env as envcall
from fqjax import keys, schedules
from fqjax.config import Config, Params, env_defaults, env_leaves, validate_params
from fqjax.core import ga, rng
from fqjax.greedy import test_run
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


class BlockOutput(NamedTuple):
    payoff: jax.Array     # f32[N, trials_per_block]
    success: jax.Array    # bool[N, trials_per_block]
    steps: jax.Array      # i32[N, trials_per_block]
    winners: jax.Array    # i32[N, trials_per_block, rules] the FCS of each trial
    #                       (train keeps it for the last block only; None before)


@dataclasses.dataclass
class Result:
    """What ``train`` returns (host NumPy arrays; leading axis = learners)."""

    payoff: np.ndarray       # f32[N, trials] normalised trial payoff in [0, 1]
    success: np.ndarray      # bool[N, trials]
    steps: np.ndarray        # i32[N, trials] environment steps each trial took
    best_fcs: np.ndarray     # i32[N, rules] winners of the best trial of the last block
    best_payoff: np.ndarray  # f32[N] its payoff (config.best="retest": mean re-test payoff)
    state: LearnerState      # final learner state, leaves with a leading N axis
    config: Config
    params: Params           # the params as used (every leaf broadcast to [N])
    key: np.ndarray          # the root key
    learner_ids: np.ndarray  # i32[N]
    env: Any = None          # the environment trained on

    @property
    def num_learners(self) -> int:
        return self.payoff.shape[0]

    def block_mean(self, name: str = "payoff") -> np.ndarray:
        """f32[N, blocks]: per-learner mean of ``payoff``/``success``/``steps`` per block."""
        x = np.asarray(getattr(self, name), np.float64)
        return x.reshape(x.shape[0], self.config.blocks, self.config.trials_per_block).mean(-1)

    def rule_table(self, i: int, sort: str | None = None):
        """Learner ``i``'s best FCS as linguistic rules (see ``fqjax.portable.rules``)."""
        from fqjax.portable import deploy, rules
        return rules.rule_table(deploy.from_dict(rules.fcs_dict(self, i)), sort)

    def learner_key(self, i: int):
        return jax.random.fold_in(jnp.asarray(self.key), int(self.learner_ids[i]))

    def save(self, path) -> None:
        """Writes the run to ``path`` (``.npz``, atomic); ``fqjax.load_result`` reads it
        back, and ``fqjax.train(None, init=...)`` continues it bit-identically."""
        from fqjax.result_file import save_result
        save_result(path, self)


def as_key(key):
    """Raw ``u32[2]`` key data from an int seed or a key array (raw or typed)."""
    if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
        return jax.random.PRNGKey(int(key))
    try:
        key = as_raw_key(key)
    except TypeError:
        raise ValueError(f"key must be an int seed or a PRNG key, got {key!r}") from None
    if key.shape != (2,) or key.dtype != jnp.uint32:
        raise ValueError(f"key must be an int seed or a PRNG key, got {key!r}")
    return key


def broadcast_params(params: Params, num_learners: int, env=None) -> Params:
    """Checks ``params`` (against ``env``, default chase-ball) and gives every leaf a
    leading learner axis of ``num_learners``; ``params.env = None`` becomes ``env.params``.
    Learner leaves become f32; env leaves keep the kind of the env's default (bool,
    int32 or f32)."""
    env = envcall.resolve(env)
    validate_params(params, num_learners, env)
    if params.env is None:
        params = params.replace(env=env.params)
    kinds = [np.asarray(x) for _, x in env_leaves(env_defaults(env))]

    def cast(x, default):
        x, dtype = np.asarray(x), default.dtype
        if dtype == np.bool_:
            dtype = np.bool_
        elif np.issubdtype(dtype, np.integer):
            dtype = np.int32
        else:
            dtype = np.float32
        return jnp.asarray(np.broadcast_to(x.astype(dtype), (num_learners,) + default.shape))

    scalar = np.float32(0)
    learner = {f.name: cast(getattr(params, f.name), scalar)
               for f in dataclasses.fields(params) if f.name != "env"}
    leaves, tree = jax.tree.flatten(params.env)
    env_b = jax.tree.unflatten(tree, [cast(x, k) for x, k in zip(leaves, kinds)])
    return params.replace(**learner, env=env_b)


def _check_env(env, config: Config):
    """The env fits the config: inputs, commands, start schedule, blend."""
    envcall.check_env(env)
    if len(env.command_names) != config.num_actions:
        raise ValueError(f"the env has {len(env.command_names)} commands "
                         f"{tuple(env.command_names)}, but Config.num_actions = "
                         f"{config.num_actions} (fqjax.default_config(env) sets it)")
    if len(env.obs_names) != config.num_inputs:
        raise ValueError(f"the env has {len(env.obs_names)} inputs {tuple(env.obs_names)}, "
                         f"but Config.centers has {config.num_inputs} rows "
                         "(fqjax.default_config(env) builds its partitions)")
    if config.inference == "blend" and not hasattr(env, "step_blend"):
        raise ValueError(f"Config.inference='blend' needs env.step_blend (a step on a mix of "
                         f"commands); {type(env).__name__} has none")
    own = getattr(env, "start", None)
    if own is not None and own != config.start:
        raise ValueError(f"the trainer takes its start schedule from Config.start "
                         f"({config.start!r}), but the env was built with start={own!r}: "
                         f"use Config(start={own!r}) or an env with start={config.start!r}")


def to_last(tree):
    """Moves every leaf's leading (learner) axis to the end."""
    return jax.tree.map(lambda x: jnp.moveaxis(x, 0, -1), tree)


def _programs(config: Config, env, devices=None):
    """The jitted (init, block) programs for one (config, env, devices).

    ``init`` and ``block`` take and return the learner state learner-last. The
    number of blocks (unless an exploration schedule spans them) and the best-FCS
    rule do not change the programs, so runs that differ only in those share them. ``block`` runs as one program per
    device (``shard_map`` over the learner axis): each device steps its own
    learners with no communication, and skips the rest of a trial once all of
    them have finished it.
    """
    devices = tuple(jax.local_devices() if devices is None else devices)
    fired = jnp.dtype(fired_dtype(config.num_trials * env.max_steps)).name
    # An exploration schedule depends on the protocol's length; else one program
    # serves every number of blocks.
    shared = config.replace(best="payoff") if config.explore != "constant" else config.replace(
        blocks=1, best="payoff")
    return _compiled_programs(shared, env, devices, fired)


@functools.lru_cache(maxsize=64)
def _compiled_programs(config: Config, env, devices: tuple, fired: str):

    def init_all(keys_, params):
        return to_last(jax.vmap(lambda k, p: init(k, p, config, fired))(keys_, params))

    def block_all(keys_, state, block, params):
        params_last = to_last(params)

        # Learner-last keys u32[2, N]: the numbers come out learner-last.
        keys_last = keys_.T
        js = jnp.arange(config.trials_per_block)
        # The GA's uniforms of the block's trials, drawn before the trial loop so
        # they enter it as a buffer (drawn inside, XLA fuses the hash into the
        # roulette's reductions and recomputes it for every action).
        t_all = block * config.trials_per_block + js[:, None]
        k_all = rng.fold_in(rng.fold_in(keys_last, keys.TAG_TRIAL)[:, None], t_all)  # u32[2, T, N]
        u_ga = jnp.moveaxis(ga.draw_uniforms(keys.trial_keys(k_all)[0], config.num_rules), 2, 0)

        def one_trial(state, xs):
            j, u_ga_j = xs
            t = block * config.trials_per_block + j
            # Re-derived here rather than sliced from k_all: two hashes per learner,
            # and a sliced key made XLA leave the loops that use it scalar (+13%).
            tkeys = keys.trial_key(keys_last, t)
            rand = draw_trial(tkeys, config, env)._replace(u_ga=u_ga_j)
            k_ga = keys.trial_keys(tkeys)[0]
            ga_u = lambda s: step_uniforms(k_ga, s, config)  # noqa: E731
            start = trial_start(rand, t, params_last, config, env)
            params_t = schedules.at_trial(params_last, t, config)
            state, out = trial(rand, ga_u, state, start, params_t, config, env)
            return state, (out.payoff, out.success, out.steps, out.winners)

        # The winners are stored as u8 but carried through the trial loop as i32
        # (a u8 carry made the block 20% slower on XLA:CPU).
        stored = state.winners.dtype
        state = state.replace(winners=state.winners.astype(jnp.int32))
        state, outs = jax.lax.scan(one_trial, state, (js, u_ga))
        state = state.replace(winners=state.winners.astype(stored))
        # outs: [trials, N] and [trials, rules, N] -> learner-first for the host.
        return state, BlockOutput(*(jnp.moveaxis(o, -1, 0) for o in outs))

    from jax.sharding import PartitionSpec as P
    first = P("learners")
    last = lambda ndim: P(*([None] * (ndim - 1)), "learners")  # noqa: E731
    state_spec = LearnerState(q=last(3), dq=last(3), fitness=last(3), winners=last(2),
                              fired=last(2))
    block = jax.shard_map(block_all, mesh=_mesh(devices),
                          in_specs=(first, state_spec, P(), first),
                          out_specs=(state_spec, BlockOutput(first, first, first, first)),
                          check_vma=False)
    return (jax.jit(init_all), jax.jit(block, donate_argnums=(1,)))


@functools.lru_cache(maxsize=64)
def _test_program(config: Config, env, devices: tuple, retest: bool, runs: int,
                  first_run: int):
    """Greedy payoff and success ``[n, F, runs]`` of F FCSs per learner, sharded over
    the learners (one program per device). Run i (from ``first_run``) starts from the
    env's test start ``i % num_test_starts`` with key ``keys.test_key(lkey, i)`` (the
    final test) or ``keys.retest_key(lkey, i)`` (``best="retest"``'s selection),
    the same runs for a learner's F FCSs."""
    run_key = keys.retest_key if retest else keys.test_key

    def one(lkey, fcs_set, p):
        index = first_run + jnp.arange(runs)
        run_keys = jax.vmap(lambda i: run_key(lkey, i))(index)

        def per_fcs(w):
            r = jax.vmap(lambda k, i: test_run(k, w, i % env.num_test_starts, p, config, env))(
                run_keys, index)
            return r.payoff, jnp.asarray(r.success, bool)
        return jax.vmap(per_fcs)(fcs_set)

    def test_all(keys_, winners, params):
        return jax.vmap(one)(keys_, winners, params)

    from jax.sharding import PartitionSpec as P
    first = P("learners")
    return jax.jit(jax.shard_map(test_all, mesh=_mesh(devices), in_specs=(first, first, first),
                                 out_specs=(first, first), check_vma=False))


#: Learners per device are padded to a multiple of this (16 f32 = one AVX-512 vector).
LANES = 16
#: Default learners per device in one chunk (``fqjax bench``: throughput per
#: learner falls once a chunk's state outgrows the caches).
CHUNK_PER_DEVICE = 512


def _mesh(devices):
    from jax.sharding import Mesh
    return Mesh(np.asarray(devices), ("learners",))


def _shard_last(tree, mesh):
    """Places every leaf with its last (learner) axis split across ``mesh``."""
    from jax.sharding import NamedSharding, PartitionSpec
    put = lambda x: jax.device_put(  # noqa: E731
        x, NamedSharding(mesh, PartitionSpec(*([None] * (x.ndim - 1)), "learners")))
    return jax.tree.map(put, tree)


def _shard_first(tree, mesh):
    """Places every leaf with its first (learner) axis split across ``mesh``."""
    from jax.sharding import NamedSharding, PartitionSpec
    return jax.tree.map(lambda x: jax.device_put(x, NamedSharding(mesh, PartitionSpec(
        "learners"))), tree)


def _padding(n: int, devices, pad_to=None) -> int:
    """Extra learners that make ``n`` at least ``pad_to`` and a whole number of
    16-lane vectors per device. (Then every learner's arithmetic runs in XLA's
    vectorised loops: a remainder loop may compute transcendental functions with
    other code, a last-bit difference that would make a learner's results depend
    on N.)"""
    target = max(n, pad_to or 0)
    return target - n + (-target % (len(devices) * LANES))


def _pad_ids(ids, pad, pad_from=None):
    """Padding learners take ids past every real one; their results are dropped."""
    return np.concatenate([ids, (ids.max() if pad_from is None else pad_from - 1) + 1
                           + np.arange(pad, dtype=np.int32)]).astype(np.int32)


def _pad_rows(tree, pad):
    """Every leaf padded along axis 0 with copies of its last row (host NumPy: one
    eager jnp op per leaf and chunk cost more than the copy)."""
    return jax.tree.map(lambda x: np.concatenate([x, np.repeat(x[-1:], pad, 0)]),
                        jax.device_get(tree))


def prepare(root, config: Config, params_b: Params, ids, env, devices=None, pad_to=None,
            pad_from=None, state0=None):
    """Keys, initial state (learner-last) and params, padded and placed on the devices.

    Learners are padded with extra ids to at least ``pad_to`` and to a whole
    number of 16-lane vectors per device. ``state0`` (a learner-first
    :class:`LearnerState` on the host) continues from that state instead of a fresh
    one. Returns (keys, state, params, (init, block) programs).
    """
    devices = list(jax.local_devices() if devices is None else devices)
    if not devices:
        raise ValueError("devices must name at least one device")
    mesh = _mesh(devices)
    pad = _padding(len(ids), devices, pad_to)
    run_ids = _pad_ids(ids, pad, pad_from)
    run_params = _pad_rows(params_b, pad)
    programs = _programs(config, env, devices)
    keys_ = _shard_first(keys.learner_keys(root, jnp.asarray(run_ids)), mesh)
    run_params = _shard_first(run_params, mesh)
    if state0 is None:
        state = _shard_last(programs[0](keys_, run_params), mesh)
    else:
        state = _shard_last(jax.tree.map(lambda x: np.moveaxis(x, 0, -1),
                                         _pad_rows(state0, pad)), mesh)
    return keys_, state, run_params, programs


learner_keys = keys.learner_keys


def _check_learner_ids(learner_ids, num_learners):
    if learner_ids is None:
        return np.arange(num_learners, dtype=np.int32)
    ids = np.asarray(learner_ids)
    if ids.shape != (num_learners,) or not np.issubdtype(ids.dtype, np.integer):
        raise ValueError(f"learner_ids must be ints of shape ({num_learners},), "
                         f"got {ids.dtype} {ids.shape}")
    if ids.min() < 0 or ids.max() >= 2 ** 31 - 2 ** 20:
        raise ValueError("learner_ids must be non-negative and below 2**31 - 2**20")
    return ids.astype(np.int32)


def _check_count(name, value, allow_none=True):
    if value is None and allow_none:
        return None
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{name} must be a positive int, got {value!r}")
    return int(value)


def _chunks(n: int, chunk_size: int):
    """[(lo, hi)]: ``n`` learners in equal chunks of at most ``chunk_size``."""
    n_chunks = -(-n // chunk_size)
    per = -(-n // n_chunks)
    return [(c * per, min(n, (c + 1) * per)) for c in range(n_chunks)], per


def train(key, config: Config | None = None, params: Params | None = None,
          num_learners: int | None = None, env=None, *, learner_ids=None, devices=None,
          chunk_size: int | None = None, pad_to: int | None = None,
          callback: Callable[[int, BlockOutput], None] | None = None,
          init: Result | None = None) -> Result:
    """Runs the paper's protocol for ``num_learners`` learners; returns a :class:`Result`.

    Args:
      key: int seed or PRNG key, raw or typed (the root of every learner's key).
      config: static structure and protocol (default ``fqjax.default_config(env)``;
        for chase-ball that is ``Config()``).
      params: numeric hyperparameters; each leaf a scalar (shared) or with shape
        ``(num_learners,)`` (default ``default_params(config, env)``). Environment
        numbers come from ``params.env`` (None: the env's own, ``env.params``).
      num_learners: N (default 1, or init's).
      env: the environment: an object with the protocol of :mod:`fqjax.env`, or a
        name for :func:`fqjax.make_env` (default chase-ball); its ``max_steps`` is
        the trial length.
      learner_ids: i32[N] ids whose keys ``fold_in(key, id)`` the learners use
        (default ``arange(N)``); learner i's results depend only on its id and
        params. Equal ids give equal random numbers (paired comparisons across
        configurations in one batch, as sweeps do).
      devices: the devices to split the learners across (default: all local
        devices; ``import fqjax`` gives a CPU one device per core when JAX has
        not started yet). N is padded to a multiple of 16 x the device count
        with extra learners whose results are dropped. Results do not depend on
        the device count or on N.
      chunk_size: learners per chunk (default 512 per device); chunks run one
        after the other through the same compiled program. Results do not
        depend on it.
      pad_to: pad every chunk to at least this many learners, so that calls
        with different ``num_learners`` share one compiled program (the sweep
        runner's last, smaller chunk). Results do not depend on it.
      callback: called as ``callback(block, BlockOutput)`` (NumPy) after each block.
      init: a :class:`Result` (e.g. ``fqjax.load_result(path)``) to continue: runs
        ``config.blocks`` more blocks from its final state, with its key, learner
        ids, env and params (unless given), the trials numbered on from its last;
        returns the whole history. Bit for bit the same as one run of the total
        length with ``explore="constant"``. With an exploration schedule the first
        run decayed over its own length; the new trials follow the schedule of the
        total length, so such a continuation is not the same as one longer run.
    """
    if init is not None:
        env = init.env if env is None else env
        config = init.config if config is None else config   # blocks: how many more
    env = envcall.resolve(env)
    if config is None:
        from fqjax.partitions import default_config
        config = default_config(env)
    if not isinstance(config, Config):
        raise TypeError(f"config must be fqjax.Config, got {type(config).__name__}")
    done = 0
    if init is not None:
        key, num_learners, learner_ids, params, done = _continuation(
            init, key, config, num_learners, learner_ids, params, env)
        config = config.replace(blocks=done + config.blocks)
    num_learners = _check_count("num_learners", 1 if num_learners is None else num_learners,
                                allow_none=False)
    if params is None:
        from fqjax.config import default_params
        params = default_params(config, env)
    root = as_key(key)
    _check_env(env, config)
    pb = broadcast_params(params, num_learners, env)
    ids = _check_learner_ids(learner_ids, num_learners)
    devices = list(jax.local_devices() if devices is None else devices)
    chunk_size = _check_count("chunk_size", chunk_size) or CHUNK_PER_DEVICE * len(devices)
    pad_to = _check_count("pad_to", pad_to)
    from fqjax import cpu
    cpu.warn_if_one_device(devices)
    # Learners run in chunks of at most chunk_size (all chunks the same shape, so
    # one compiled program); each chunk's state stays on the devices.
    bounds, per_chunk = _chunks(num_learners, chunk_size)
    pb_host = jax.device_get(pb)
    runs = []
    for lo, hi in bounds:
        sl = jax.tree.map(lambda x: x[lo:hi], pb_host)
        s0 = None if init is None else jax.tree.map(lambda x: np.asarray(x)[lo:hi], init.state)
        runs.append(list(prepare(root, config, sl, ids[lo:hi], env, devices,
                                 pad_to=max(per_chunk, pad_to or 0),
                                 pad_from=int(ids.max()) + 1, state0=s0)))
    block_all = runs[0][3][1]
    outs = []
    if init is not None:    # the history so far (its last block's FCSs are not kept)
        outs.append(BlockOutput(np.asarray(init.payoff), np.asarray(init.success),
                                np.asarray(init.steps), None))
    for b in range(done, config.blocks):
        parts = []
        for (lo, hi), run in zip(bounds, runs):
            keys_, state, run_params, _ = run
            run[1], out = block_all(keys_, state, jnp.int32(b), run_params)
            parts.append((hi - lo, out))
        host = [jax.device_get(tuple(o)) for _, o in parts]
        out = BlockOutput(*(np.concatenate([h[i][:n] for (n, _), h in zip(parts, host)])
                            for i in range(4)))
        if b < config.blocks - 1:
            out = out._replace(winners=None)  # only the last block's FCSs are kept
        outs.append(out)
        if callback is not None:
            callback(b, out)
    state = jax.tree.map(
        lambda *xs: np.concatenate([np.moveaxis(x, -1, 0)[:hi - lo]
                                    for x, (lo, hi) in zip(xs, bounds)]),
        *[jax.device_get(run[1]) for run in runs])
    last = outs[-1]
    if config.best == "retest":
        pay, _ = _evaluate(root, ids, last.winners, pb_host, config, env, devices, chunk_size,
                           retest=True)
        score = pay.mean(-1)
    else:
        score = last.payoff
    # The best trial of the last block; ties go to the latest.
    tpb = config.trials_per_block
    best_j = tpb - 1 - np.argmax(score[:, ::-1], axis=1)
    rows = np.arange(num_learners)
    cat = lambda name: np.concatenate([getattr(o, name) for o in outs], axis=1)  # noqa: E731
    return Result(payoff=cat("payoff"), success=cat("success"), steps=cat("steps"),
                  best_fcs=last.winners[rows, best_j], best_payoff=score[rows, best_j],
                  state=state, config=config, params=pb_host,
                  key=np.asarray(root), learner_ids=ids, env=env)


def _continuation(init: Result, key, config: Config, num_learners, learner_ids, params, env):
    """Checks that ``init`` can be continued with these arguments; returns (key,
    num_learners, learner_ids, params, blocks done)."""
    if not isinstance(init, Result):
        raise TypeError(f"init must be a fqjax.Result (fqjax.load_result), got "
                        f"{type(init).__name__}")
    if config.replace(blocks=1, best="payoff") != init.config.replace(blocks=1, best="payoff"):
        raise ValueError("init: the config differs from the run's (only blocks and best may "
                         f"change): {config} vs {init.config}")
    if envcall.spec(env) != envcall.spec(envcall.resolve(init.env)):
        raise ValueError(f"init: the env differs from the run's: {envcall.spec(env)} vs "
                         f"{envcall.spec(envcall.resolve(init.env))}")
    root = np.asarray(init.key)
    if key is not None and not np.array_equal(np.asarray(as_key(key)), root):
        raise ValueError(f"init: key {key!r} differs from the run's root key {root.tolist()} "
                         "(pass key=None to continue with it)")
    n = init.num_learners
    if num_learners not in (None, n):
        raise ValueError(f"init: the run has {n} learners, num_learners = {num_learners}")
    ids = np.asarray(init.learner_ids)
    if learner_ids is not None and not np.array_equal(np.asarray(learner_ids), ids):
        raise ValueError("init: learner_ids differ from the run's")
    if init.payoff.shape[1] != init.config.num_trials:
        raise ValueError(f"init: the run holds {init.payoff.shape[1]} trials, its config "
                         f"{init.config.num_trials}")
    return root, n, ids, init.params if params is None else params, init.config.blocks


def _evaluate(root, ids, winners, params_b, config: Config, env, devices, chunk_size,
              retest=False, runs=None, first_run=0):
    """Greedy (payoff, success) ``[N, F, runs]`` of ``winners`` i32[N, F, rules], in
    chunks of ``chunk_size`` learners, each padded and split across the devices."""
    devices = tuple(devices)
    runs = env.num_test_starts if runs is None else runs
    program = _test_program(config.replace(blocks=1, best="payoff"), env, devices, retest,
                            runs, first_run)
    mesh = _mesh(devices)
    bounds, per = _chunks(len(ids), chunk_size)
    pays, sucs = [], []
    for lo, hi in bounds:
        pad = _padding(hi - lo, devices, per)
        run_ids = _pad_ids(ids[lo:hi], pad, int(ids.max()) + 1)
        k = _shard_first(keys.learner_keys(root, jnp.asarray(run_ids)), mesh)
        w = _shard_first(_pad_rows(np.asarray(winners[lo:hi], np.int32), pad), mesh)
        p = _shard_first(_pad_rows(jax.tree.map(lambda x: x[lo:hi], params_b), pad), mesh)
        pay, suc = jax.device_get(program(k, w, p))
        pays.append(pay[:hi - lo])
        sucs.append(suc[:hi - lo])
    return np.concatenate(pays), np.concatenate(sucs)


def warm_evaluate(result_like, *, devices=None, chunk_size=None, runs=None):
    """Traces and compiles the greedy-test program of ``fqjax.evaluate`` for these
    learners in a background thread, so that the test after training finds it ready
    (the command line starts it before training: the compile overlaps the run).
    ``result_like``: (config, env, num_learners, params broadcast to [N]). Returns the
    thread."""
    import threading
    config, env, n, params_b = result_like
    devices = tuple(jax.local_devices() if devices is None else devices)
    chunk_size = chunk_size or CHUNK_PER_DEVICE * len(devices)
    runs = env.num_test_starts if runs is None else runs

    def work():
        from jax.sharding import NamedSharding, PartitionSpec
        program = _test_program(config.replace(blocks=1, best="payoff"), env, devices, False,
                                runs, 0)
        sharding = NamedSharding(_mesh(devices), PartitionSpec("learners"))
        _, per = _chunks(n, chunk_size)
        m = _padding(per, devices, per) + per
        spec = lambda shape, dtype: jax.ShapeDtypeStruct(shape, dtype, sharding=sharding)  # noqa
        args = (spec((m, 2), jnp.uint32), spec((m, 1, config.num_rules), jnp.int32),
                jax.tree.map(lambda x: spec((m,) + np.shape(x)[1:], np.asarray(x).dtype),
                             jax.device_get(params_b)))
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
    env = envcall.resolve(result.env if env is None else env)
    fcs = result.best_fcs if fcs is None else np.asarray(fcs)
    if fcs.shape != result.best_fcs.shape:
        raise ValueError(f"fcs must have shape {result.best_fcs.shape}, got {fcs.shape}")
    runs = _check_count("runs", runs)
    if not isinstance(first_run, (int, np.integer)) or isinstance(first_run, bool) \
            or not 0 <= first_run < 2 ** 30:
        raise ValueError(f"first_run must be an int in [0, 2**30), got {first_run!r}")
    devices = list(jax.local_devices() if devices is None else devices)
    chunk_size = _check_count("chunk_size", chunk_size) or CHUNK_PER_DEVICE * len(devices)
    params = result.params
    if env is not result.env and params.env is not None and \
            jax.tree.structure(params.env) != jax.tree.structure(env.params):
        raise ValueError("evaluate: the env differs in kind from the one the result was "
                         "trained on; its params do not fit")
    pay, suc = _evaluate(jnp.asarray(result.key), np.asarray(result.learner_ids),
                         np.asarray(fcs)[:, None], params, result.config, env, devices,
                         chunk_size, runs=runs, first_run=int(first_run))
    return pay[:, 0], suc[:, 0]


#: The first name of :func:`evaluate`, kept working. (pytest collects any ``test_*``
#: function in a test module's namespace; ``__test__ = False`` keeps it out.)
test_fcs = evaluate
evaluate.__test__ = False
