"""Environments with continuous actions written for the tests from docs/environments.md
("Continuous actions") alone: a cart to dock at the origin (fine actuation: a cost every
step, no terminal state, success = held tightly at the set-point)."""
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct


@struct.dataclass
class DockParams:
    dt: float = 0.1          # s per step
    max_thrust: float = 1.0  # |thrust| <= max_thrust (m/s^2)
    tolerance: float = 0.05  # docked: |x| and |v| below this
    hold: int = 20           # ... for each of the trial's last `hold` steps


@struct.dataclass
class DockState:
    x: jax.Array
    v: jax.Array
    held: jax.Array   # i32[] steps docked up to now
    cost: jax.Array   # f32[] sum of |x| so far
    u: jax.Array      # f32[] the last thrust applied
    t: jax.Array


class Dock:
    """A cart on a rail must dock at x = 0 and stay there: inputs position (m) and
    speed (m/s), one thrust action in [-max_thrust, max_thrust] (a double integrator),
    reward -|x| every step, no terminal state, 200 steps; success = docked (|x| and
    |v| under the tolerance) at each of the last 20 steps; payoff half 1 - mean |x| /
    1.5, half the share of those 20 steps docked."""

    name = "dock"
    obs_names = ("position", "speed")
    action_names = ("thrust",)
    max_steps = 200
    num_test_starts = 4
    params = DockParams()
    reward_range = (-1.5, 0.0)

    def obs_bounds(self, params):
        return ((-1.0, 1.0), (-1.0, 1.0))

    def action_bounds(self, params):
        return ((-float(params.max_thrust), float(params.max_thrust)),)

    def check_params(self, params):
        if np.any(np.asarray(params.dt) <= 0):
            raise ValueError(f"params.env.dt = {params.dt!r} must be > 0")

    def random_start(self, key, params):
        return jax.random.uniform(key, (2,), minval=jnp.array([-1.0, -0.3]),
                                  maxval=jnp.array([1.0, 0.3]))

    def test_start(self, index, key, params):
        starts = jnp.array([[-0.9, 0.0], [0.9, 0.0], [-0.5, 0.3], [0.6, -0.3]])
        return starts[index]

    def reset(self, start, key, noise, params):
        x, v = start[0], start[1]
        state = DockState(x=x, v=v, held=jnp.zeros((), jnp.int32),
                          cost=jnp.zeros((), jnp.float32), u=jnp.zeros((), jnp.float32),
                          t=jnp.zeros((), jnp.int32))
        return state, jnp.stack([x, v])

    def step(self, state, action, key, noise, params):
        u = jnp.clip(action[0], -params.max_thrust, params.max_thrust)
        v = jnp.clip(state.v + u * params.dt, -1.5, 1.5)
        x = jnp.clip(state.x + v * params.dt, -1.5, 1.5)
        docked = (jnp.abs(x) < params.tolerance) & (jnp.abs(v) < params.tolerance)
        new = DockState(x=x, v=v, held=jnp.where(docked, state.held + 1, 0),
                        cost=state.cost + jnp.abs(x), u=u, t=state.t + 1)
        return new, jnp.stack([x, v]), -jnp.abs(x), jnp.zeros((), bool)

    def payoff(self, state, params):
        """Half for a small mean |x| over the trial, half for the docked steps at its end."""
        near = 1.0 - state.cost / (1.5 * jnp.maximum(state.t, 1))
        return jnp.clip(0.5 * near + 0.5 * jnp.minimum(state.held / params.hold, 1.0), 0.0, 1.0)

    def success(self, state, params):
        return state.held >= params.hold
