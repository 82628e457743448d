"""``fqjax.train``: the paper's protocol for N learners of any environment.

``train`` runs ``config.blocks`` blocks of ``config.trials_per_block`` trials for
``num_learners`` independent learners. One compiled program plays one block for a
chunk of learners (trials and steps inside it, :mod:`fqjax.population.programs`); a
host loop calls it once per block and chunk, which is where progress is reported.
Learner i's randomness is ``fold_in(key, learner_ids[i])`` (:mod:`fqjax.keys`), so its
results depend only on its own id and params: not on N, the chunks or the devices.
"""
from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from fqjax import keys
from fqjax.config import Config, Params
from fqjax.defaults import default_params, derived_config
from fqjax.env.protocol import check_fits
from fqjax.env.registry import resolve, spec
from fqjax.learner.protocol import best_trial
from fqjax.learner.state import LearnerState
from fqjax.population import devices as device_setup
from fqjax.population.chunks import prepare
from fqjax.population.evaluate import pick_by_retest
from fqjax.population.layout import CHUNK_PER_DEVICE, chunks
from fqjax.population.params import broadcast_params, check_count, check_learner_ids
from fqjax.population.programs import BlockOutput
from fqjax.population.queue import LANES_PER_DEVICE, QueueRun
from fqjax.results import checkpoint as checkpoints
from fqjax.results.result import Result


def train(key, config: Config | None = None, params: Params | None = None,
          num_learners: int | None = None, env=None, *, learner_ids=None, devices=None,
          chunk_size: int | None = None, pad_to: int | None = None,
          callback: Callable[[int, BlockOutput], None] | None = None,
          init: Result | None = None, stepping: str = "lockstep",
          lanes: int | None = None, checkpoint=None,
          checkpoint_every: int | None = None) -> Result:
    """Runs the paper's protocol for ``num_learners`` learners; returns a :class:`Result`.

    Args:
      key: int seed or PRNG key, raw or typed (the root of every learner's key).
      config: static structure and protocol (default
        :func:`fqjax.defaults.derived_config` of ``env``, which is also
        ``fqjax.default_config(env)``: no pilot at the default selection; for
        chase-ball that is ``Config()``).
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
      stepping: ``"lockstep"`` (default): a chunk's learners run each trial together,
        a trial's loop ending with its slowest learner. ``"lanes"``: learners never
        wait (:mod:`fqjax.population.lanes`): each device steps ``lanes`` learners
        (default 128, rounded up to 16), each through its own trials, and a lane whose
        learner is done takes the next one of the queue; ``chunk_size`` and ``pad_to``
        do not apply. The same trials on the same random streams, bit for bit: every
        trial's payoff, success and steps, the best FCS and the final state equal
        lockstep's, whatever ``lanes``, N or the devices. Faster where trials end at
        different times (CartPole-v1: 4-5x), slower where they end together
        (docs/speed.md). Callbacks come once every
        learner has finished the block.
      checkpoint: a folder (or a :class:`fqjax.Checkpoint`) to save the run in as it
        goes (:mod:`fqjax.results.checkpoint`): after a block once a minute has
        passed since the last save (or every ``checkpoint_every`` blocks), after the
        last block, and on Ctrl-C (the first one lets the current block finish, saves
        and raises :class:`fqjax.Interrupted`; a second stops at once). If the folder holds a checkpoint of this run (the same key, config,
        params, learners, env and stepping), training resumes from it, bit for bit as
        if never stopped; another run's is refused. Callbacks come for the blocks
        run in this call (each before its checkpoint, so a kill between the two
        repeats a block's callback on resume, never skips it). The checkpoint of a
        finished run stays: calling again returns the same Result after the best-FCS
        pick.
      checkpoint_every: blocks between checkpoints (default None: once a minute; 0:
        only after the last block and on Ctrl-C).
    """
    if stepping not in ("lockstep", "lanes"):
        raise ValueError(f"stepping must be 'lockstep' or 'lanes', got {stepping!r}")
    lanes = check_count("lanes", lanes)
    if lanes is not None and stepping != "lanes":
        raise ValueError(f"lanes={lanes} applies to stepping='lanes' only, got stepping="
                         f"{stepping!r}")
    ckpt = checkpoints.as_checkpoint(checkpoint, checkpoint_every)
    root, config, params, n, ids, env, done = _arguments(key, config, params, num_learners,
                                                         env, learner_ids, init)
    params_b = broadcast_params(params, n, env)
    devices = list(jax.local_devices() if devices is None else devices)
    chunk_size = check_count("chunk_size", chunk_size) or CHUNK_PER_DEVICE * len(devices)
    pad_to = check_count("pad_to", pad_to)
    device_setup.warn_if_one_device(devices)
    params_host = jax.device_get(params_b)
    outs = [] if init is None else [   # the history so far (its last block's FCSs are not kept)
        BlockOutput(np.asarray(init.payoff), np.asarray(init.success), np.asarray(init.steps),
                    None)]
    state0 = None if init is None else jax.tree.map(np.asarray, init.state)
    resumed = None
    if ckpt is not None:
        layout = None if stepping == "lockstep" else {
            "devices": len(devices), "lanes": LANES_PER_DEVICE if lanes is None else lanes}
        resumed = ckpt.resume(checkpoints.fingerprint(
            root, config, params_host, ids, env, stepping, layout,
            first_trial=done * config.trials_per_block))
        if resumed is not None and stepping == "lockstep":
            done, outs, state0 = _resumed_lockstep(ckpt, resumed, config, n)
    with checkpoints.deferred_interrupt(ckpt is not None) as stop:
        if stepping == "lanes":
            out, state = _run_queue(root, config, params_host, ids, env, devices, state0, done,
                                    lanes, callback, ckpt, stop, resumed)
            outs.append(out)
            tpb = config.trials_per_block
            last = BlockOutput(out.payoff[:, -tpb:], out.success[:, -tpb:],
                               out.steps[:, -tpb:], out.winners)
        else:
            outs, state = _run_chunks(root, config, params_host, ids, env, devices, state0,
                                      done, chunk_size, pad_to, outs, callback, ckpt, stop)
            last = outs[-1]
    best_fcs, best_payoff, retest_steps = _best_of_last_block(
        last, root, ids, params_host, config, env, devices, chunk_size)
    cat = lambda name: np.concatenate([getattr(o, name) for o in outs], axis=1)  # noqa: E731
    return Result(payoff=cat("payoff"), success=cat("success"), steps=cat("steps"),
                  best_fcs=best_fcs, best_payoff=best_payoff, retest_steps=retest_steps,
                  state=state, config=config,
                  params=params_host, key=np.asarray(root), learner_ids=ids, env=env)


def _run_chunks(root, config, params_host, ids, env, devices, state0, done, chunk_size,
                pad_to, outs, callback, ckpt=None, stop=lambda: False):
    """Lockstep: chunks of at most ``chunk_size`` learners (all the same shape, so one
    compiled program), each chunk's state on the devices; returns (outs with every
    block from block ``done`` on, final state learner-first)."""
    bounds, per_chunk = chunks(len(ids), chunk_size)
    parts = [prepare(root, config, jax.tree.map(lambda x: x[lo:hi], params_host),
                     ids[lo:hi], env, devices, pad_to=max(per_chunk, pad_to or 0),
                     pad_from=int(ids.max()) + 1,
                     state0=None if state0 is None else jax.tree.map(
                         lambda x: x[lo:hi], state0))
             for lo, hi in bounds]
    parts, outs = _run_blocks(parts, bounds, config, done, outs, callback, ckpt, stop)
    return outs, _host_state(parts, bounds)


def _host_state(parts, bounds):
    """The chunks' state on the host, learner-first, padding dropped."""
    return jax.tree.map(
        lambda *xs: np.concatenate([np.moveaxis(x, -1, 0)[:hi - lo]
                                    for x, (lo, hi) in zip(xs, bounds)]),
        *[jax.device_get(part.state) for part in parts])


def _resumed_lockstep(ckpt, resumed, config: Config, n: int):
    """(blocks done, the history as train's ``outs``, the learners' state) of a lockstep
    checkpoint, every array's shape checked."""
    done, data = resumed
    tpb, trials, m, k = config.trials_per_block, done * config.trials_per_block, \
        config.num_rules, config.num_actions
    want = {"payoff": (n, trials), "success": (n, trials), "steps": (n, trials),
            "state.q": (n, m, k), "state.dq": (n, m, k), "state.fitness": (n, m, k),
            "state.winners": (n, m), "state.fired": (n, m)}
    if done == config.blocks:
        want["winners"] = (n, tpb, m)
    for name, shape in want.items():
        if name not in data or data[name].shape != shape:
            raise checkpoints.CheckpointError(
                f"checkpoint {ckpt.path}: {name} is "
                f"{'missing' if name not in data else list(data[name].shape)}, expected "
                f"{list(shape)} for {done} blocks done; remove it to start over")
    state = LearnerState(**{s: data[f"state.{s}"] for s in ("q", "dq", "fitness", "winners",
                                                            "fired")})
    hist = [data["payoff"], data["success"], data["steps"]]
    if done < config.blocks:
        return done, [BlockOutput(*hist, None)], state
    head = BlockOutput(*(h[:, :-tpb] for h in hist), None)     # the last block apart,
    last = BlockOutput(*(h[:, -tpb:] for h in hist),                    # with its FCSs
                       data["winners"].astype(np.int32))
    return done, [head, last], state


def _save_lockstep(ckpt, parts, bounds, outs, blocks_done: int, last_block: bool):
    """A lockstep checkpoint after ``blocks_done`` blocks (``outs``: every block's output)."""
    def gather():
        state = _host_state(parts, bounds)
        arrays = {name: np.concatenate([getattr(o, name) for o in outs], axis=1)
                  for name in ("payoff", "success", "steps")}
        arrays.update({f"state.{f}": np.asarray(getattr(state, f))
                       for f in ("q", "dq", "fitness", "winners", "fired")})
        if last_block:               # the last block's FCSs (for the best-FCS pick), as the
            arrays["winners"] = outs[-1].winners.astype(np.uint8)  # state keeps them (K<=255)
        return arrays
    ckpt.save(blocks_done, gather)


def _run_queue(root, config, params_host, ids, env, devices, state0, done, lanes, callback,
               ckpt=None, stop=lambda: False, resumed=None):
    """Learners that never wait (:mod:`fqjax.population.queue`): every trial from block
    ``done`` on; returns (their BlockOutput with the last block's FCSs, final state)."""
    run = QueueRun(root, config, params_host, ids, env, devices, state0=state0,
                   first_trial=done * config.trials_per_block, lanes_per_device=lanes)
    return run.results(run.run(callback, checkpoint=ckpt, stop=stop, resume=resumed))


def _arguments(key, config, params, num_learners, env, learner_ids, init):
    """train's arguments checked and completed: (root key, config of the whole
    protocol, params, N, learner ids, env, blocks already done)."""
    if init is not None:
        env = init.env if env is None else env
        config = init.config if config is None else config   # blocks: how many more
    env = resolve(env)
    if config is None:
        config = derived_config(env)
    if not isinstance(config, Config):
        raise TypeError(f"config must be fqjax.Config, got {type(config).__name__}")
    done = 0
    if init is not None:
        key, num_learners, learner_ids, params, done = _continuation(
            init, key, config, num_learners, learner_ids, params, env)
        config = config.replace(blocks=done + config.blocks)
    num_learners = check_count("num_learners", 1 if num_learners is None else num_learners,
                               allow_none=False)
    if params is None:
        params = default_params(config, env)
    root = keys.root_key(key)
    check_fits(env, config)
    return root, config, params, num_learners, check_learner_ids(learner_ids, num_learners), \
        env, done


def _run_blocks(parts, bounds, config: Config, done: int, outs, callback, ckpt=None,
                stop=lambda: False):
    """Blocks ``done .. config.blocks - 1`` of every chunk; returns the chunks (their
    final state) and the blocks' outputs (NumPy, learners first; the FCSs of the last
    block only). With ``ckpt``: a checkpoint when one is due, or once ``stop()`` (Ctrl-C),
    then :class:`~fqjax.results.checkpoint.Interrupted`."""
    block_program = parts[0].programs[1]
    for b in range(done, config.blocks):
        ran = []
        for i, part in enumerate(parts):
            state, out = block_program(part.keys, part.state, jnp.int32(b), part.params)
            parts[i] = part._replace(state=state)
            ran.append(out)
        host = [jax.device_get(tuple(o)) for o in ran]
        out = BlockOutput(*(np.concatenate([h[i][:hi - lo] for (lo, hi), h in zip(bounds, host)])
                            for i in range(4)))
        if b < config.blocks - 1:
            out = out._replace(winners=None)  # only the last block's FCSs are kept
        outs.append(out)
        if callback is not None:     # before the checkpoint: a kill between the two
            callback(b, out)         # repeats this block's callback, never skips it
        if ckpt is not None and (ckpt.due(b + 1, config.blocks) or stop()):
            _save_lockstep(ckpt, parts, bounds, outs, b + 1, b == config.blocks - 1)
        if stop():                   # Ctrl-C (only with a checkpoint): saved, then stop
            raise ckpt.interrupted(b + 1, config.blocks)
    return parts, outs


def _best_of_last_block(last: BlockOutput, root, ids, params_host, config: Config, env,
                        devices, chunk_size):
    """Each learner's best FCS of the last block, its score and the re-test's env steps:
    the trial payoff (no re-test: steps None), or (``best="retest"``) the mean payoff of
    a greedy re-test on its own runs."""
    if config.best == "retest":
        return pick_by_retest(root, ids, last.winners, params_host, config, env, devices,
                              chunk_size, lengths=last.steps)
    best_j = best_trial(last.payoff)
    rows = np.arange(len(ids))
    return last.winners[rows, best_j], last.payoff[rows, best_j], None


def _continuation(init: Result, key, config: Config, num_learners, learner_ids, params, env):
    """Checks that ``init`` can be continued with these arguments; returns (key,
    num_learners, learner_ids, params, blocks done)."""
    if not isinstance(init, Result):
        raise TypeError(f"init must be a fqjax.Result (fqjax.load_result), got "
                        f"{type(init).__name__}")
    if config.structure() != init.config.structure():
        raise ValueError("init: the config differs from the run's (only blocks and best may "
                         f"change): {config} vs {init.config}")
    if spec(env) != spec(resolve(init.env)):
        raise ValueError(f"init: the env differs from the run's: {spec(env)} vs "
                         f"{spec(resolve(init.env))}")
    root = np.asarray(init.key)
    if key is not None and not np.array_equal(np.asarray(keys.root_key(key)), root):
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
