"""Environments for fqjax, brax-style. Importing this package registers
``chase_ball`` with brax, so ``brax.envs.get_environment("chase_ball")`` works.

This package never imports ``fqjax``: the environment stands alone.
(An unrelated PyPI package is also called ``envs``; this one ships with fqjax.)
"""
import contextlib as _contextlib
import io as _io
import sys as _sys

# brax imports mujoco's mjx, which prints "Failed to import warp" when the optional
# warp package is absent. Keep that one notice off the user's terminal.
_buf = _io.StringIO()
with _contextlib.redirect_stdout(_buf):
    import brax.envs as _brax_envs
for _line in _buf.getvalue().splitlines():
    if not _line.startswith(("Failed to import warp", "Failed to import mujoco_warp")):
        print(_line, file=_sys.stdout)

from envs.chase_ball import (  # noqa: E402
    COMMANDS,
    NOISE_SIZE,
    NUM_COMMANDS,
    OBS_NAMES,
    PAPER_POSES,
    RESET_NOISE_SIZE,
    ChaseBall,
    EnvParams,
    EnvState,
    command_index,
    command_velocities,
    payoff,
    random_pose,
    reset_to,
    step_command,
    step_velocity,
    wrap_angle,
)

_brax_envs.register_environment("chase_ball", ChaseBall)

__all__ = [
    "COMMANDS", "NOISE_SIZE", "NUM_COMMANDS", "OBS_NAMES", "PAPER_POSES", "RESET_NOISE_SIZE", "ChaseBall",
    "EnvParams", "EnvState", "command_index", "command_velocities", "payoff",
    "random_pose", "reset_to", "step_command", "step_velocity", "wrap_angle",
]
