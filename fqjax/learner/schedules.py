"""Exploration schedules over the protocol (``Config.explore``), from optax.

The rate a learner explores with (epsilon for egreedy, p_mut for the GA's
mutation in paper / xcs) is scaled in trial t by a factor that goes from 1 at the
first trial to ``params.explore_final`` at the first trial of the last block
(linearly, or along a half cosine), and stays there: with ``explore_final = 0`` the
last block's FCSs are the greedy ones. ``explore="constant"`` keeps the factor 1.
(With one block there is no decay to speak of: trial 0 runs at the full rate and
every later trial at ``explore_final``.)
"""
from __future__ import annotations

import optax

from fqjax.config import Config


def decay_trials(config: Config) -> int:
    """Trials over which the rate decays: to the start of the last block."""
    return max(1, config.num_trials - config.trials_per_block)


def explore_scale(t, params, config: Config):
    """The factor on the exploration rate in trial ``t`` (traced or int)."""
    if config.explore == "constant":
        return 1.0
    steps = decay_trials(config)
    if config.explore == "linear":
        schedule = optax.linear_schedule(1.0, params.explore_final, steps)
    else:
        schedule = optax.cosine_decay_schedule(1.0, steps, alpha=params.explore_final)
    return schedule(t)


def at_trial(params, t, config: Config):
    """``params`` with epsilon and p_mut scaled for trial ``t``."""
    if config.explore == "constant":
        return params
    scale = explore_scale(t, params, config)
    return params.replace(epsilon=params.epsilon * scale, p_mut=params.p_mut * scale)
