"""Any gymnax task with continuous actions (a ``Box`` space) as an fqjax environment
with continuous actions (``action_names``, ``action_bounds``; the protocol of
``fqjax.env.Environment``), through gymnax itself.

Spec sheet (what differs from ``GymnaxEnv``'s, which holds for the rest)
-----------------------------------------------------------------------
Actions      gymnax's ``Box`` action space: one action dimension per element, named
             per task (table ``TASKS``) or ``action_0 ...``; its bounds are
             ``action_bounds``. ``step`` takes ``f32[dims]`` (the learner's command
             point, or the blend of its winners' points).
Payoff       from the trial's return R, ``clip((R - R_lo) / (R_hi - R_lo), 0, 1)``.
             By default ``[R_lo, R_hi] = [T r_lo, T r_hi]`` from the per-step reward
             range, as ``GymnaxEnv`` does; a task whose reward is a one-off bonus
             declares its return range instead.
             Pendulum-v1: r in [-16.27, 0] per step (the cost
             ``theta^2 + 0.1 theta_dot^2 + 0.001 u^2`` at its largest), so payoff
             ``1 + R / (200 x 16.27)``.
             MountainCarContinuous-v0: ``-0.1 u^2`` per step and +100 on reaching
             the flag: ``[R_lo, R_hi] = [-0.1 T, 100]``; every trial that reaches the
             flag pays more than 0.5 and every one that does not at most 0.5.
Success      ``"terminal"``, ``"survive"`` or a return threshold as for ``GymnaxEnv``,
             or ``"hold"``: the task's goal condition (``TASKS``' ``goal``) held at
             each of the last ``hold_fraction`` (default a quarter) of the trial's
             ``T`` steps. Pendulum-v1: ``"hold"``, the pole within 0.3 rad of
             upright (``|theta| <= 0.3``, theta wrapped to [-pi, pi)) at each of the
             last 50 of its 200 steps. MountainCarContinuous-v0: ``"terminal"``,
             reached the flag (position >= 0.45) within its 999 steps.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from .gymnax_env import GymnaxEnv, GymnaxState, _strong

#: The pole counts as upright within this angle (rad) of the top (Pendulum-v1).
UPRIGHT = 0.3


def _pendulum_upright(state):
    theta = jnp.mod(state.theta + jnp.pi, 2 * jnp.pi) - jnp.pi
    return jnp.abs(theta) <= UPRIGHT


#: Per-task facts of the continuous tasks (as ``gymnax_env.TASKS``).
TASKS = {
    "Pendulum-v1": dict(
        obs_names=("cos_theta", "sin_theta", "theta_dot"), action_names=("torque",),
        reward_range=(-(math.pi ** 2 + 0.1 * 8.0 ** 2 + 0.001 * 2.0 ** 2), 0.0),
        success="hold", goal=_pendulum_upright),
    "MountainCarContinuous-v0": dict(
        obs_names=("position", "velocity"), action_names=("force",),
        reward_range=(-0.1, 100.0), return_range=lambda t: (-0.1 * t, 100.0),
        success="terminal"),
}
SUCCESS = ("terminal", "survive", "hold")


@struct.dataclass
class HoldState(GymnaxState):
    """``GymnaxState`` plus the steps the goal condition has held, up to now."""

    held: jax.Array = None   # i32[]


class GymnaxContinuousEnv(GymnaxEnv):
    """A gymnax task with continuous actions (see the module docstring).

    Args: as ``GymnaxEnv``'s, and ``hold_fraction`` (success ``"hold"``: the share of
    the trial's last steps the goal must hold for, default 0.25).
    """

    _TASKS = TASKS

    def __init__(self, name: str, max_steps: int | None = None, num_test_starts: int = 10,
                 reward_range=None, success=None, hold_fraction: float = 0.25,
                 **make_kwargs):
        facts = TASKS.get(name, {})
        super().__init__(name, max_steps, num_test_starts, reward_range,
                         facts.get("success", "terminal") if success is None else success,
                         _continuous=True, **make_kwargs)
        self._given["success"] = success
        space = self._gym.action_space(self.params)
        n = int(np.prod(space.shape or (1,)))
        self._shape = tuple(space.shape)
        names = facts.get("action_names", ())
        self.action_names = tuple(names) if len(names) == n else tuple(
            f"action_{i}" for i in range(n))
        if not (isinstance(hold_fraction, (int, float)) and not isinstance(hold_fraction, bool)
                and 0 < hold_fraction <= 1):
            raise ValueError(f"hold_fraction must be in (0, 1], got {hold_fraction!r}")
        self.hold_fraction = float(hold_fraction)
        self.hold_steps = max(1, math.ceil(self.hold_fraction * self.max_steps))
        if self.success_rule == "hold" and "goal" not in facts:
            raise ValueError(f"success='hold' needs a goal condition; {name} has none in "
                             f"fqjax_envs.gymnax_continuous.TASKS")
        self._goal = facts.get("goal")
        given = facts.get("return_range")
        t = float(self.max_steps)
        lo, hi = self.reward_range
        self.return_range = given(t) if given is not None else (t * lo, t * hi)

    @property
    def spec(self) -> dict:
        out = super().spec
        return out if self.hold_fraction == 0.25 else {**out, "hold_fraction": self.hold_fraction}

    def _key(self):
        return super()._key() + (self.hold_fraction,)

    def __eq__(self, other):
        return isinstance(other, GymnaxContinuousEnv) and self._key() == other._key()

    __hash__ = GymnaxEnv.__hash__

    def __repr__(self):
        return f"GymnaxContinuousEnv({self.name!r}, max_steps={self.max_steps})"

    def _random_action(self, key):
        """A uniformly random action within the bounds (the reward range's estimate)."""
        lo, hi = (np.asarray(b, np.float32) for b in zip(*self.action_bounds(self.params)))
        shape = tuple(self._gym.action_space(self.params).shape)
        return jax.random.uniform(key, lo.shape, jnp.float32, lo, hi).reshape(shape)

    # -- the fqjax environment protocol --------------------------------------------

    def action_bounds(self, params):
        """gymnax's declared action bounds, per dimension."""
        space = self._gym.action_space(params)
        low = np.broadcast_to(np.asarray(space.low, np.float64), space.shape or (1,)).ravel()
        high = np.broadcast_to(np.asarray(space.high, np.float64), space.shape or (1,)).ravel()
        return tuple((float(a), float(b)) for a, b in zip(low, high))

    def reset(self, start, key, noise, params):
        state, obs = super().reset(start, key, noise, params)
        return HoldState(**vars(state), held=jnp.zeros((), jnp.int32)), obs

    def step(self, state: HoldState, action, key, noise, params):
        del noise
        action = jnp.asarray(action, jnp.float32).reshape(self._shape)
        obs, env_state, reward, terminated, _ = self._gym.step_env(key, state.env, action,
                                                                   params)
        reward = jnp.asarray(reward, jnp.float32).reshape(())
        terminal = jnp.asarray(terminated, bool).reshape(())
        held = state.held
        if self._goal is not None:
            held = jnp.where(self._goal(env_state), held + 1, 0)
        new = HoldState(env=_strong(env_state), ret=state.ret + reward, t=state.t + 1,
                        terminal=terminal, held=held)
        return new, jnp.asarray(obs, jnp.float32).reshape(-1), reward, terminal

    def payoff(self, state: HoldState, params):
        lo, hi = self.return_range
        return jnp.clip((state.ret - jnp.float32(lo)) / jnp.float32(hi - lo), 0.0, 1.0)

    def success(self, state: HoldState, params):
        if self.success_rule == "hold":
            return (state.t >= self.max_steps) & (state.held >= self.hold_steps)
        return super().success(state, params)
