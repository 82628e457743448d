"""The settings the gymnax tables of docs/gymnax.md's "with chase-ball's settings"
sections, and docs/speed.md's lockstep-vs-lanes tables, ran with: ``optimistic`` with
3 sets per input and chase-ball's recommended numbers (alpha 0.13, gamma 0.975, lambda
0.75, epsilon 0.025, q_init 0.75, q guard 100), the best FCS by trial payoff --
``fqjax.default_config`` / ``fqjax.default_params`` before they derived the task's own
(commit b6e7aea and earlier): the partitions of unbounded inputs from the probe's
2.5-97.5% quantiles, as then (the rule the other selection modes still follow). Other
selection modes: their defaults, which did not change.

    from chase_ball_settings import settings      # a script in sweeps/, shared by
    config, params = settings(env, "optimistic")  # best_search, gymnax_study, lanes_speed

    python sweeps/chase_ball_settings.py --env CartPole-v1 --out runs/settings   # JSON
"""
from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import fqjax

#: Sets per input of the settings, on every input.
SETS = 3


def settings(env, selection="optimistic", **config_kw):
    """(Config, Params) for ``env`` as the defaults were before the derived ones;
    ``config_kw``: Config fields (e.g. ``blocks``) over them."""
    config_kw = {"best": "payoff", **config_kw}
    if "centers" not in config_kw:      # 3 sets per input by the 2.5-97.5% quantile rule
        config_kw["centers"] = fqjax.default_config(env, SETS, selection="egreedy").centers
    config = fqjax.default_config(env, selection=selection, **config_kw)
    params = fqjax.default_params(config, env)
    if selection == "optimistic":
        params = params.replace(**fqjax.make_env("chase_ball").recommended_params["optimistic"])
    return config, params


def describe(env, selection):
    """The settings as JSON-ready data: the Config's fields and the learner numbers."""
    config, params = settings(env, selection)
    numbers = {f.name: float(getattr(params, f.name)) for f in dataclasses.fields(params)
               if f.name != "env"}
    return {"env": env, "selection": selection, "config": dataclasses.asdict(config),
            "params": numbers}


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--env", default="CartPole-v1", help="a task name (fqjax.make_env)")
    ap.add_argument("--selection", default="optimistic", choices=list(fqjax.MODES["selection"]))
    ap.add_argument("--out", default=None, help="write OUT/chase_ball_settings.json too")
    ap.add_argument("--tiny", action="store_true",
                    help="the test's run (tests/test_sweeps.py): chase-ball's settings")
    args = ap.parse_args(argv)
    if args.tiny:
        ap.set_defaults(env="chase_ball")
        args = ap.parse_args(argv)
    return args


def main(argv=None):
    args = parse_args(argv)
    text = describe(args.env, args.selection)
    print(text)
    if args.out:
        fqjax.write_json(Path(args.out) / "chase_ball_settings.json", text)


if __name__ == "__main__":
    main()
