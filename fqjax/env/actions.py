"""Continuous actions: an env's action space and the learner's command points in it.

An env with continuous actions declares ``action_names`` (one name per action
dimension, e.g. ``("torque",)``) and ``action_bounds(params)`` (``(low, high)``
per dimension, finite), and its ``step`` takes an action ``f32[dims]`` instead of
a command index. The learner still chooses among K discrete commands per rule (the
GA, credit, traces and accuracy act on those picks as they do for any env); each
command is a point of the action space (``Config.actions``), and the env steps on
the chosen point, or with ``inference="blend"`` on the firing-strength-weighted mix
of the winners' points (Glorennec and Jouffe's FQL; docs/design.md, "Continuous
actions"). :func:`level_points` spreads the default points over the bounds.
"""
from __future__ import annotations

import itertools
import math

import numpy as np


def is_continuous(env) -> bool:
    """The env declares continuous actions (``env.action_bounds``)."""
    return hasattr(env, "action_bounds")


def action_bounds(env, params=None) -> tuple[tuple[float, float], ...]:
    """``env.action_bounds(params)`` (default ``env.params``), checked: one finite
    ``(low, high)`` with ``low < high`` per name of ``env.action_names``."""
    params = env.params if params is None else params
    try:
        bounds = tuple((float(lo), float(hi)) for lo, hi in env.action_bounds(params))
    except (TypeError, ValueError):
        raise ValueError(f"env.action_bounds(params) must give (low, high) per action "
                         f"dimension, got {env.action_bounds(params)!r}") from None
    names = tuple(env.action_names)
    if len(bounds) != len(names):
        raise ValueError(f"env.action_bounds gives {len(bounds)} ranges but env.action_names "
                         f"names {len(names)} dimensions {names!r}")
    for name, (lo, hi) in zip(names, bounds):
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"env.action_bounds for {name!r} must be finite with low < high, "
                             f"got {(lo, hi)!r}")
    return bounds


def level_points(bounds, levels) -> tuple[tuple[float, ...], ...]:
    """The grid of ``levels`` evenly spaced values per dimension over ``bounds``
    (both ends included; an int for every dimension or one per dimension), as
    command points in row-major order (the last dimension fastest); float32 values."""
    bounds = tuple(bounds)
    counts = (levels,) * len(bounds) if isinstance(levels, int) else tuple(levels)
    if len(counts) != len(bounds) or not all(
            isinstance(n, int) and not isinstance(n, bool) and n >= 2 for n in counts):
        raise ValueError(f"levels must be an int >= 2 per action dimension "
                         f"({len(bounds)}), got {levels!r}")
    axes = [[float(v) for v in np.linspace(lo, hi, n, dtype=np.float32)]
            for (lo, hi), n in zip(bounds, counts)]
    return tuple(tuple(p) for p in itertools.product(*axes))


def command_names(env, config=None) -> tuple[str, ...]:
    """The names of the learner's commands: the env's ``command_names``, or for a
    continuous env each point of ``config.actions`` as ``name=value`` pairs."""
    if not is_continuous(env):
        return tuple(env.command_names)
    if config is None or config.actions is None:
        raise ValueError(f"{type(env).__name__} has continuous actions: its commands are "
                         "Config.actions (fqjax.default_config(env) sets them)")
    names = tuple(env.action_names)
    return tuple(",".join(f"{n}={v:+.4g}" for n, v in zip(names, p)) for p in config.actions)


def check_points(env, config) -> None:
    """``config.actions`` fits ``env``: points for a continuous env, of its dimension
    count and within its bounds; none for an env of discrete commands."""
    if not is_continuous(env):
        if config.actions is not None:
            raise ValueError(f"Config.actions is for an env with continuous actions; "
                             f"{type(env).__name__} has discrete commands "
                             f"{tuple(env.command_names)}")
        return
    if config.actions is None:
        raise ValueError(f"{type(env).__name__} has continuous actions "
                         f"{tuple(env.action_names)}: Config.actions must give the commands' "
                         "points (fqjax.default_config(env) sets them)")
    bounds = action_bounds(env)
    if len(config.actions[0]) != len(bounds):
        raise ValueError(f"Config.actions' points have {len(config.actions[0])} values, but "
                         f"the env has {len(bounds)} action dimensions "
                         f"{tuple(env.action_names)}")
    for p in config.actions:
        for name, v, (lo, hi) in zip(env.action_names, p, bounds):
            if not lo <= v <= hi:
                raise ValueError(f"Config.actions point {p} is outside env.action_bounds: "
                                 f"{name}={v} not in [{lo}, {hi}]")
