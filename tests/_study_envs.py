"""The user envs of the defaults study (docs/defaults_study/README.md): ``Park``, a
double integrator that must stop at the origin, and ``Swing``, a pendulum too weak to
lift itself that must be swung up. Written for that study (the retired
``sweeps/defaults_study.py``, 0.3.0) through the env protocol alone and tuned on by
nobody; tests/test_resolution.py checks the resolution pilot on them.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct


class _GoalTask:
    """What the study's goal-reaching user envs share: tests from random starts, and a
    payoff of 1 - t / 2T once the goal (the terminal) is reached, 0 otherwise."""

    def check_params(self, params):
        pass

    def test_start(self, index, key, params):
        return self.random_start(key, params)

    def payoff(self, state, params):
        return jnp.where(state.done, 1.0 - 0.5 * state.t / self.max_steps, 0.0)

    def success(self, state, params):
        return state.done


@struct.dataclass
class ParkParams:
    accel: float = 1.0       # |acceleration| of PUSH_BACK / PUSH_FORWARD
    dt: float = 0.05         # seconds per step
    noise: float = 0.1       # std of the acceleration noise (fraction of accel)
    tolerance: float = 0.1   # |x| and |v| / 2 below this: parked (terminal, success)


@struct.dataclass
class ParkState:
    x: jax.Array
    v: jax.Array
    t: jax.Array
    done: jax.Array


class Park(_GoalTask):
    """A double integrator (a cart with a throttle) must stop at the origin: inputs
    position and velocity, commands PUSH_BACK / COAST / PUSH_FORWARD; reward -1 per
    step (no reward range declared), terminal (a success) once |x| < tolerance and
    |v| < 2 tolerance; random starts at rest, x in [-1, 1] (tests: 10 of them)."""

    name = "park"
    obs_names = ("position", "velocity")
    command_names = ("PUSH_BACK", "COAST", "PUSH_FORWARD")
    max_steps = 200
    num_test_starts = 10
    params = ParkParams()

    def obs_bounds(self, params):
        return ((-1.5, 1.5), (-float("inf"), float("inf")))

    def random_start(self, key, params):
        x = jax.random.uniform(key, (), minval=0.3, maxval=1.0)
        return jnp.where(jax.random.bernoulli(jax.random.fold_in(key, 1)), x, -x)

    def reset(self, start, key, noise, params):
        z = jnp.zeros((), jnp.float32)
        state = ParkState(x=jnp.asarray(start, jnp.float32), v=z, t=jnp.zeros((), jnp.int32),
                          done=jnp.zeros((), bool))
        return state, jnp.stack([state.x, state.v])

    def step(self, state, command, key, noise, params):
        a = (jnp.asarray(command, jnp.float32) - 1.0) * params.accel
        a = a + params.noise * params.accel * jax.random.normal(key)
        v = jnp.clip(state.v + a * params.dt, -2.0, 2.0)
        x = jnp.clip(state.x + v * params.dt, -1.5, 1.5)
        v = jnp.where(jnp.abs(x) >= 1.5, 0.0, v)          # the walls stop it
        done = (jnp.abs(x) < params.tolerance) & (jnp.abs(v) < 2 * params.tolerance)
        new = ParkState(x=x, v=v, t=state.t + 1, done=done)
        return new, jnp.stack([x, v]), jnp.float32(-1.0), done


# The swing-up was written to test a resolution rule (docs/defaults_study/README.md,
# "Resolution").

@struct.dataclass
class SwingParams:
    torque: float = 2.0      # |angular acceleration| of PUSH_LEFT / PUSH_RIGHT (gravity's is 10)
    dt: float = 0.05         # seconds per step
    friction: float = 0.1    # angular velocity damping per second
    noise: float = 0.1       # std of the torque noise (fraction of torque)
    top: float = 0.85        # |angle| above top x pi: swung up (terminal, success)


@struct.dataclass
class SwingState:
    theta: jax.Array
    omega: jax.Array
    t: jax.Array
    done: jax.Array


class Swing(_GoalTask):
    """A pendulum too weak to lift itself must be swung up: inputs angle from the
    bottom (wrapped to [-pi, pi]) and angular velocity, commands PUSH_LEFT / COAST /
    PUSH_RIGHT; reward -1 per step (no reward range declared), terminal (a success)
    once |angle| > top x pi; random starts near the bottom at rest (tests: 10 of
    them). The pump takes several swings, like MountainCar's."""

    name = "swing"
    obs_names = ("angle", "angular_velocity")
    command_names = ("PUSH_LEFT", "COAST", "PUSH_RIGHT")
    max_steps = 300
    num_test_starts = 10
    params = SwingParams()

    def obs_bounds(self, params):
        return ((-math.pi, math.pi), (-8.0, 8.0))

    def random_start(self, key, params):
        return jax.random.uniform(key, (), minval=-0.2, maxval=0.2)

    def reset(self, start, key, noise, params):
        z = jnp.zeros((), jnp.float32)
        state = SwingState(theta=jnp.asarray(start, jnp.float32), omega=z,
                           t=jnp.zeros((), jnp.int32), done=jnp.zeros((), bool))
        return state, jnp.stack([state.theta, state.omega])

    def step(self, state, command, key, noise, params):
        u = (jnp.asarray(command, jnp.float32) - 1.0) * params.torque
        u = u + params.noise * params.torque * jax.random.normal(key)
        acc = -10.0 * jnp.sin(state.theta) + u - params.friction * state.omega
        omega = jnp.clip(state.omega + acc * params.dt, -8.0, 8.0)
        theta = jnp.mod(state.theta + omega * params.dt + jnp.pi, 2 * jnp.pi) - jnp.pi
        done = jnp.abs(theta) > params.top * jnp.pi
        new = SwingState(theta=theta, omega=omega, t=state.t + 1, done=done)
        return new, jnp.stack([theta, omega]), jnp.float32(-1.0), done
