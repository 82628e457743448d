"""Environments for fqjax (import name ``fqjax_envs``; the folder is ``envs/``).

- ``chase_ball``: the paper's soccer-robot task, a brax ``Env`` that is also an
  fqjax environment. Importing this package registers it with brax, so
  ``brax.envs.get_environment("chase_ball")`` works.
- ``gymnax_env.GymnaxEnv``: any gymnax task with discrete actions, adapted to the
  fqjax environment protocol (imported on first use; needs gymnax);
  ``gymnax_continuous.GymnaxContinuousEnv`` the same for tasks with continuous
  actions (Pendulum-v1, MountainCarContinuous-v0).

This package never imports ``fqjax``: the environments stand alone, and fqjax
calls them through its protocol (``fqjax.env.Environment``).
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

from .chase_ball import (  # noqa: E402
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


def __getattr__(name):
    if name == "GymnaxEnv":
        from .gymnax_env import GymnaxEnv
        return GymnaxEnv
    if name == "GymnaxContinuousEnv":
        from .gymnax_continuous import GymnaxContinuousEnv
        return GymnaxContinuousEnv
    raise AttributeError(f"module 'fqjax_envs' has no attribute {name!r}")


__all__ = [
    "COMMANDS", "NOISE_SIZE", "NUM_COMMANDS", "OBS_NAMES", "PAPER_POSES", "RESET_NOISE_SIZE",
    "ChaseBall", "EnvParams", "EnvState", "GymnaxContinuousEnv", "GymnaxEnv", "command_index", "command_velocities",
    "payoff", "random_pose", "reset_to", "step_command", "step_velocity", "wrap_angle",
]
