"""brax's control environments as fqjax environments with continuous actions (the
protocol of ``fqjax.env.Environment``), through brax itself.

Spec sheet
----------
Tasks        ``inverted_pendulum`` (brax's cart-pole: a cart on a rail of +-1 m, a pole
             on a hinge, one motor on the cart). ``inverted_double_pendulum`` is not
             adapted yet: its 8 inputs (the cart's position, the sines and cosines of
             both hinges, three velocities) give a full rule grid of at least
             2^8 = 256 rules, 768 rule-command pairs at 3 levels, where the budget rule
             of fqjax's defaults offers about 120 over the paper's 300 trials; it has
             not been measured.
Inputs       brax's observation: cart position (m), pole angle (rad), cart velocity
             (m/s), pole angular velocity (rad/s). Declared bounds: the rail's +-1 m
             and the failure angle's +-0.2 rad; the velocities are unbounded (fqjax
             takes their range from random play).
Action       brax's one action in [-1, 1] (its motor's force, scaled by brax to its
             control range).
Start        brax's own ``reset``: every coordinate uniform in +-0.01 around upright,
             from the trial's key (training trials and the greedy test's runs alike).
Step         brax's ``step`` (backend ``generalized``, two physics substeps of
             0.02 s); reward 1 per step; terminal when |pole angle| > 0.2 rad; the
             time limit ``max_steps`` (1000, brax's episode length) is a truncation.
Payoff       steps survived / ``max_steps``.
Success      balanced for all ``max_steps`` steps.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

#: Per-task facts.
TASKS = {
    "inverted_pendulum": dict(
        obs_names=("cart_position", "pole_angle", "cart_velocity", "pole_velocity"),
        obs_bounds=((-1.0, 1.0), (-0.2, 0.2), (-float("inf"), float("inf")),
                    (-float("inf"), float("inf"))),
        action_names=("force",)),
}


@struct.dataclass
class BraxParams:
    """No numbers of its own: brax's systems are fixed at construction."""


@struct.dataclass
class BraxControlState:
    brax: object          # brax's State
    t: jax.Array          # i32[] steps taken
    terminal: jax.Array   # bool[]


class BraxControlEnv:
    """A brax control task (see the module docstring).

    Args:
      name: a task of ``TASKS`` (``"inverted_pendulum"``).
      max_steps: the trial length (1000).
      num_test_starts: greedy-test runs per FCS, each from brax's random reset (10).
      backend: brax's physics backend (``"generalized"``).
    """

    batched = False
    absorbing = False
    noise_size = 0
    reset_noise_size = 0
    reward_range = (0.0, 1.0)

    def __init__(self, name: str = "inverted_pendulum", max_steps: int = 1000,
                 num_test_starts: int = 10, backend: str = "generalized"):
        if name not in TASKS:
            raise ValueError(f"brax task {name!r} is not adapted; adapted: {sorted(TASKS)}")
        for attr, value in (("max_steps", max_steps), ("num_test_starts", num_test_starts)):
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{attr} must be a positive int, got {value!r}")
        import warnings

        from brax import envs
        self.name = name
        with warnings.catch_warnings():      # brax's notice that MJX is maintained instead
            warnings.filterwarnings("ignore", message="Brax System, piplines and environments")
            self._brax = envs.get_environment(name, backend=backend)
        self.max_steps = max_steps
        self.num_test_starts = num_test_starts
        self.backend = backend
        facts = TASKS[name]
        self.obs_names = facts["obs_names"]
        self.action_names = facts["action_names"]
        self._obs_bounds = facts["obs_bounds"]
        self.params = BraxParams()

    @property
    def spec(self) -> dict:
        return {"name": self.name, "max_steps": self.max_steps,
                "num_test_starts": self.num_test_starts, "backend": self.backend}

    def _key(self):
        return (self.name, self.max_steps, self.num_test_starts, self.backend)

    def __hash__(self):
        return hash(self._key())

    def __eq__(self, other):
        return isinstance(other, BraxControlEnv) and self._key() == other._key()

    def __repr__(self):
        return f"BraxControlEnv({self.name!r}, max_steps={self.max_steps})"

    # -- the fqjax environment protocol --------------------------------------------

    def obs_bounds(self, params):
        return self._obs_bounds

    def action_bounds(self, params):
        return ((-1.0, 1.0),) * len(self.action_names)

    def check_params(self, params) -> None:
        pass

    def random_start(self, key, params):
        """The start is brax's reset key (brax draws the state from it)."""
        return jnp.asarray(key, jnp.uint32)

    def test_start(self, index, key, params):
        del index
        return self.random_start(key, params)

    def reset(self, start, key, noise, params):
        del key, noise
        state = self._brax.reset(jax.random.wrap_key_data(start))
        return (BraxControlState(brax=state, t=jnp.zeros((), jnp.int32),
                                 terminal=jnp.zeros((), bool)),
                jnp.asarray(state.obs, jnp.float32))

    def step(self, state: BraxControlState, action, key, noise, params):
        del key, noise
        new = self._brax.step(state.brax, jnp.asarray(action, jnp.float32))
        terminal = new.done > 0
        return (BraxControlState(brax=new, t=state.t + 1, terminal=terminal),
                jnp.asarray(new.obs, jnp.float32), jnp.asarray(new.reward, jnp.float32),
                terminal)

    def payoff(self, state: BraxControlState, params):
        return state.t.astype(jnp.float32) / self.max_steps

    def success(self, state: BraxControlState, params):
        return ~state.terminal & (state.t >= self.max_steps)
