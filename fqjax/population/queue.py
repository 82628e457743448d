"""The host side of learners that never wait: the learners queued on the devices, the
segments of the device loop, block callbacks, and the results in learner order
(:mod:`fqjax.population.lanes` is the device side)."""
from __future__ import annotations

from typing import Callable

import jax
import numpy as np

from fqjax.config import Config
from fqjax.population.chunks import prepare
from fqjax.population.lanes import centers_argument, lane_programs
from fqjax.population.layout import LANES, mesh, pad_ids, pad_rows, padding, shard_last
from fqjax.population.programs import BlockOutput
from fqjax.results.checkpoint import CheckpointError

#: Lanes per device by default (``fqjax bench``; the tail of a run, where the queue
#: is empty and the last learners finish, costs less with fewer lanes).
LANES_PER_DEVICE = 128
#: Ticks per segment of the device loop (between two looks of the host).
SEGMENT_TICKS = 2000


class QueueRun:
    """The learners of one ``train`` call queued on the devices, in device order:
    device d's queue holds learners d, d + D, d + 2D, ... (so each device gets a
    share of every part of a sweep), padded to a whole number of 16-lane vectors."""

    def __init__(self, root, config: Config, params_host, ids, env, devices, state0=None,
                 first_trial: int = 0, lanes_per_device: int | None = None):
        self.n, self.devices = len(ids), tuple(devices)
        d = len(self.devices)
        pad = padding(self.n, self.devices)
        self.q = (self.n + pad) // d
        # position p = device * Q + j holds learner j * D + device
        self.order = np.arange(self.n + pad).reshape(self.q, d).T.reshape(-1)
        self._back = np.empty_like(self.order)        # device position of each learner
        self._back[self.order] = np.arange(self.order.size)
        run_ids = pad_ids(ids, pad, int(ids.max()) + 1)[self.order]
        run_params = jax.tree.map(lambda x: x[self.order], pad_rows(params_host, pad))
        state = None if state0 is None else jax.tree.map(lambda x: x[self.order],
                                                         pad_rows(state0, pad))
        self.chunk = prepare(root, config, run_params, run_ids, env, self.devices,
                             state0=state)
        lanes = LANES_PER_DEVICE if lanes_per_device is None else lanes_per_device
        self.lanes = min(-(-lanes // LANES) * LANES, self.q)
        self.config, self.first = config, first_trial
        example = (self.chunk.keys, self.chunk.params, self.chunk.state)
        self.start, self.segment = lane_programs(config, env, self.devices, self.lanes, self.q,
                                                 first_trial, example)

    def run(self, callback: Callable | None = None, ticks: int | None = None, checkpoint=None,
            stop: Callable = lambda: False, resume=None):
        """Runs every queued learner through trials ``first_trial ..``; calls
        ``callback(block, BlockOutput)`` once every learner has finished the block
        (with the FCSs of the run's last block, None before, as in lockstep).
        Returns the device record (learner order restored by :meth:`results`).
        ``ticks``: per segment (default ``SEGMENT_TICKS``). ``checkpoint``
        (:class:`fqjax.results.checkpoint.Checkpoint`): saves the device loop between
        two segments when a block it is due after is done by every learner, at the
        end, and once ``stop()`` (then raises ``Interrupted``); ``resume``: (blocks
        done, arrays) of such a checkpoint, to go on from."""
        ticks = SEGMENT_TICKS if ticks is None else ticks
        c = self.chunk
        centers = centers_argument(self.config)
        blocks = self.config.blocks
        if resume is None:
            lanes, record, nxt = self.start(c.keys, c.params, c.state, centers)
            reported = self.first // self.config.trials_per_block
        else:
            (lanes, record, nxt), reported = self._restore(resume, centers), resume[0]
        saved = reported
        while True:
            lanes, record, nxt = self.segment(lanes, record, nxt, c.keys, c.params, c.state,
                                              np.int32(ticks), centers)
            done, slot, t = jax.device_get((record.done, lanes.slot, lanes.t))
            finished = bool(done[self._back][:self.n].all())
            if finished:
                now = blocks
            elif callback is None and checkpoint is None:   # nobody asks (as before)
                now = reported
            else:
                now = (self.first + int(self._trials_done(done, slot, t).min())) \
                    // self.config.trials_per_block
            if callback is not None:     # before the checkpoint, as in lockstep
                for b in range(reported, now):
                    callback(b, self._block(record, lanes, b))
            reported = now
            if checkpoint is not None and (stop() or any(checkpoint.due(b, blocks) for b in
                                                         range(saved + 1, now + 1))):
                checkpoint.save(now, lambda: self._loop_arrays(lanes, record, nxt))
                saved = now
            if stop():               # Ctrl-C (only with a checkpoint): saved, then stop
                raise checkpoint.interrupted(now, blocks)
            if finished:
                #: lane-steps run (live or not): ticks x lanes, summed over the devices
                self.lane_steps = int(np.sum(jax.device_get(record.ticks))) * self.lanes
                return record
            if (slot < 0).all() and (jax.device_get(nxt) >= self.q).all():
                missing = np.flatnonzero(~done[self._back][:self.n])
                raise RuntimeError(f"fqjax: every lane is idle and the queue is empty, but "
                                   f"learners {missing[:8].tolist()} never finished "
                                   "(a bug in fqjax.population.lanes)")

    def _loop_arrays(self, lanes, record, nxt) -> dict:
        """The device loop between two segments, as a checkpoint's arrays."""
        leaves = jax.tree.leaves(jax.device_get((lanes, record, nxt)))
        return {f"loop.{i:04d}": np.asarray(x) for i, x in enumerate(leaves)}

    def _restore(self, resume, centers):
        """The device loop of a checkpoint, every leaf's shape and dtype checked against
        this run's, placed on the devices as the segments expect."""
        c = self.chunk
        shapes = jax.eval_shape(self.start, c.keys, c.params, c.state, centers)
        want, tree = jax.tree.flatten(shapes)
        data = resume[1]
        leaves = []
        for i, w in enumerate(want):
            x = data.get(f"loop.{i:04d}")
            if x is None or x.shape != w.shape or x.dtype != w.dtype:
                raise CheckpointError(
                    f"checkpoint: its device loop's leaf {i} is "
                    f"{'missing' if x is None else f'{x.dtype}{list(x.shape)}'}, this run's "
                    f"{w.dtype}{list(w.shape)}; remove it to start over")
            leaves.append(x)
        return shard_last(jax.tree.unflatten(tree, leaves), mesh(self.devices))

    def _trials_done(self, done, slot, t):
        """Trials each (real) learner has finished: all if done, its lane's ``t`` if in
        a lane, none yet if still queued."""
        per_device = len(slot) // len(self.devices)
        trials = np.where(done, self.config.num_trials, self.first)
        for lane, s in enumerate(slot):
            if s >= 0:
                trials[(lane // per_device) * self.q + s] = t[lane]
        return trials[self._back][:self.n] - self.first

    def _learners(self, x):
        """A device-ordered array (learner axis last) in learner order, learner axis
        first, padding dropped."""
        return np.moveaxis(np.asarray(x), -1, 0)[self._back][:self.n]

    def _block(self, record, lanes, b: int) -> BlockOutput:
        """Block b of every learner: from the record, or its lane's history; the
        FCSs too for the run's last block (None before, as in lockstep)."""
        tpb = self.config.trials_per_block
        rows = slice(b * tpb - self.first, (b + 1) * tpb - self.first)
        last = b == self.config.blocks - 1
        rec, hist, slot = jax.device_get(((record.payoff[rows], record.success[rows],
                                           record.steps[rows]) + ((record.winners,) if last else ()),
                                          (lanes.history.payoff[rows], lanes.history.success[rows],
                                           lanes.history.steps[rows])
                                          + ((lanes.history.winners,) if last else ()),
                                          lanes.slot))
        per_device = len(slot) // len(self.devices)
        out = []
        for r, h in zip(rec, hist):
            r = np.array(r)
            for lane, s in enumerate(slot):
                if s >= 0:
                    r[..., (lane // per_device) * self.q + s] = h[..., lane]
            out.append(self._learners(r))
        return BlockOutput(*out, None) if not last else BlockOutput(*out)

    def results(self, record):
        """(BlockOutput of every trial run, with the last block's FCSs
        [N, trials_per_block, rules]; the final LearnerState learner-first, winners u8)."""
        host = jax.device_get(record)
        out = BlockOutput(self._learners(host.payoff), self._learners(host.success),
                          self._learners(host.steps), self._learners(host.winners))
        state = jax.tree.map(self._learners, host.state)
        return out, state.replace(winners=state.winners.astype(np.uint8))
