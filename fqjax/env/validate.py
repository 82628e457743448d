"""A :class:`fqjax.Params` checked against an environment given by name or object:
:func:`validate_params` (the public ``fqjax.validate_params``).

The checks themselves are :mod:`fqjax.config`'s (:func:`~fqjax.config.check_learner_params`,
:func:`~fqjax.config.check_env_params`); what this adds is the env, resolved here
(:func:`fqjax.env.registry.resolve`: default chase-ball), so that the config layer
below never reaches up for one.
"""
from __future__ import annotations

from fqjax.config import Params, check_env_params, check_learner_params
from fqjax.env.registry import resolve


def validate_params(params: Params, num_learners: int | None = None, env=None) -> dict[str, bool]:
    """Checks every leaf on the host, before anything compiles; returns {path: batched?}.

    A leaf is a scalar (shared by all learners) or has shape ``(num_learners,)``.
    Learner fields are checked against their ranges; every environment leaf must be
    a finite number, or a bool where ``env``'s default is a bool (a number is never
    read as a bool, nor a bool as a number), and then passes ``env.check_params``
    (``env``: the environment, an object or a name for ``fqjax.make_env``, default
    chase-ball; ``params.env = None`` means ``env.params``; with neither ``env`` nor
    ``params.env`` given, only the learner fields are checked). Raises
    ValueError/TypeError naming the field and the value.
    """
    batched = check_learner_params(params, num_learners)
    if env is None and params.env is None:
        return batched
    return {**batched, **check_env_params(params, num_learners, resolve(env))}
