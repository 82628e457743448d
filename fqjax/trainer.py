"""The population trainer: the paper's protocol for N learners in one program.

``train`` runs ``config.blocks`` blocks of ``config.trials_per_block`` trials
(SPEC §4) for ``num_learners`` independent learners. One compiled program plays
one block for the whole batch (trials and steps ``lax.scan``-ed); a host loop
calls it once per block, which is where progress is reported. Learner i's
randomness is ``fold_in(key, learner_ids[i])``, so its results depend only on its
own id and params: not on N or its batch position.

Layout: the public API has the learner axis first. Inside the compiled program
the learner state lives with the learner axis *last* (``q: f32[rules, actions,
N]``): the per-learner functions of ``learner.trial`` run directly on those
arrays (their semantic axes lead, batch axes trail), so every elementwise op and
every reduction over rules runs along contiguous learners. The random numbers
are drawn learner-last too (:mod:`fqjax.rng`, keys ``u32[2, N]``), and each
device runs its share of the learners as its own program (``shard_map``).
"""
from __future__ import annotations

import dataclasses
import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from envs.chase_ball import ChaseBall, EnvParams
from fqjax import ga, rng
from fqjax.config import Config, Params, default_params, validate_params
from fqjax.greedy import play
from fqjax.learner import (
    TAG_TEST,
    TAG_TRIAL,
    LearnerState,
    draw_trial,
    fired_dtype,
    init,
    step_uniforms,
    trial,
    trial_keys,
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
    best_payoff: np.ndarray  # f32[N] its payoff (config.best="retest": mean test payoff)
    state: LearnerState      # final learner state, leaves with a leading N axis
    config: Config
    params: Params           # the params as used (every leaf broadcast to [N])
    key: np.ndarray          # the root key
    learner_ids: np.ndarray  # i32[N]

    @property
    def num_learners(self) -> int:
        return self.payoff.shape[0]

    def block_mean(self, name: str = "payoff") -> np.ndarray:
        """f32[N, blocks]: per-learner mean of ``payoff``/``success``/``steps`` per block."""
        x = np.asarray(getattr(self, name), np.float64)
        return x.reshape(x.shape[0], self.config.blocks, self.config.trials_per_block).mean(-1)

    def rule_table(self, i: int, sort: str | None = None):
        """Learner ``i``'s best FCS as linguistic rules (see ``fqjax.rules``)."""
        from fqjax import deploy, rules
        return rules.rule_table(deploy.from_dict(rules.fcs_dict(self, i)), sort)

    def learner_key(self, i: int):
        return jax.random.fold_in(jnp.asarray(self.key), int(self.learner_ids[i]))


def as_key(key):
    """A PRNG key from an int seed or a key array (raw uint32[2] or typed)."""
    if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
        return jax.random.PRNGKey(int(key))
    key = jnp.asarray(key)
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jax.random.key_data(key)
    if key.shape != (2,) or key.dtype != jnp.uint32:
        raise ValueError(f"key must be an int seed or a PRNG key, got {key!r}")
    return key


def broadcast_params(params: Params, num_learners: int) -> Params:
    """Checks ``params`` and gives every leaf a leading learner axis of ``num_learners``."""
    validate_params(params, num_learners)

    def leaf(x):
        x = np.asarray(x)
        dtype = np.bool_ if x.dtype == np.bool_ else np.float32
        return jnp.asarray(np.broadcast_to(x.astype(dtype), (num_learners,)))

    return jax.tree.map(leaf, params)


def _check_env(env, params: Params, config: Config):
    if env.action_size != config.num_actions:
        raise ValueError(f"env.action_size = {env.action_size}, but the FCS has "
                         f"{config.num_actions} actions")
    if isinstance(env, ChaseBall) and env.start != "paper":
        raise ValueError("the trainer chooses start poses itself (Config.start); "
                         f"pass an env with start='paper', got start={env.start!r}")
    own = getattr(env, "params", None)
    if isinstance(own, EnvParams) and own != EnvParams() and params.env == EnvParams():
        raise ValueError("env.params differ from the defaults but params.env does not: "
                         "the trainer reads environment numbers from params.env "
                         "(fqjax.default_params(config, env) copies env.params)")


def start_pose(u_pose, t, params: Params, config: Config, env):
    """The start pose of trial t: the test poses alternating, or a random pose."""
    if config.start == "random":
        return env.random_pose(u_pose, params.env)
    poses = jnp.asarray(env.test_poses, jnp.float32)
    pose = poses[0] + (poses[1] - poses[0]) * (t % 2).astype(jnp.float32)
    return jnp.broadcast_to(pose.reshape((3,) + (1,) * (u_pose.ndim - 1)),
                            (3,) + u_pose.shape[1:])


def to_last(tree):
    """Moves every leaf's leading (learner) axis to the end."""
    return jax.tree.map(lambda x: jnp.moveaxis(x, 0, -1), tree)


def _programs(config: Config, env, devices=None):
    """The jitted (init, block, test) programs for one (config, env, devices).

    ``init`` and ``block`` take and return the learner state learner-last. The
    number of blocks and the best-FCS rule do not change the programs, so runs
    that differ only in those share them. ``block`` runs as one program per
    device (``shard_map`` over the learner axis): each device steps its own
    learners with no communication, and skips the rest of a trial once all of
    them have finished it.
    """
    devices = tuple(jax.local_devices() if devices is None else devices)
    fired = jnp.dtype(fired_dtype(config.num_trials * env.max_steps)).name
    return _compiled_programs(config.replace(blocks=1, best="payoff"), env, devices, fired)


@functools.lru_cache(maxsize=64)
def _compiled_programs(config: Config, env, devices: tuple, fired: str):

    def init_all(keys, params):
        return to_last(jax.vmap(lambda k, p: init(k, p, config, fired))(keys, params))

    def block_all(keys, state, block, params):
        params_last = to_last(params)

        # Learner-last keys u32[2, N]: the numbers come out learner-last.
        keys_last = keys.T
        js = jnp.arange(config.trials_per_block)
        # The GA's uniforms of the block's trials, drawn before the trial loop so
        # they enter it as a buffer (drawn inside, XLA fuses the hash into the
        # roulette's reductions and recomputes it for every action).
        t_all = block * config.trials_per_block + js[:, None]
        k_all = rng.fold_in(rng.fold_in(keys_last, TAG_TRIAL)[:, None], t_all)  # u32[2, T, N]
        u_ga = jnp.moveaxis(ga.draw_uniforms(trial_keys(k_all)[0], config.num_rules), 2, 0)

        def one_trial(state, xs):
            j, u_ga_j = xs
            t = block * config.trials_per_block + j
            # Re-derived here rather than sliced from k_all: two hashes per learner,
            # and a sliced key made XLA leave the loops that use it scalar (+13%).
            tkeys = rng.fold_in(rng.fold_in(keys_last, TAG_TRIAL), t)
            rand = draw_trial(tkeys, config, env)._replace(u_ga=u_ga_j)
            k_ga = trial_keys(tkeys)[0]
            ga_u = lambda s: step_uniforms(k_ga, s, config)  # noqa: E731
            pose = start_pose(rand.u_pose, t, params_last, config, env)
            state, out = trial(rand, ga_u, state, pose, params_last, config, env)
            return state, (out.payoff, out.success, out.steps, out.winners)

        # The winners are stored as u8 but carried through the trial loop as i32
        # (a u8 carry made the block 20% slower on XLA:CPU).
        stored = state.winners.dtype
        state = state.replace(winners=state.winners.astype(jnp.int32))
        state, outs = jax.lax.scan(one_trial, state, (js, u_ga))
        state = state.replace(winners=state.winners.astype(stored))
        # outs: [trials, N] and [trials, rules, N] -> learner-first for the host.
        return state, BlockOutput(*(jnp.moveaxis(o, -1, 0) for o in outs))

    def test_all(keys, winners, params):
        """Greedy payoff f32[N, F, poses] of F FCSs per learner from each test pose."""
        poses = jnp.asarray(env.test_poses, jnp.float32)

        def one(lkey, fcs_set, p):
            tkey = jax.random.fold_in(lkey, TAG_TEST)
            per_pose = lambda w: jax.vmap(  # noqa: E731
                lambda i, pose: play(jax.random.fold_in(tkey, i), w, pose, p, config, env)
            )(jnp.arange(poses.shape[0]), poses)
            r = jax.vmap(per_pose)(fcs_set)
            return r.payoff, r.success

        return jax.vmap(one)(keys, winners, params)

    from jax.sharding import PartitionSpec as P
    first = P("learners")
    last = lambda ndim: P(*([None] * (ndim - 1)), "learners")  # noqa: E731
    state_spec = LearnerState(q=last(3), dq=last(3), fitness=last(3), winners=last(2),
                              fired=last(2))
    block = jax.shard_map(block_all, mesh=_mesh(devices),
                          in_specs=(first, state_spec, P(), first),
                          out_specs=(state_spec, BlockOutput(first, first, first, first)),
                          check_vma=False)
    return (jax.jit(init_all), jax.jit(block, donate_argnums=(1,)), jax.jit(test_all))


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


def prepare(root, config: Config, params_b: Params, ids, env, devices=None, pad_to=None,
            pad_from=None):
    """Keys, initial state (learner-last) and params, padded and placed on the devices.

    Learners are padded with extra ids to at least ``pad_to`` and to a whole
    number of 16-lane vectors per device. Returns (keys, state, params,
    (init, block, test) programs).
    """
    devices = list(jax.local_devices() if devices is None else devices)
    if not devices:
        raise ValueError("devices must name at least one device")
    mesh = _mesh(devices)
    # Pad to a whole number of 16-lane vectors per device: then every learner's
    # arithmetic runs in XLA's vectorised loops (a remainder loop may compute
    # transcendental functions with other code, a last-bit difference that would
    # make a learner's results depend on N).
    target = max(len(ids), pad_to or 0)
    pad = target - len(ids) + (-target % (len(devices) * LANES))
    # Padding learners take ids past every real one; their results are dropped.
    run_ids = np.concatenate([ids, (ids.max() if pad_from is None else pad_from - 1) + 1
                              + np.arange(pad, dtype=np.int32)])
    # On the host (NumPy): one eager jnp op per leaf and chunk cost more than the copy.
    run_params = jax.tree.map(lambda x: np.concatenate([x, np.repeat(x[-1:], pad, 0)]),
                              jax.device_get(params_b))
    programs = _programs(config, env, devices)
    keys = _shard_first(learner_keys(root, jnp.asarray(run_ids)), mesh)
    run_params = _shard_first(run_params, mesh)
    state = _shard_last(programs[0](keys, run_params), mesh)
    return keys, state, run_params, programs


def learner_keys(key, learner_ids):
    return jax.vmap(jax.random.fold_in, in_axes=(None, 0))(key, learner_ids)


def train(key, config: Config | None = None, params: Params | None = None,
          num_learners: int = 1, env=None, *, learner_ids=None, devices=None,
          chunk_size: int | None = None, pad_to: int | None = None,
          callback: Callable[[int, BlockOutput], None] | None = None) -> Result:
    """Runs the paper's protocol for ``num_learners`` learners; returns a :class:`Result`.

    Args:
      key: int seed or PRNG key (the root of every learner's key).
      config: static structure and protocol (default ``Config()``).
      params: numeric hyperparameters; each leaf a scalar (shared) or with shape
        ``(num_learners,)`` (default ``default_params(config)``).
      num_learners: N.
      env: the environment (default ``ChaseBall()``); its ``max_steps`` is the
        trial length. Environment numbers come from ``params.env``.
      learner_ids: i32[N] ids whose keys ``fold_in(key, id)`` the learners use
        (default ``arange(N)``); learner i's results depend only on its id and
        params. Equal ids give equal random numbers (paired comparisons across
        configurations in one batch, as sweeps do).
      devices: the devices to split the learners across (default: all local
        devices; on a CPU, ``XLA_FLAGS=--xla_force_host_platform_device_count=C``
        before JAX starts gives C CPU devices, one per core, which runs faster
        than one device). N is padded to a multiple of 16 x the device count
        with extra learners whose results are dropped. Results do not depend on
        the device count or on N.
      chunk_size: learners per chunk (default 512 per device); chunks run one
        after the other through the same compiled program. Results do not
        depend on it.
      pad_to: pad every chunk to at least this many learners, so that calls
        with different ``num_learners`` share one compiled program (the sweep
        runner's last, smaller chunk). Results do not depend on it.
      callback: called as ``callback(block, BlockOutput)`` (NumPy) after each block.
    """
    config = Config() if config is None else config
    if not isinstance(config, Config):
        raise TypeError(f"config must be fqjax.Config, got {type(config).__name__}")
    if not isinstance(num_learners, (int, np.integer)) or isinstance(num_learners, bool) \
            or num_learners < 1:
        raise ValueError(f"num_learners must be a positive int, got {num_learners!r}")
    num_learners = int(num_learners)
    params = default_params(config) if params is None else params
    env = ChaseBall() if env is None else env
    root = as_key(key)
    pb = broadcast_params(params, num_learners)
    _check_env(env, params, config)
    if learner_ids is None:
        ids = np.arange(num_learners, dtype=np.int32)
    else:
        ids = np.asarray(learner_ids)
        if ids.shape != (num_learners,) or not np.issubdtype(ids.dtype, np.integer):
            raise ValueError(f"learner_ids must be ints of shape ({num_learners},), "
                             f"got {ids.dtype} {ids.shape}")
        if ids.min() < 0 or ids.max() >= 2 ** 31 - 2 ** 20:
            raise ValueError("learner_ids must be non-negative and below 2**31 - 2**20")
        ids = ids.astype(np.int32)

    devices = list(jax.local_devices() if devices is None else devices)
    if chunk_size is None:
        chunk_size = CHUNK_PER_DEVICE * len(devices)
    if not isinstance(chunk_size, (int, np.integer)) or chunk_size < 1:
        raise ValueError(f"chunk_size must be a positive int, got {chunk_size!r}")
    if pad_to is not None and (not isinstance(pad_to, (int, np.integer)) or pad_to < 1):
        raise ValueError(f"pad_to must be a positive int, got {pad_to!r}")
    # Learners run in chunks of at most chunk_size (all chunks the same shape, so
    # one compiled program); each chunk's state stays on the devices.
    n_chunks = -(-num_learners // int(chunk_size))
    per_chunk = -(-num_learners // n_chunks)
    bounds = [(c * per_chunk, min(num_learners, (c + 1) * per_chunk)) for c in range(n_chunks)]
    pb_host = jax.device_get(pb)
    runs = []
    for lo, hi in bounds:
        sl = jax.tree.map(lambda x: x[lo:hi], pb_host)
        runs.append(list(prepare(root, config, sl, ids[lo:hi], env, devices,
                                 pad_to=max(per_chunk, pad_to or 0),
                                 pad_from=int(ids.max()) + 1)))
    block_all = runs[0][3][1]
    outs = []
    for b in range(config.blocks):
        parts = []
        for (lo, hi), run in zip(bounds, runs):
            keys, state, run_params, _ = run
            run[1], out = block_all(keys, state, jnp.int32(b), run_params)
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
    _, _, _, (_, _, test_all) = runs[0]
    last = outs[-1]
    if config.best == "retest":
        pay, _ = jax.device_get(test_all(learner_keys(root, jnp.asarray(ids)),
                                         jnp.asarray(last.winners), pb))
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
                  state=state, config=config, params=jax.device_get(pb),
                  key=np.asarray(root), learner_ids=ids)


def test_fcs(result: Result, fcs=None, env=None):
    """Greedy test of each learner's FCS (default: ``best_fcs``) from both test poses.

    Returns (payoff f32[N, 2], success bool[N, 2]) with key
    ``fold_in(fold_in(learner_key, TAG_TEST), pose_index)``; noise on.
    """
    env = ChaseBall() if env is None else env
    fcs = result.best_fcs if fcs is None else np.asarray(fcs)
    _, _, test_all = _programs(result.config, env)
    keys = learner_keys(jnp.asarray(result.key), jnp.asarray(result.learner_ids))
    pay, suc = jax.device_get(test_all(keys, jnp.asarray(fcs)[:, None], result.params))
    return pay[:, 0], suc[:, 0]
