"""The ``optimistic`` mode's settings derived from an env's declared facts
(:func:`derived_sets`, :func:`derived_numbers`; ``fqjax.default_config`` and
``fqjax.default_params`` use them).

No task name is looked up: the rules read only what every fqjax env declares and
what random commands show, so they carry to an env nobody tuned them on. What
they read: the trial length ``T = env.max_steps``, the number of inputs ``d`` and
commands ``K``, the trial budget ``N = blocks x trials_per_block``, the per-step
reward range ``[r_lo, r_hi]`` (``env.reward_range`` where declared, as the gymnax
adapter does; else the smallest and largest step reward of the probe), and the
probe itself: :data:`~fqjax.env.partitions.PROBE_EPISODES` episodes of uniformly
random commands from the env's random starts, key 0
(:func:`~fqjax.env.partitions.probe_episodes`, the probe behind the partitions of
unbounded inputs).

=====================  ========================================================
discount               ``H = clip(T / 4, 10, 25)``, ``gamma = 1 - 1/H``
optimism               ``q_init = min(U, V)``: ``U = r_hi (1 - gamma^T) / (1 - gamma)``
                       if ``r_hi > 0`` else ``r_hi`` (the best discounted return the
                       reward range allows), ``V`` the largest discounted
                       return-to-go of any state the probe visited; where ``r_hi > 0``
                       is a bonus the probe never came halfway to
                       (:func:`unseen_bonus`), ``V = r_hi``; 3 significant digits
q guard                ``q_max = max(100, 2 max(|r_lo|, |r_hi|) (1 - gamma^T) / (1 - gamma))``
exploration            ``epsilon = 0``: optimism alone explores (each rule tries its
                       untried commands first)
step sizes             ``alpha = 0.2``, ``lambda = 0.9``
sets per input         ``m = (0.4 N / K)^(1/d)``; the nearest count, the nearest
                       *even* count where ``d <= 2``; within [2, 6]; the same on
                       every input (an env's own partitions, ``env.default_centers``,
                       come first); then ``fqjax.default_config`` measures it
                       against the next coarser grid (:func:`coarser_sets`) by a
                       small training run, the resolution pilot
                       (:mod:`fqjax.studies.resolution`), and keeps the better
unbounded inputs       the probe's 25-75% quantiles where random play fails fast
                       (its median episode ends at a terminal in fewer than
                       ``T / 4`` steps: its spread is a falling system's, wider
                       than what a controller that holds it sees), else the 2.5-97.5% of
                       :mod:`~fqjax.env.partitions`' rule; declared bounds are kept
best FCS               by re-test (``best="retest"``) where trials start at random
                       (``start="random"``), by trial payoff where they cycle
                       through the test starts (chase-ball's ``"paper"`` schedule)
=====================  ========================================================

docs/defaults_study/README.md gives each rule's evidence (train-and-test runs on
CartPole, MountainCar, Acrobot, chase-ball and users' envs, on seeds the rules were
not fitted on). An env may recommend numbers of its own on top
(``env.recommended_params = {"optimistic": {...}}``: chase-ball's, found by
``sweeps/best_search.py``).
"""
from __future__ import annotations

import math

import numpy as np

from fqjax.config import MAX_RULES
from fqjax.env.partitions import PROBE_EPISODES, PROBE_QUANTILES, probe_episodes

#: The rules' constants (docs/defaults_study/README.md: where each comes from).
HORIZON_FRACTION = 4.0          # H = T / 4 ...
HORIZON_RANGE = (10.0, 25.0)    # ... within [10, 25] steps
ALPHA, LAMBDA = 0.2, 0.9
PAIRS_PER_TRIAL = 0.4           # rule x command pairs the grid offers per trial of the budget
SETS_RANGE = (2, 6)
EVEN_SETS_MAX_INPUTS = 2        # d <= 2: an even count of sets per input
Q_GUARD = 2.0                   # q_max = max(100, 2 x the largest |discounted return|)
Q_MAX_FLOOR = 100.0
FAILS_FAST = 0.25               # random play fails fast: median episode < T / 4 steps ...
FAILING_QUANTILES = (0.25, 0.75)  # ... then an unbounded input spans the probe's middle half

LEVELS = 3                      # command levels per continuous action dimension

#: The learner numbers the rules set (the rest keep Params' defaults).
DERIVED = ("alpha", "gamma", "lambda_", "epsilon", "q_init", "q_max")


def derived_levels(env) -> tuple[int, ...]:
    """Command levels per action dimension of an env with continuous actions:
    ``LEVELS`` evenly spaced values from each dimension's low bound to its high one
    (:func:`fqjax.env.actions.level_points` makes them the commands' points). An odd
    count, so that the middle of the range (no thrust, no torque on a symmetric
    range) is a command of its own; the blend of neighbouring rules' picks fills in
    between (docs/continuous.md: on Dock 3 levels pass for 93.4% of 256 learners, 5 for
    80.5%, development seed 100)."""
    return (LEVELS,) * len(env.action_names)


def derived_sets(env, trials: int, num_commands: int | None = None) -> tuple[int, ...]:
    """Sets per input for ``env`` over a budget of ``trials`` trials: the grid whose
    rule x command pairs come closest to ``0.4 trials``, the same count on every
    input, within [2, 6] (an even count where the env has at most 2 inputs: a set
    boundary at the middle of each range, where a 1-D or 2-D task's vote must be
    able to switch). The grid never exceeds ``MAX_RULES`` rules.

    The weakest rule here (docs/defaults_study/README.md, "Resolution", and its
    ``resolution/runs.jsonl``: the share of learners passing all 10 test starts, 256
    learners, development seeds 0 and 1): the 6 sets it gives a 2-input, 3-command
    task over 300 trials are what MountainCar-v0 needs (91-93% against 35-39% at 4),
    while two users' envs written for the study want 4 (a double integrator's stop:
    95-97% against 45-48%; a pendulum swing-up: 92-94% against 7-8%), and no fact of
    the env or the probe found so far tells them apart. So this is the budget's
    proposal: ``fqjax.default_config`` trains a small population at it and at
    :func:`coarser_sets` and keeps the better (:mod:`fqjax.studies.resolution`);
    ``fqjax.defaults.derived_config`` (what ``fqjax.default_config(..., pilot=False)``
    gives) stops at this rule. ``num_commands``: K where the env has no command names
    (continuous actions: the number of command points)."""
    d = len(env.obs_names)
    k = len(env.command_names) if num_commands is None else num_commands
    m = (PAIRS_PER_TRIAL * trials / k) ** (1.0 / d)
    n = 2 * max(1, round(m / 2)) if d <= EVEN_SETS_MAX_INPUTS else round(m)
    n = max(SETS_RANGE[0], min(SETS_RANGE[1], n))
    while n > SETS_RANGE[0] and n ** d > MAX_RULES:
        n -= 1
    return (n,) * d


def coarser_sets(sets: tuple[int, ...]) -> tuple[int, ...] | None:
    """The next coarser grid than ``sets`` (one of :func:`derived_sets`' grids) by
    the same rule: 2 fewer sets per input where the grid has at most 2 inputs (an
    even count), else 1 fewer; None below ``SETS_RANGE[0]``. The resolution pilot
    (:mod:`fqjax.studies.resolution`) tries it beside the derived grid."""
    step = 2 if len(sets) <= EVEN_SETS_MAX_INPUTS else 1
    n = sets[0] - step
    return None if n < SETS_RANGE[0] else (n,) * len(sets)


def derived_quantiles(env, params=None) -> tuple[float, float]:
    """The probe quantiles that bound an unbounded input (one the env declares no
    finite range for) of ``env`` (numbers ``params``, default ``env.params``; it runs
    the probe, so :func:`fqjax.defaults.derived_config` asks only where an input is
    unbounded):
    ``FAILING_QUANTILES`` (25-75%) where random play fails fast (the probe's median
    episode ends at a terminal in fewer than ``T / 4`` steps), else the partitions' own
    ``PROBE_QUANTILES`` (2.5-97.5%).

    Where random commands topple the system within a few steps (CartPole: a median
    of 20 of 500), most of their spread is the fall itself; a learner that holds it
    lives in the middle of that spread, and sets spaced over the whole of it leave
    the balancing states between the centres. Where random play lasts (a stable
    system: a random walk), its spread is narrower than what a controller drives it
    to, and the wide quantiles stay. docs/defaults_study/README.md, "Unbounded
    inputs": CartPole-v1 88.7/87.1% -> 97.7/96.1% (development seeds 0/1; 98.5% on 4
    fresh seeds), 4 variants of its physics 52-98% -> 95-100%; the 25-75% range hurts the lasting tasks (a park env
    45-48% -> 21-28%, MountainCar with its velocity undeclared 69-73% -> 53-55%),
    which the rule leaves at 2.5-97.5%. (The probe cannot tell a terminal that is a
    failure from one that is a goal: where random play reaches the goal within a
    quarter of the trial, the middle half is used too.)"""
    return FAILING_QUANTILES if fails_fast(env, params) else PROBE_QUANTILES


def fails_fast(env, params=None) -> bool:
    """Random play ends at a terminal in fewer than ``T / 4`` steps in the probe's
    median episode."""
    return probe_median_episode(env, params) < FAILS_FAST * env.max_steps


def probe_median_episode(env, params=None) -> float:
    """The probe's median episode length in steps (one that reaches the time limit
    counts as ``T``)."""
    params = env.params if params is None else params
    _, _, _, terminal, ended = probe_episodes(env, PROBE_EPISODES, 0, params)
    return float(np.median((~ended).sum(axis=1)))


def derived_best(start: str) -> str:
    """How the best FCS of the last block is picked under the start schedule
    ``start``: where trials start at random, a trial's payoff says as much about its
    start as about its FCS (the highest may be the easiest start), so the block's
    FCSs are re-tested greedily from the test starts on a stream of their own
    (``retest``: paired, +2 to +4 points of learners passing from all 10 test starts
    on CartPole, MountainCar and Acrobot, development seed 0, 256 learners each;
    docs/defaults_study/README.md); where trials cycle through the test starts
    (``paper``), the trials' payoffs already compare the FCSs on them (``payoff``)."""
    return "retest" if start == "random" else "payoff"


def discount(env) -> float:
    """``gamma = 1 - 1/H`` with the horizon ``H = clip(T/4, 10, 25)`` steps."""
    lo, hi = HORIZON_RANGE
    return 1.0 - 1.0 / min(hi, max(lo, env.max_steps / HORIZON_FRACTION))


def derived_numbers(env, params=None) -> dict[str, float]:
    """The learner numbers of :data:`DERIVED` for ``env`` (with its numbers ``params``,
    default ``env.params``), by the rules of this module's docstring."""
    params = env.params if params is None else params
    T = int(env.max_steps)
    gamma = discount(env)
    rewards, live = _probe(env, params)
    declared = getattr(env, "reward_range", None)
    if declared is not None:
        r_lo, r_hi = (float(x) for x in declared)
    else:
        seen = rewards[live]
        r_lo, r_hi = float(seen.min()), float(seen.max())
    reach = (1.0 - gamma ** T) / (1.0 - gamma)          # sum_{t<T} gamma^t
    bound = r_hi * reach if r_hi > 0 else r_hi          # r_hi <= 0: at best one step of it
    if unseen_bonus(r_lo, r_hi, rewards[live]):
        q_init = min(bound, r_hi)                       # one step of the bonus
    else:
        q_init = min(bound, best_return_to_go(rewards, live, gamma))
    q_max = max(Q_MAX_FLOOR, Q_GUARD * max(abs(r_lo), abs(r_hi)) * reach)
    return {"alpha": ALPHA, "gamma": gamma, "lambda_": LAMBDA, "epsilon": 0.0,
            "q_init": _significant(q_init, 3), "q_max": _significant(q_max, 3)}


def unseen_bonus(r_lo: float, r_hi: float, seen) -> bool:
    """The top of the declared reward range is a bonus random play never reaches:
    ``r_hi > 0`` and no probe step paid more than the middle of ``[r_lo, r_hi]``
    (MountainCarContinuous-v0: +100 at the flag, which random forces never reach, and
    at most -0.1 u^2 elsewhere). The probe's returns then show only the costs around
    the start, and an optimism capped by them (``q_init`` about 0 there) is no
    optimism at all: a learner that stands still earns as much. So ``q_init`` is one
    step of the bonus, ``r_hi``, instead (docs/continuous.md: 0.8% -> 98.0% of 256
    learners, development seed 100; 98.7% of 1000 on a fresh seed)."""
    return r_hi > 0 and float(np.max(seen, initial=-np.inf)) <= 0.5 * (r_lo + r_hi)


def best_return_to_go(rewards, live, gamma: float) -> float:
    """The largest discounted return-to-go (at ``gamma``) of any state visited in
    episodes of per-step ``rewards f32[E, T]`` (``live[e, t]``: step t was taken)."""
    g = np.zeros(rewards.shape[0])
    best = -np.inf
    for t in range(rewards.shape[1] - 1, -1, -1):
        g = np.where(live[:, t], rewards[:, t], 0.0) + gamma * g
        best = max(best, float(np.where(live[:, t], g, -np.inf).max()))
    return best


def _significant(x: float, digits: int) -> float:
    """``x`` to ``digits`` significant digits (so that the last bits of the probe's
    float32 arithmetic, which may differ between CPUs, do not reach the learners)."""
    if x == 0 or not math.isfinite(x):
        return float(x)
    return float(round(x, digits - 1 - math.floor(math.log10(abs(x)))))


def _probe(env, params):
    """(per-step rewards ``f64[E, T]``, ``live bool[E, T]``) of the probe episodes."""
    _, _, rewards, _, ended = probe_episodes(env, PROBE_EPISODES, 0, params)
    return rewards.astype(np.float64), ~ended
