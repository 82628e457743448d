"""The partition resolution a task gets, measured: the resolution pilot, and the public
:func:`default_config` that uses it.

The budget rule (:func:`fqjax.env.derived.derived_sets`) sizes the grid from the
inputs, the commands and the trial budget alone. It gives every 2-input, 3-command task
6 sets per input over the paper's 300 trials, which MountainCar-v0 needs (91-93% of
learners pass all 10 test starts, against 35-39% at 4), while a double integrator's stop
and a pendulum swing-up want 4 (95-97% and 92-94% at 4, against 45-48% and 7-8% at 6;
256 learners, development seeds 0 and 1), and no fact of the env or of random play found
so far tells them apart (docs/defaults_study/README.md, "Resolution", and its
``resolution/runs.jsonl``; the same figures as :func:`~fqjax.env.derived.derived_sets`).
A 64-learner run ranks the two grids the same way on every one of these tasks
(the doc's "Resolution, measured: the pilot"). So the choice is measured on the env
itself: :func:`resolution_pilot` trains a small population (``PILOT_LEARNERS``, the
full protocol, a fixed seed) at the derived grid and at the next coarser one
(:func:`fqjax.env.derived.coarser_sets`), tests each learner's best FCS from every test
start, and keeps the grid with the larger share passing all of them (the derived grid
on a tie). Deterministic: the same env and settings pick the same grid, whatever the
user's seed, learner count or device count. It runs once per env and settings in a
process (memoized), in seconds (mostly compiling the two programs).

(Studies layer: it trains populations, :mod:`fqjax.population`.)
"""
from __future__ import annotations

import dataclasses
import time

import jax
import numpy as np

from fqjax import defaults
from fqjax.config import Config
from fqjax.env.derived import coarser_sets
from fqjax.env.registry import resolve, spec

#: The pilot's population and seed (a seed of its own: no user's run shares its keys).
PILOT_LEARNERS = 64
PILOT_SEED = 2 ** 31 - 1

_MEMO: dict = {}


@dataclasses.dataclass(frozen=True)
class Pilot:
    """What a resolution pilot measured: ``candidates`` (the derived grid first, then
    the coarser one, sets per input each), ``shares`` (the share of the
    ``learners`` pilot learners whose best FCS passes every test start, per
    candidate), ``sets`` (the grid kept) and ``seconds`` (its wall time, compiling
    included)."""
    sets: tuple[int, ...]
    candidates: tuple[tuple[int, ...], ...]
    shares: tuple[float, ...]
    learners: int
    seconds: float

    def describe(self) -> str:
        """One line: each candidate's share, and the grid kept."""
        tried = ", ".join(f"{grid(c)} {100 * s:.1f}%" for c, s in zip(self.candidates, self.shares))
        return (f"resolution pilot ({self.learners} learners, all test starts): {tried}; "
                f"kept {grid(self.sets)} ({self.seconds:.0f} s)")


def grid(sets) -> str:
    """``(4, 4)`` -> ``"4x4"``."""
    return "x".join(map(str, sets))


def _candidates(env, sets_per_input, overrides):
    """(the config the budget rule gives, the grids a pilot would try, or None where
    it does not apply: a mode other than ``optimistic``, sets or centres given,
    partitions of the env's own (``env.default_centers``), or no coarser grid)."""
    config = defaults.derived_config(env, sets_per_input, **overrides)   # validates
    if (config.selection != "optimistic" or sets_per_input is not None
            or "centers" in overrides or getattr(env, "default_centers", None) is not None):
        return config, None
    sets = sets_of(config)
    coarser = coarser_sets(sets)
    return config, (None if coarser is None else (sets, coarser))


def pilot_grids(env, **overrides) -> tuple[tuple[int, ...], tuple[int, ...]] | None:
    """The grids :func:`resolution_pilot` would try for ``env`` and ``overrides`` (the
    derived one, the coarser one), or None where it does not apply."""
    env = resolve(env)
    return _candidates(env, None, {"selection": "optimistic", **overrides})[1]


def resolution_pilot(env, **overrides) -> Pilot | None:
    """Trains ``PILOT_LEARNERS`` learners at the derived grid of ``env`` and at the next
    coarser one (``overrides``: Config fields, as for :func:`default_config`; the
    ``optimistic`` mode), and returns what it measured (:class:`Pilot`); None where
    the pilot does not apply (a mode other than ``optimistic``, centres given, the
    env's own partitions, or no coarser grid than the derived one). Memoized per env
    (its class, the arguments that made it, its numbers) and settings (each
    candidate's whole Config)."""
    env = resolve(env)
    overrides = {"selection": "optimistic", **overrides}
    _, candidates = _candidates(env, None, overrides)
    return None if candidates is None else _pilot(env, overrides, candidates)


def _pilot(env, overrides, candidates) -> Pilot:
    """The memoized pilot of the candidate grids' Configs (built once: the key and the
    training share them)."""
    configs = tuple(defaults.derived_config(env, sets, **overrides) for sets in candidates)
    key = _memo_key(env, configs)
    if key not in _MEMO:
        _MEMO[key] = _run_pilot(env, configs)
    return _MEMO[key]


def _run_pilot(env, configs) -> Pilot:
    """Trains and tests ``PILOT_LEARNERS`` learners at each Config (the derived grid's,
    then the coarser one's)."""
    from fqjax.population.evaluate import evaluate
    from fqjax.population.train import train
    t0 = time.perf_counter()
    shares = []
    for config in configs:
        params = defaults.default_params(config, env)
        _, success = evaluate(train(PILOT_SEED, config, params, PILOT_LEARNERS, env))
        shares.append(float(np.asarray(success).all(axis=1).mean()))
    candidates = tuple(sets_of(config) for config in configs)
    kept = candidates[1] if shares[1] > shares[0] else candidates[0]
    return Pilot(sets=kept, candidates=candidates, shares=tuple(shares),
                 learners=PILOT_LEARNERS, seconds=time.perf_counter() - t0)


def sets_of(config) -> tuple[int, ...]:
    """A Config's sets per input."""
    return tuple(len(c) for c in config.centers)


def _memo_key(env, configs):
    """What the pilot's outcome depends on: the env (its class, the arguments that made
    it, its numbers) and each candidate's whole Config (the partitions, which carry the
    env's declared ranges and its probe, and every setting, defaults filled in)."""
    leaves = tuple((np.asarray(x).dtype.str, np.asarray(x).shape, np.asarray(x).tobytes())
                   for x in jax.tree.leaves(env.params))
    return (type(env), repr(sorted(spec(env).items())), env.max_steps,
            getattr(env, "num_test_starts", None), leaves, configs)


def default_config(env=None, sets_per_input=None, *, pilot: bool = True,
                   **overrides) -> Config:
    """A :class:`Config` for ``env``: :func:`fqjax.defaults.derived_config`'s (the
    partitions from the env's ranges, one action per command, the env's start
    schedule, the derived settings of ``selection="optimistic"``; see there), with the
    grid of the ``optimistic`` mode measured where the budget rule has a coarser
    alternative: :func:`resolution_pilot` trains a small population at both and
    keeps the better (MountainCar-v0 keeps 6 sets per input, CartPole-v1 3; a
    2-input user env may get 4). ``pilot=False`` keeps the budget rule's grid
    (what ``fqjax bench`` times). Bad arguments are named before any pilot runs. The
    pilot trains at the env's own numbers and the mode's derived ones: numbers changed
    afterwards (``params.replace``, ``--set``) keep the grid chosen here."""
    env = resolve(env)
    config, candidates = _candidates(env, sets_per_input, overrides)
    if not pilot or candidates is None:
        return config
    kept = _pilot(env, overrides, candidates).sets
    return config if kept == candidates[0] else defaults.derived_config(env, kept, **overrides)
