"""``fqjax.rollout``: a greedy test run of learner i of a Result, or of any FCS."""
from __future__ import annotations

import jax
import numpy as np

from fqjax import keys
from fqjax.env.registry import resolve
from fqjax.learner.rollout import Rollout, rollout_fcs
from fqjax.results.result import Result


def test_key(result: Result, i: int, run: int):
    """The key of learner ``i``'s greedy-test run ``run`` (as ``fqjax.evaluate``)."""
    return keys.test_key(result.learner_key(i), run)


def rollout(env, fcs=None, start=None, *, key=None, params=None, config=None,
            index: int = 0) -> Rollout:
    """Greedy test of one FCS, noise on: the steps, states and commands of one run.

    ``rollout(result, i)``: learner ``i`` of a :class:`fqjax.Result` (its best FCS,
    env, config and params), from test start ``index`` with the key of the learner's
    greedy-test run ``index`` (as ``fqjax.evaluate``), unless given.
    ``rollout(env, fcs, start)``: FCS ``fcs`` (winners i32[rules]) of ``env`` from
    ``start`` (a start state, e.g. a chase-ball pose ``(x cm, y cm, rad)``; None: the
    env's test start ``index``), with ``params`` and ``config`` defaulting to the
    env's (:func:`fqjax.default_params`, :func:`fqjax.defaults.derived_config`) and ``key`` to
    ``PRNGKey(0)``.
    """
    if isinstance(env, Result):
        result, i = env, fcs
        if not isinstance(i, (int, np.integer)) or isinstance(i, bool) \
                or not 0 <= i < result.num_learners:
            raise ValueError(f"rollout(result, i): i must be a learner index in "
                             f"[0, {result.num_learners}), got {i!r}")
        env, fcs, config = resolve(result.env), result.best_fcs[i], result.config
        params = jax.tree.map(lambda x: np.asarray(x)[i], result.params) if params is None \
            else params
        key = test_key(result, i, index) if key is None else key
    return rollout_fcs(env, fcs, start, key=key, params=params, config=config, index=index)
