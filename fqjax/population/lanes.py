"""Learners that never wait: per-learner trials on lanes refilled from a queue.

Each device holds ``L`` *lanes* and a *queue* of the learners it runs. A lane is one
learner somewhere in its protocol: in trial ``t``, at step ``carry.steps`` of it.
One *tick* steps every lane once (:func:`fqjax.learner.trial.step`); a lane whose
trial has ended (terminal, or at the time limit) keeps the trial's payoff, success,
steps (and in the last block its FCS) in its own history and begins its next trial
within a few ticks (:func:`~fqjax.learner.trial.end` then
:func:`~fqjax.learner.trial.begin`, with the trial's own random numbers, start and
exploration rate). A lane whose learner has finished its whole protocol writes its
history and final state out to the queue-sized record and takes the next learner of
the queue, whose first trial is then *pending* (once the queue is empty, finished
lanes write out an eighth of the lanes at a time, or when no lane has trials left).
So no learner
waits for another's trial, block or chunk; the device runs until its queue is empty
and its last lane done.

Two loops: the inner one ticks and touches only lane-sized arrays; the outer one
ends and begins trials, an eighth of the lanes at a time and on those lanes only
(:func:`_advance`), and flushes and refills, the only place that writes queue-sized
arrays (a queue-sized buffer in the inner loop made XLA copy it every tick). Neither
holds a scatter or a sort (entries are written with dynamic-update-slices), so that
where small loops are on (:mod:`fqjax.xla_options`) XLA:CPU compiles the whole
device loop into one kernel.

Every lane computes exactly what the lockstep trainer computes for its learner: the
same functions on the same random streams (keyed by learner, trial and step:
:mod:`fqjax.keys`), only at other ticks; ``tests/test_lanes.py`` compares the two.
The host runs the device loop in *segments* of at most ``ticks`` ticks, so it can
report progress and call block callbacks between them.
"""
from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import PartitionSpec as P

from fqjax import keys
from fqjax.config import Config
from fqjax.core import ga
from fqjax.learner import schedules
from fqjax.learner.randoms import draw_trial, step_uniforms
from fqjax.learner.state import LearnerState
from fqjax.learner.trial import Carry, Context, begin, end, step, trial_start
from fqjax.population.layout import mesh, to_last
from fqjax.xla_options import compiler_options


class History(NamedTuple):
    """A lane's record of its learner's trials (lane axis last)."""

    payoff: Any    # f32[trials, L]
    success: Any   # bool[trials, L]
    steps: Any     # i32[trials, L]
    winners: Any   # i32[trials_per_block, rules, L] the FCSs of the last block


class Lanes(NamedTuple):
    """The lanes of one device, every leaf with the lane axis last."""

    learner: LearnerState   # the lane's learner between trials (winners i32)
    ctx: Context            # what its current trial fixed at its start (:func:`_kept`)
    carry: Carry            # where its current trial is
    key: Any                # u32[2, L] the learner's key
    params: Any             # Params [L] the learner's params
    explore: Any            # f32[2, L] epsilon and p_mut of its current trial (schedule
                            # applied: :func:`_params_t`)
    k_ga: Any               # u32[2, L] the trial's GA key (ga_period="step")
    t: Any                  # i32[L] the current trial
    slot: Any               # i32[L] the learner's place in the queue (-1: idle)
    pending: Any            # bool[L] its trial t has not begun (ctx and carry are stale)
    history: History


class Record(NamedTuple):
    """What the device keeps of its queue's learners (learner axis last, Q)."""

    payoff: Any        # f32[trials, Q] each trial's payoff (trials run in this call)
    success: Any       # bool[trials, Q]
    steps: Any         # i32[trials, Q]
    winners: Any       # i32[trials_per_block, rules, Q] the FCSs of the last block
    state: LearnerState  # the final state (winners i32)
    done: Any          # bool[Q] the learner has finished
    ticks: Any         # i32[1] the ticks the device has run (each steps every lane once)


def _where(mask, new, old):
    """Per lane: ``new`` where ``mask`` (bool[L]) holds, else ``old`` (pytrees)."""
    return jax.tree.map(lambda a, b: jnp.where(mask, a, b), new, old)


def _take(tree, index):
    """The queue entries ``index`` (i32[L]) of every leaf (learner axis last)."""
    return jax.tree.map(lambda x: jnp.take(x, index, axis=-1, mode="clip"), tree)


def _buffered(pred, fn):
    """``fn()`` computed into buffers: inside a ``cond`` on ``pred`` (zeros if false),
    which XLA does not fuse through."""
    def zeros():
        return jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), jax.eval_shape(fn))
    return jax.lax.cond(pred, fn, zeros)


def _explore(params):
    """f32[2, L]: the exploration rates of ``params`` (epsilon, p_mut: what the
    schedule changes from trial to trial)."""
    return jnp.stack([params.epsilon, params.p_mut])


def _params_t(params, explore):
    """The learner's ``params`` with its current trial's exploration rates."""
    return params.replace(epsilon=explore[0], p_mut=explore[1])


def _busy(lanes: Lanes, config: Config):
    """bool[L]: the lane holds a learner that has trials left."""
    return (lanes.slot >= 0) & (lanes.t < config.num_trials)


def _waiting(lanes: Lanes, config: Config):
    """bool[L]: the lane holds a learner that has finished its protocol."""
    return (lanes.slot >= 0) & (lanes.t >= config.num_trials)


def _over(lanes: Lanes, env):
    """bool[L]: the lane's current trial has ended (terminal or at the time limit)."""
    return lanes.carry.done | (lanes.carry.steps >= env.max_steps)


def _begin(lanes: Lanes, some, config: Config, env):
    """Every lane of ``lanes`` begins its trial ``lanes.t``: its random numbers from
    the trial key, its start, the exploration rates of trial t, the GA's winners, the
    reset; returns (ctx, carry, explore, k_ga). ``some``: a traced bool, true (the
    predicate of the ``cond`` below: a constant one XLA would fold away)."""
    def hashes(key, t):
        """One lane's trial key and GA uniforms, without a lane axis, so that XLA
        vectorises the hashes over the rules, not over a few lanes (on 2 lanes the
        [3, rules, 2] draw ran almost scalar). Integer hashes and exact conversions:
        the same bits in any layout. (The rest stays lane-last, laid out as in the
        lockstep trainer: vmapped, a random start's arithmetic fused otherwise and
        moved q's last bit.)"""
        tkey = keys.trial_key(key, t)
        return tkey, ga.draw_uniforms(keys.trial_keys(tkey)[0], config.num_rules)

    def draw():
        tkey, u_ga = jax.vmap(hashes, in_axes=-1, out_axes=-1)(lanes.key, lanes.t)
        rand = draw_trial(tkey, config, env)._replace(u_ga=u_ga)
        return rand, keys.trial_keys(tkey)[0], _explore(
            schedules.at_trial(lanes.params, lanes.t, config))
    # The trial's keys and random numbers as buffers (a ``cond`` bounds XLA's fusion;
    # XLA:CPU drops optimization barriers): else XLA fuses the hashes into each of
    # their consumers (the winners' one-hot, each table's column) and recomputes them
    # per action and table (2.7 ms instead of 15 us for 64 chase-ball lanes).
    # The exploration schedule's cos likewise: fused into the winners' one-hot it made
    # that loop scalar (a libm call).
    rand, k_ga, explore = _buffered(some, draw)
    start = trial_start(rand, lanes.t, lanes.params, config, env)
    ctx, carry = begin(rand, lanes.learner, start, _params_t(lanes.params, explore), config, env)
    return _kept(ctx), carry, explore, k_ga


def _kept(ctx: Context) -> Context:
    """What a lane keeps of its trial's context: its steps and its end read only the
    step-noise key of the trial's random numbers (the GA uniforms, the reset's and
    the start's keys were spent at its start), so the lanes neither write nor hold
    the rest."""
    return ctx._replace(rand=ctx.rand._replace(u_ga=None, reset_noise=None, k_reset=None,
                                               k_start=None))


def _first(mask, width: int):
    """i32[width]: the first ``width`` lanes where ``mask`` (bool[L]) holds, in lane
    order; ``L`` (out of range) where fewer hold. (Reductions only: a sort or a
    scatter in the segment keeps XLA:CPU from compiling its loop into one kernel.)"""
    n = mask.shape[0]
    rank = jnp.cumsum(mask.astype(jnp.int32)) - 1
    hit = mask[None, :] & (rank[None, :] == jnp.arange(width, dtype=jnp.int32)[:, None])
    return jnp.where(jnp.any(hit, axis=1), jnp.argmax(hit, axis=1).astype(jnp.int32), n)


def _core(lanes: Lanes) -> Lanes:
    """The lanes without their history (what a trial's end and start read)."""
    return lanes._replace(history=None)


def _column(x, i):
    """``x[..., i:i + 1]`` for a traced ``i`` (clamped into range)."""
    return jax.lax.dynamic_slice_in_dim(x, i, 1, axis=x.ndim - 1)


def _set_columns(tree, index, sub, ok):
    """``tree``'s last-axis entries ``index[w]`` set to ``sub``'s entries ``w`` (every
    leaf, lane or learner axis last) where ``ok[w]``; the others unchanged.

    One dynamic-update-slice per entry and leaf, not a scatter: a scatter in the
    segment keeps XLA:CPU from compiling its loop into one kernel, and the loop's
    thunks then cost more than the work (on 16 CartPole lanes, about 100 us each
    time trials end and begin, against about 10 us a tick)."""
    def body(w, tree):
        def one(x, y):
            old = _column(x, index[w])
            new = jnp.where(ok[w], _column(y, w), old)
            return jax.lax.dynamic_update_slice_in_dim(x, new, index[w], axis=x.ndim - 1)
        return jax.tree.map(one, tree, sub)
    return jax.lax.fori_loop(0, index.shape[0], body, tree)


def _set_cells(x, rows, index, values, ok):
    """``x[rows[w], ..., index[w]] = values[..., w]`` where ``ok[w]`` (``x``: [rows, ...,
    L]; one dynamic-update-slice per entry)."""
    def body(w, x):
        at = (rows[w],) + (0,) * (x.ndim - 2) + (index[w],)
        size = (1,) + x.shape[1:-1] + (1,)
        old = jax.lax.dynamic_slice(x, at, size)
        new = jnp.where(ok[w], values[..., w].reshape(size).astype(x.dtype), old)
        return jax.lax.dynamic_update_slice(x, new, at)
    return jax.lax.fori_loop(0, index.shape[0], body, x)


def _advance(lanes: Lanes, todo, first: int, width: int, config: Config, env) -> Lanes:
    """Up to ``width`` lanes of ``todo`` (the first of them) move on: a lane whose trial
    ended has its tables written back and the trial kept in its history; then each
    lane with a trial left (the next one, or a fresh learner's first: ``pending``)
    begins it. The work is done on those lanes only, gathered into a ``width``-lane
    batch: a trial's start draws 3 x rules uniforms per lane and runs the GA over
    every rule, and on every lane it cost as much as several ticks. The other lanes
    of ``todo`` move on at a later call."""
    h, n = lanes.history, lanes.t.shape[0]
    index = _first(todo, width)
    ok = index < n
    sub = _take(_core(lanes), index)
    ended = ok & ~sub.pending
    state, out = end(sub.ctx, sub.carry, sub.learner, _params_t(sub.params, sub.explore),
                     config, env)
    t = sub.t + ended.astype(jnp.int32)
    learner = _where(ended, state, sub.learner)
    ctx, carry, explore, k_ga = _begin(sub._replace(learner=learner, t=t), jnp.any(ok), config,
                                       env)
    row = sub.t - first
    last = sub.t - (config.num_trials - config.trials_per_block)
    h = History(payoff=_set_cells(h.payoff, row, index, out.payoff, ended),
                success=_set_cells(h.success, row, index, jnp.asarray(out.success, bool), ended),
                steps=_set_cells(h.steps, row, index, out.steps, ended),
                winners=_set_cells(h.winners, last, index, out.winners, ended & (last >= 0)))
    begins = ok & (t < config.num_trials)
    learner, t, pending = _set_columns((lanes.learner, lanes.t, lanes.pending), index,
                                       (learner, t, jnp.zeros_like(ok)), ok)
    ctx, carry, explore, k_ga = _set_columns((lanes.ctx, lanes.carry, lanes.explore, lanes.k_ga),
                                             index, (ctx, carry, explore, k_ga), begins)
    return lanes._replace(learner=learner, t=t, pending=pending, ctx=ctx, carry=carry,
                          explore=explore, k_ga=k_ga, history=h)


def _tick(lanes: Lanes, config: Config, env) -> Lanes:
    """Every lane in a trial steps once (a lane whose trial has ended waits: its
    tables frozen by the step, its env state and done flag here)."""
    live = _busy(lanes, config) & ~_over(lanes, env) & ~lanes.pending
    carry = lanes.carry._replace(done=lanes.carry.done | ~live)
    carry = step(lanes.ctx, carry.steps, carry, lambda s: step_uniforms(lanes.k_ga, s, config),
                 _params_t(lanes.params, lanes.explore), config, env)
    return lanes._replace(carry=carry._replace(
        done=jnp.where(live, carry.done, lanes.carry.done),
        env_state=_where(live, carry.env_state, lanes.carry.env_state)))


def _ended(lanes: Lanes, config: Config, env):
    """The lanes whose trial has ended (terminal or at the time limit)."""
    return _busy(lanes, config) & _over(lanes, env) & ~lanes.pending


def _flush(lanes: Lanes, record: Record, queue, next_slot, width: int, config: Config):
    """Up to ``width`` lanes whose learner has finished (the first of them) write its
    history and final state to the record and take the next learners of the queue,
    their first trial pending (or fall idle); so do idle lanes while the queue lasts."""
    q, n = record.done.shape[0], lanes.t.shape[0]
    lane = _first(_waiting(lanes, config), width)
    ok = lane < n
    finished = jnp.any(lane[:, None] == jnp.arange(n, dtype=jnp.int32)[None, :], axis=0)
    slot = jnp.take(lanes.slot, lane, mode="clip")
    h = lanes.history
    payoff, success, steps, winners, state, done = _set_columns(
        (record.payoff, record.success, record.steps, record.winners, record.state, record.done),
        slot, _take((h.payoff, h.success, h.steps, h.winners, lanes.learner,
                     jnp.ones_like(finished)), lane), ok)
    record = record._replace(payoff=payoff, success=success, steps=steps, winners=winners,
                             state=state, done=done)
    free = finished | ((lanes.slot < 0) & (next_slot < q))
    new_slot = next_slot + jnp.cumsum(free.astype(jnp.int32)) - 1
    takes = free & (new_slot < q)
    next_slot = jnp.minimum(next_slot + jnp.sum(free.astype(jnp.int32)), q)
    key, params, learner, t0 = queue
    # only what a refill changes (ctx and carry are begun from it: the lane is pending)
    key, params, learner, t = _where(takes, (_take(key, new_slot), _take(params, new_slot),
                                             _take(learner, new_slot), jnp.full_like(lanes.t, t0)),
                                     (lanes.key, lanes.params, lanes.learner, lanes.t))
    lanes = lanes._replace(
        key=key, params=params, learner=learner, t=t,
        slot=jnp.where(takes, new_slot, jnp.where(finished, -1, lanes.slot)),
        pending=takes | (lanes.pending & ~finished))
    return lanes, record, next_slot


def empty_lanes(num_lanes: int, queue, trials: int, config: Config, env) -> Lanes:
    """The lanes of a device before its first learners (every leaf filled from queue
    entry 0, so that idle lanes compute finite numbers; slot -1)."""
    key, params, learner, t0 = queue
    zero = jnp.zeros((num_lanes,), jnp.int32)
    history = History(payoff=jnp.zeros((trials, num_lanes), jnp.float32),
                      success=jnp.zeros((trials, num_lanes), bool),
                      steps=jnp.zeros((trials, num_lanes), jnp.int32),
                      winners=jnp.zeros((config.trials_per_block, config.num_rules, num_lanes),
                                        jnp.int32))
    lanes = Lanes(learner=_take(learner, zero), ctx=None, carry=None, key=_take(key, zero),
                  params=_take(params, zero), explore=_explore(_take(params, zero)),
                  k_ga=_take(key, zero), t=jnp.full((num_lanes,), t0, jnp.int32),
                  slot=jnp.full((num_lanes,), -1, jnp.int32),
                  pending=jnp.zeros((num_lanes,), bool), history=history)
    rand = draw_trial(keys.trial_key(lanes.key, lanes.t), config, env)
    start = trial_start(rand, lanes.t, lanes.params, config, env)
    ctx, carry = begin(rand, lanes.learner, start, lanes.params, config, env)
    return lanes._replace(ctx=_kept(ctx), carry=carry)


def _moving(lanes: Lanes, config: Config, env):
    """bool[L]: the lane's trial has ended, or (a refill's first) has not begun."""
    return _ended(lanes, config, env) | lanes.pending


def _flushing(lanes: Lanes, nxt, q: int, wait: int, config: Config):
    """A lane's learner has finished and the queue has a next one for it (or enough
    have finished to write out, or no lane has trials left), or a lane is idle while
    the queue (of ``q``, ``nxt`` the next) has learners."""
    waiting = _waiting(lanes, config)
    return (jnp.any(waiting) & ((nxt < q) | ~jnp.any(_busy(lanes, config)) | (
        jnp.sum(waiting.astype(jnp.int32)) >= wait))) | jnp.any((lanes.slot < 0) & (nxt < q))


def _advance_all(lanes: Lanes, first: int, width: int, config: Config, env) -> Lanes:
    """Every lane whose trial has ended or is pending moves on (:func:`_advance`,
    ``width`` lanes at a time) before any lane steps again: trials that end in the same
    tick (chase-ball's, Acrobot's at the time limit) begin together. (A loop, not a
    ``cond`` with a do-nothing branch: XLA gave such a ``cond`` copies of the lanes'
    tables, in both branches.)"""
    return jax.lax.while_loop(
        lambda ln: jnp.any(_moving(ln, config, env)),
        lambda ln: _advance(ln, _moving(ln, config, env), first, width, config, env), lanes)


def run_segment(lanes: Lanes, record: Record, queue, next_slot, ticks, first: int,
                config: Config, env):
    """Up to ``ticks`` ticks of one device, or until its queue is empty and its lanes
    idle; returns (lanes, record, next_slot).

    The inner loop only steps (the same step as the lockstep trainer's); it stops once
    an eighth of the busy lanes have ended their trial (or all of them). The outer loop
    then ends those trials and begins the next ones, an eighth of the lanes at a time;
    lanes whose learner has finished its protocol write it out and take the next
    learners of the queue, whose first trials then begin (once the queue is empty,
    they write out when an eighth of the lanes wait, or no lane has trials left), until
    no lane has a trial to end or begin and none a learner to write out (a lane waits a
    few ticks between its trials). No scatter or sort anywhere, so that
    XLA:CPU compiles the whole loop into one kernel where small loops are on
    (:mod:`fqjax.xla_options`)."""
    q, n = record.done.shape[0], lanes.slot.shape[0]
    wait = max(1, n // 8)

    def inner(budget, lanes):
        def cond(c):
            k, ln = c
            busy = jnp.sum(_busy(ln, config).astype(jnp.int32))
            ended = jnp.sum(_ended(ln, config, env).astype(jnp.int32))
            return (k < budget) & (busy > 0) & (ended < jnp.minimum(wait, busy))
        return jax.lax.while_loop(cond, lambda c: (c[0] + 1, _tick(c[1], config, env)),
                                  (jnp.int32(0), lanes))

    def outer_cond(loop):
        k, lanes, _, nxt = loop
        return (k < ticks) & (jnp.any(lanes.slot >= 0) | (nxt < q))

    def flush_all(loop):
        """Finished learners write out and their lanes refill until none is left to."""
        return jax.lax.while_loop(
            lambda c: _flushing(c[0], c[2], q, wait, config),
            lambda c: _flush(c[0], c[1], queue, c[2], wait, config), loop)

    def move(loop):
        """Trials end and begin, and finished learners write out, until no lane has a
        trial to end or begin (a refill's first) and none a learner to write out
        (each of :func:`_advance` and :func:`_flush` once in the program: each copy
        cost seconds of compiling)."""
        return jax.lax.while_loop(
            lambda c: jnp.any(_moving(c[0], config, env)) | _flushing(c[0], c[2], q, wait, config),
            lambda c: flush_all((_advance_all(c[0], first, wait, config, env),) + tuple(c[1:])),
            loop)

    def outer_body(loop):
        k, lanes, record, nxt = loop
        lanes, record, nxt = move((lanes, record, nxt))
        used, lanes = inner(ticks - k, lanes)
        record = record._replace(ticks=record.ticks + used)
        return k + jnp.maximum(used, 1), lanes, record, nxt

    _, lanes, record, next_slot = jax.lax.while_loop(
        outer_cond, outer_body, (jnp.int32(0), lanes, record, next_slot))
    return lanes, record, next_slot


def _last(tree):
    """Per leaf: split the last (learner) axis across the mesh."""
    return jax.tree.map(lambda x: P(*([None] * (x.ndim - 1)), "learners"), tree)


def _local(tree, spec, n: int):
    """Abstract per-device shapes of ``tree`` split over n devices by ``spec`` (one
    PartitionSpec for every leaf, or a tree of them)."""
    leaves, structure = jax.tree.flatten(tree)
    specs = [spec] * len(leaves) if isinstance(spec, P) else jax.tree.leaves(
        spec, is_leaf=lambda x: isinstance(x, P))

    def one(x, sp):
        axes = tuple(sp) + (None,) * (len(x.shape) - len(sp))
        return jax.ShapeDtypeStruct(tuple(d // n if a == "learners" else d
                                          for d, a in zip(x.shape, axes)), x.dtype)
    return jax.tree.unflatten(structure, [one(x, sp) for x, sp in zip(leaves, specs)])


def _sharded(fn, devices, args, in_specs, donate=()):
    """``fn`` as one program per device (``shard_map``), its output split along the
    last axis, jitted (``args``: example arguments, for the output's shapes)."""
    n = len(devices)
    out = jax.eval_shape(fn, *[_local(a, sp, n) for a, sp in zip(args, in_specs)])
    return jax.jit(jax.shard_map(fn, mesh=mesh(devices), in_specs=in_specs,
                                 out_specs=_last(out), check_vma=False),
                   donate_argnums=donate, compiler_options=compiler_options())


@functools.lru_cache(maxsize=64)
def lane_functions(config: Config, env, num_lanes: int, queue_size: int, first: int):
    """The per-device (start, segment) functions of ``num_lanes`` lanes and a queue of
    ``queue_size`` learners, for trials ``first ..`` of ``config``'s protocol.

    ``start(keys, params, state)`` (the queue: keys ``u32[Q, 2]`` and params
    learner-first, the initial state learner-last) gives (lanes, record,
    next_slot); ``segment(lanes, record, next_slot, keys, params, state, ticks)``
    runs up to ``ticks`` ticks."""
    trials = config.num_trials - first

    def queue_of(learner_keys, params, state):
        state = state.replace(winners=state.winners.astype(jnp.int32))
        return learner_keys.T, to_last(params), state, first

    def start(learner_keys, params, state, centers):
        config_ = _CentersGiven(config, centers)
        queue = queue_of(learner_keys, params, state)
        q = queue_size
        record = Record(payoff=jnp.zeros((trials, q), jnp.float32),
                        success=jnp.zeros((trials, q), bool),
                        steps=jnp.zeros((trials, q), jnp.int32),
                        winners=jnp.zeros((config.trials_per_block, config.num_rules, q),
                                          jnp.int32),
                        state=queue[2], done=jnp.zeros((q,), bool),
                        ticks=jnp.zeros((1,), jnp.int32))
        lanes = empty_lanes(num_lanes, queue, trials, config_, env)
        return lanes, record, jnp.zeros((1,), jnp.int32)

    def segment(lanes, record, next_slot, learner_keys, params, state, ticks, centers):
        queue = queue_of(learner_keys, params, state)
        lanes, record, nxt = run_segment(lanes, record, queue, next_slot[0], ticks, first,
                                         _CentersGiven(config, centers), env)
        return lanes, record, nxt[None]

    return start, segment


class _CentersGiven:
    """``config`` with its partition centres given as the program's arguments.

    As constants of the program, XLA:CPU rewrites the memberships' divisions by
    constant widths (Eq. 2's ramps) into multiplications by their reciprocals, which
    round differently: measured on one device, q differed from the lockstep
    trainer's in the last float32 bit. As arguments the divisions stay divisions, as
    in the lockstep program, and the two give the same bits."""

    def __init__(self, config: Config, centers):
        self._config, self.centers = config, centers

    def __getattr__(self, name):
        return getattr(self._config, name)


def centers_argument(config: Config):
    """The partition centres as the lane programs' last argument."""
    return tuple(np.asarray(c, np.float32) for c in config.centers)


_CACHE: dict = {}


def lane_programs(config: Config, env, devices: tuple, num_lanes: int, queue_size: int,
                  first: int, example):
    """The jitted (start, segment) of :func:`lane_functions`, one program per device;
    ``example``: (keys, params, state) of the whole queue (for the shapes)."""
    key = (config, env, devices, num_lanes, queue_size, first, jax.tree.structure(example),
           tuple((x.shape, str(x.dtype)) for x in jax.tree.leaves(example)))
    if key not in _CACHE:
        if len(_CACHE) >= 64:                      # bounded, like the other program caches
            _CACHE.pop(next(iter(_CACHE)))
        start, segment = lane_functions(config, env, num_lanes, queue_size, first)
        centers = centers_argument(config)
        in_start = (P("learners"), P("learners"), _last(example[2]), P())
        start_p = _sharded(start, devices, (*example, centers), in_start)
        lanes, record, nxt = jax.eval_shape(start_p, *example, centers)
        in_segment = (_last(lanes), _last(record), P("learners"), *in_start[:3], P(), P())
        _CACHE[key] = (start_p, _sharded(segment, devices,
                                         (lanes, record, nxt, *example, jnp.int32(0), centers),
                                         in_segment, donate=(0, 1)))
    return _CACHE[key]
