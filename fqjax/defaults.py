"""The defaults a task gets from its declared facts: :func:`derived_config` and
:func:`default_params`.

:func:`derived_config` is the Config the env's facts give, without training
anything: the public ``fqjax.default_config`` (:func:`fqjax.studies.resolution.default_config`)
is it, with the ``optimistic`` grid measured against the next coarser one by a
small training run (the resolution pilot) where the budget rule has a choice;
``fqjax.default_config(..., pilot=False)`` is it exactly.

For ``selection="optimistic"`` both derive what depends on the task from the env's
declared facts (:mod:`fqjax.env.derived`: the partition resolution, the discount,
the optimism, the q guard), so that the mode learns at its defaults on a task
nobody tuned it on; an env's own recommendations (``env.default_centers``,
``env.recommended_params``) come first. The other modes keep 3 sets per input and
:class:`Params`' defaults.

(Defaults layer, above :mod:`fqjax.config` and :mod:`fqjax.env`: builds on the
Config, the env registry and :mod:`fqjax.env.partitions` / :mod:`fqjax.env.derived`;
trains nothing.)
"""
from __future__ import annotations

import dataclasses

from fqjax.config import Config, Params
from fqjax.env import actions
from fqjax.env.derived import (DERIVED, derived_best, derived_levels, derived_numbers,
                                derived_quantiles, derived_sets)
from fqjax.env.partitions import PROBE_QUANTILES, default_centers
from fqjax.env.registry import resolve

_CONFIG_DEFAULTS = {f.name: f.default for f in dataclasses.fields(Config)}


def derived_config(env=None, sets_per_input=None, **overrides) -> Config:
    """The :class:`Config` ``env``'s declared facts give, trained for nothing (``env``:
    an env object or a name for ``fqjax.make_env``, default chase-ball; what
    ``fqjax.default_config(..., pilot=False)`` gives): partitions from the env's
    observation ranges (:mod:`fqjax.env.partitions`), one action per env command (for an
    env with continuous actions: 3 levels per action dimension over its bounds as the
    commands' points, ``fqjax.env.derived.derived_levels``, and ``inference="blend"``),
    and the env's start schedule
    (``env.start`` if set, else ``env.default_start``: chase-ball's ``"paper"``,
    the test poses in turn; ``"random"`` for an env that names neither).

    ``sets_per_input`` (an int, or one per input): unset, the env's own partitions
    where it recommends them (``env.default_centers``, chase-ball's); else, for
    ``selection="optimistic"``, the count derived from the inputs, the commands and
    the trial budget (``fqjax.env.derived.derived_sets``: CartPole 3 per input,
    MountainCar 6, Acrobot 2), and 3 for the other modes; ``optimistic`` bounds an
    unbounded input by the probe's 25-75% quantiles where random play fails fast
    (``fqjax.env.derived.derived_quantiles``: CartPole's velocities), else by
    2.5-97.5% as the other modes do. For ``optimistic`` the best
    FCS of the last block is picked by re-test where trials start at random
    (``fqjax.env.derived.derived_best``; chase-ball's paper schedule keeps the payoff
    pick). ``overrides`` set any Config field (``centers=...`` replaces the
    partitions)."""
    env = resolve(env)
    start = getattr(env, "start", None) or getattr(env, "default_start", "random")
    kw = {"start": start}
    if actions.is_continuous(env):
        points = overrides.get("actions") or actions.level_points(actions.action_bounds(env),
                                                                  derived_levels(env))
        kw.update(actions=points, num_actions=len(points), inference="blend")
    else:
        kw["num_actions"] = len(env.command_names)
    optimistic = overrides.get("selection", _CONFIG_DEFAULTS["selection"]) == "optimistic"
    if optimistic:
        kw["best"] = derived_best(overrides.get("start", start))
    if "centers" not in overrides:
        if sets_per_input is None:
            sets_per_input = _default_sets(env, overrides, optimistic, kw["num_actions"])
        # optimistic: an unbounded input's range by the derived quantiles, asked for
        # lazily (a bad count is named before the probe runs)
        quantiles = (lambda: derived_quantiles(env)) if optimistic else PROBE_QUANTILES
        kw["centers"] = default_centers(env, sets_per_input, quantiles=quantiles)
    elif sets_per_input is not None:
        raise ValueError("give centers or sets_per_input, not both")
    kw.update(overrides)
    return Config(**kw)


def _default_sets(env, overrides, optimistic, num_commands):
    """The sets per input :func:`derived_config` uses when none are given (for an env
    of ``num_commands`` commands)."""
    own = getattr(env, "default_centers", None)
    if own is not None:
        return tuple(len(c) for c in own)
    if not optimistic:
        return 3
    trials = (overrides.get("blocks", _CONFIG_DEFAULTS["blocks"])
              * overrides.get("trials_per_block", _CONFIG_DEFAULTS["trials_per_block"]))
    if not isinstance(trials, int) or isinstance(trials, bool) or trials < 1:
        return 3                            # Config(...) names the bad blocks / trials
    return derived_sets(env, trials, num_commands)


def default_params(config: Config | None = None, env=None) -> Params:
    """The default (unbatched) params, with ``env``'s numbers (``env.params``) as
    ``params.env`` (chase-ball's when ``env`` is None; an env object, or a name for
    :func:`fqjax.make_env`).

    The learner numbers are :class:`Params`' defaults, except for
    ``config.selection == "optimistic"``: its numbers (alpha, gamma, lambda_,
    epsilon, q_init, q_max) are derived from the env's facts
    (``fqjax.env.derived.derived_numbers``: the discount from the trial length,
    q_init from the reward range and what random commands reach, epsilon 0). An
    env's ``recommended_params[config.selection]`` (a dict of Params fields) goes
    on top: chase-ball recommends ``optimistic``'s numbers found by
    ``sweeps/best_search.py`` (alpha 0.13, gamma 0.975, lambda 0.75, epsilon 0.025
    decaying to 1% of it, q_init 0.75). The numbers are derived together, once: a
    number changed afterwards (``params.replace(gamma=0.99)``, ``--set gamma=0.99``)
    does not re-derive the others (q_init stays the one for the derived gamma).
    ``f_init`` is 0.5 (= 0.5 eta at the default eta = 1; it does not follow eta).
    """
    env = resolve(env)
    kw = {}
    if config is not None:
        own = dict((getattr(env, "recommended_params", None) or {}).get(config.selection, {}))
        if config.selection == "optimistic" and not set(DERIVED) <= set(own):
            kw.update(derived_numbers(env))
        kw.update(own)
    return Params(**kw, env=env.params)
