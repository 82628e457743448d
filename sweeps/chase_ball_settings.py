"""The settings the gymnax tables of docs/gymnax.md's "with chase-ball's settings"
sections, and docs/speed.md's lockstep-vs-lanes tables, ran with: ``optimistic`` with
3 sets per input and chase-ball's recommended numbers (alpha 0.13, gamma 0.975, lambda
0.75, epsilon 0.025, q_init 0.75, q guard 100), the best FCS by trial payoff --
``fqjax.default_config`` /
``fqjax.default_params`` before they derived the task's own (commit b6e7aea and
earlier): the partitions of unbounded inputs from the probe's 2.5-97.5% quantiles, as
then. Other selection modes: their defaults, which did not change.

    from chase_ball_settings import settings      # a script in sweeps/
    config, params = settings(env, "optimistic")
"""
from __future__ import annotations

import fqjax
from fqjax.env.partitions import default_centers
from fqjax.env.registry import resolve


def settings(env, selection="optimistic", **config_kw):
    """(Config, Params) for ``env`` as the defaults were before the derived ones."""
    config_kw = {"best": "payoff", **config_kw}
    if "centers" not in config_kw:       # 3 sets per input by the partitions' own rule
        config_kw["centers"] = default_centers(resolve(env), 3)
    config = fqjax.default_config(env, selection=selection, **config_kw)
    params = fqjax.default_params(config, env)
    if selection == "optimistic":
        params = params.replace(**fqjax.make_env("chase_ball").recommended_params["optimistic"])
    return config, params
