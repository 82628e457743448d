"""Learners that never wait (``fqjax.train(..., stepping="lanes")``): per-learner trials
on lanes refilled from a queue give the lockstep trainer's trials, learner by learner,
whatever the lanes, N or devices; callbacks and continuations keep their meaning."""
import sys
import threading
from pathlib import Path

import jax
import numpy as np
import pytest

import fqjax
from _optional import require

sys.path.insert(0, str(Path(__file__).parent))
from test_user_env import Reach  # noqa: E402

BASE = dict(blocks=2, trials_per_block=3)
DECISIONS = ("payoff", "success", "steps", "best_fcs", "best_payoff")


def _same_trials(a, b, what):
    """Every decision and the final state, bit for bit (floats included)."""
    for name in DECISIONS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=f"{what} {name}")
    for name in ("q", "dq", "fitness", "winners", "fired"):
        np.testing.assert_array_equal(getattr(a.state, name), getattr(b.state, name),
                                      err_msg=f"{what} state.{name}")


CASES = {
    "chase_ball paper": ("chase_ball", {}, dict(selection="paper")),
    "chase_ball optimistic": ("chase_ball", {}, dict(selection="optimistic")),
    "chase_ball egreedy ga_period=step": ("chase_ball", {}, dict(selection="egreedy",
                                                                 ga_period="step")),
    "chase_ball xcs random starts": ("chase_ball", {}, dict(selection="xcs", start="random")),
    "CartPole-v1": ("CartPole-v1", dict(max_steps=60), dict(selection="optimistic")),
    "MountainCar-v0": ("MountainCar-v0", dict(max_steps=80), dict(selection="optimistic",
                                                                  sets_per_input=4)),
    "Acrobot-v1": ("Acrobot-v1", dict(max_steps=40), dict(selection="optimistic",
                                                          sets_per_input=2)),
    "user env": ("reach", {}, dict(selection="optimistic")),
}


def _env(name, kw):
    if name == "reach":
        return Reach()
    if name != "chase_ball":
        require("gymnax")
    return fqjax.make_env(name, **kw)


#: The default suite runs these cases; the others are in the slow tier (15 s each).
DEFAULT = ("CartPole-v1", "user env")


@pytest.mark.parametrize("case", [c if c in DEFAULT else pytest.param(c, marks=pytest.mark.slow)
                                  for c in sorted(CASES)])
def test_lanes_give_the_lockstep_trials(case):
    """37 learners on 16 lanes (one device: the queue refills every lane twice), the
    whole protocol: every trial's payoff, success and steps, the best FCS and its
    payoff and the final state (q, dq, fitness, winners, fire counts) equal lockstep's
    bit for bit.

    Catches: a lane's next trial started from trial 0's start (``_start`` ignoring
    ``t``); the trial's row in the lane's history off by one; a waiting lane of an
    absorbing env stepped on (its env state not kept); a refilled lane taking the
    same learner as its neighbour (no cumulative count); the partition centres
    compiled in as constants (``_CentersGiven`` dropped: XLA then multiplies by the
    ramps' reciprocal widths, and q differs in its last bit)."""
    name, env_kw, cfg_kw = CASES[case]
    env = _env(name, env_kw)
    config = fqjax.default_config(env, **BASE, **cfg_kw)
    devices = jax.devices()[:1]
    a = fqjax.train(3, config, None, 37, env, devices=devices)
    b = fqjax.train(3, config, None, 37, env, devices=devices, stepping="lanes", lanes=16)
    _same_trials(a, b, case)


@pytest.fixture(scope="module")
def cart():
    require("gymnax")
    env = fqjax.make_env("CartPole-v1", max_steps=60)
    return env, fqjax.default_config(env, selection="optimistic", **BASE)


def test_lanes_results_do_not_depend_on_lanes_n_or_devices(cart):
    """The same learners with 16 or 48 lanes, alone (learner_ids) or among others, on
    one device or two: bit for bit the same, floats included. (Lanes against lockstep:
    ``test_lanes_give_the_lockstep_trials``; lockstep on one device or two:
    tests/test_trainer.py.)

    Catches: a learner's numbers depending on its lane (e.g. the lane index, not the
    queue slot, used as the learner)."""
    env, config = cart
    ref = fqjax.train(5, config, None, 40, env, stepping="lanes", lanes=16,
                      devices=jax.devices()[:1])
    other = [fqjax.train(5, config, None, 40, env, stepping="lanes", lanes=48),
             fqjax.train(5, config, None, 3, env, stepping="lanes", learner_ids=[7, 21, 39],
                         devices=jax.devices()[:1])]
    rows = [slice(None), [7, 21, 39]]
    for r, sel in zip(other, rows):
        for name in DECISIONS:
            np.testing.assert_array_equal(getattr(r, name), getattr(ref, name)[sel])
        for x, y in zip(jax.tree.leaves(r.state), jax.tree.leaves(ref.state)):
            np.testing.assert_array_equal(x, np.asarray(y)[sel])


def test_block_callbacks_see_each_block_once_every_learner_has_it(cart, monkeypatch):
    """With more learners than lanes, and the host looking every 25 ticks, the
    callback gets every block once, in order, with every learner's trials of it.

    Catches: a callback fired for a block some queued learner has not run (its rows
    still zero: ``trials.max()`` for ``trials.min()`` in ``QueueRun.run``), or a
    block reported twice; the last block's FCSs missing or not lockstep's."""
    from fqjax.population import queue
    monkeypatch.setattr(queue, "SEGMENT_TICKS", 25)
    env, config = cart
    seen = []
    r = fqjax.train(2, config, None, 40, env, stepping="lanes", lanes=16,
                    devices=jax.devices()[:1], callback=lambda b, out: seen.append((b, out)))
    assert [b for b, _ in seen] == list(range(config.blocks))
    tpb = config.trials_per_block
    for b, out in seen:
        cols = slice(b * tpb, (b + 1) * tpb)
        np.testing.assert_array_equal(out.payoff, r.payoff[:, cols])
        np.testing.assert_array_equal(out.steps, r.steps[:, cols])
        assert (out.winners is None) == (b < config.blocks - 1)
    ref_seen = []
    ref = fqjax.train(2, config, None, 40, env, callback=lambda b, out: ref_seen.append(out))
    _same_trials(ref, r, "segments of 25 ticks")
    np.testing.assert_array_equal(seen[-1][1].winners, ref_seen[-1].winners)


@pytest.mark.slow   # 25 s: three programs compiled
def test_lanes_continue_a_run(cart):
    """``train(init=...)`` with lanes continues where the run stopped: 2 + 2 blocks equal
    one run of 4 (constant exploration), the history kept.

    Catches: the continuation numbering its trials from 0 (``first`` dropped)."""
    env, _ = cart
    config = fqjax.default_config(env, selection="egreedy", blocks=2, trials_per_block=2)
    whole = fqjax.train(1, config.replace(blocks=4), None, 21, env, stepping="lanes", lanes=16)
    first = fqjax.train(1, config, None, 21, env, stepping="lanes", lanes=16)
    more = fqjax.train(None, config, init=first, stepping="lanes", lanes=16)
    for name in DECISIONS:
        np.testing.assert_array_equal(getattr(more, name), getattr(whole, name))


def test_bad_stepping_is_refused_before_compiling():
    with pytest.raises(ValueError, match="stepping must be 'lockstep' or 'lanes', got 'fast'"):
        fqjax.train(0, fqjax.Config(blocks=1), None, 2, stepping="fast")
    with pytest.raises(ValueError, match="lanes must be a positive int, got 0"):
        fqjax.train(0, fqjax.Config(blocks=1), None, 2, stepping="lanes", lanes=0)
    with pytest.raises(ValueError, match="lanes=32 applies to stepping='lanes' only"):
        fqjax.train(0, fqjax.Config(blocks=1), None, 2, lanes=32)


@pytest.mark.slow   # 30 s: chase-ball's paper programs on lanes, compiled for this test alone
def test_cli_trains_with_lanes(tmp_path):
    """``fqjax train --stepping lanes`` gives the lockstep command's result file."""
    from fqjax.app.cli import main
    args = ["train", "--learners", "5", "--blocks", "1", "--trials-per-block", "2"]
    for stepping in ("lockstep", "lanes"):
        main(args + ["--out", str(tmp_path / stepping), "--stepping", stepping])
    a, b = (fqjax.load_result(tmp_path / s / "result.npz") for s in ("lockstep", "lanes"))
    _same_trials(a, b, "fqjax train")


def test_cli_passes_stepping_and_lanes_to_train(tmp_path, monkeypatch):
    """``fqjax train --stepping lanes --lanes 8`` reaches ``train`` as those arguments
    (the default tier's guard of the command's lanes path; the slow tier runs it for
    real above). Catches: the command dropping ``--stepping`` or ``--lanes``."""
    from fqjax.app import train_command
    from fqjax.app.cli import main
    seen = {}

    class Stop(Exception):
        pass

    def fake_train(*args, **kwargs):
        seen.update(kwargs)
        raise Stop
    monkeypatch.setattr(train_command, "train", fake_train)
    monkeypatch.setattr(train_command, "warm_evaluate", lambda *a, **k: threading.Thread())
    monkeypatch.setattr(train_command, "_warm_rollout", lambda *a, **k: threading.Thread())
    with pytest.raises(Stop):
        main(["train", "--learners", "5", "--blocks", "1", "--trials-per-block", "2",
              "--out", str(tmp_path), "--stepping", "lanes", "--lanes", "8"])
    assert seen["stepping"] == "lanes" and seen["lanes"] == 8


def test_lanes_do_not_idle_between_trials_or_learners():
    """256 fresh Acrobot learners on 32 lanes, one 10-trial block (most trials run to the
    500-step limit, some end early): the ticks a device runs stay within 3% of the bound
    set by the learners' steps (their total over the lanes; 39,358 here). Counts ticks,
    not seconds, so it is exact. Catches: ended lanes advanced an eighth per inner round
    (58a635d: 1.19x the bound), a finished learner's lane refilled only once an eighth of
    the lanes have finished or the segment ends (6cf82fb: 1.044x); now 1.021x."""
    require("gymnax")
    from fqjax.app.bench import broadcast_params
    from fqjax.population.queue import QueueRun
    env = fqjax.make_env("Acrobot-v1")
    config = fqjax.default_config(env, selection="optimistic").replace(blocks=1)
    n = 256
    run = QueueRun(jax.random.PRNGKey(0), config,
                   broadcast_params(fqjax.default_params(config, env), n, env),
                   np.arange(n, dtype=np.int32), env, jax.devices()[:1], lanes_per_device=32)
    record = run.run()
    out, _ = run.results(record)
    steps = np.asarray(out.steps)
    bound = max(steps.sum() / run.lanes, steps.sum(axis=1).max())
    ticks = int(np.sum(jax.device_get(record.ticks)))
    assert ticks <= 1.03 * bound, (ticks, bound)
