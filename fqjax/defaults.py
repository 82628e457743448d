"""The defaults a task gets: :func:`default_config` and :func:`default_params`.

(Spec layer: builds on :mod:`fqjax.config`, the env registry and the partitions of
:mod:`fqjax.env.partitions`.)
"""
from __future__ import annotations

from fqjax.config import SELECTION_PARAMS, Config, Params
from fqjax.env.partitions import default_centers
from fqjax.env.registry import resolve


def default_config(env=None, sets_per_input=3, **overrides) -> Config:
    """A :class:`Config` for ``env`` (an env object or a name for ``fqjax.make_env``;
    default chase-ball): partitions from the env's observation ranges
    (:mod:`fqjax.env.partitions`), one action per env command, and the env's start schedule
    (``env.start`` if set, else ``env.default_start``: chase-ball's ``"paper"``,
    the test poses in turn; ``"random"`` for an env that names neither).
    ``overrides`` set any Config field (``centers=...`` replaces the partitions)."""
    env = resolve(env)
    start = getattr(env, "start", None) or getattr(env, "default_start", "random")
    kw = {"num_actions": len(env.command_names), "start": start}
    if "centers" not in overrides:
        kw["centers"] = default_centers(env, sets_per_input)
    kw.update(overrides)
    return Config(**kw)


def default_params(config: Config | None = None, env=None) -> Params:
    """The default (unbatched) params, with ``env``'s numbers (``env.params``) as
    ``params.env`` (chase-ball's when ``env`` is None; an env object, or a name for
    :func:`fqjax.make_env`).

    The learner numbers are :class:`Params`' defaults, except for a selection mode
    with defaults of its own (``SELECTION_PARAMS``: ``optimistic``'s, found by
    ``sweeps/best_search.py`` on chase-ball). ``f_init`` is 0.5 (= 0.5 eta at the
    default eta = 1; it does not follow eta).
    """
    own = SELECTION_PARAMS.get(config.selection, {}) if config is not None else {}
    return Params(**own, env=resolve(env).params)
