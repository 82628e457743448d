"""Any gymnax task with discrete actions as an fqjax environment (the protocol of
``fqjax.env.Environment``), through gymnax itself.

Spec sheet of the adapter (every task)
--------------------------------------
Observation  gymnax's observation, flattened to f32[n]; inputs named after the
             task's state (table ``TASKS``) or ``obs_0 ... obs_{n-1}``.
Commands     gymnax's ``Discrete(K)`` actions, by index; named per task or
             ``action_0 ...``. Tasks with continuous actions (``Box`` spaces) are
             ``gymnax_continuous.GymnaxContinuousEnv``'s.
Start        gymnax's own ``reset_env`` draws the start state from its key, for
             training trials (``Config(start="random")``, the default for these
             tasks) and for the greedy test (``num_test_starts`` runs, 10 by
             default, each from its own key).
Step         gymnax's ``step_env`` (no auto-reset). Its ``terminated`` flag is the
             trial's terminal state; the time limit ``max_steps`` (gymnax's
             ``max_steps_in_episode`` unless given) is a truncation, kept apart.
Payoff       from the trial's return R: ``clip((R - T r_lo) / (T (r_hi - r_lo)), 0, 1)``
             with T = max_steps and [r_lo, r_hi] the per-step reward range: 1 is
             the best return the reward allows. CartPole-v1 (reward 1 per step):
             steps survived / 500. MountainCar-v0 (-1 per step): 1 - steps / 200.
             Acrobot-v1 (-1 per step, 0 on the last): 1 - (steps - 1) / 500.
Success      per task, as its literature uses it: ``"survive"`` (CartPole-v1:
             balanced for all T steps), ``"terminal"`` (MountainCar-v0: reached the
             flag; Acrobot-v1: swung the tip above the line), or a number (the
             return must reach it).
Other tasks  need no code: the reward range is estimated from random-action
             episodes (the min and max per-step reward seen in 32 episodes from
             key 0; pass ``reward_range`` to fix it), success defaults to
             ``"terminal"``, and inputs and commands get generic names.

Numbers: the task's gymnax ``EnvParams`` are the env params (every field may be
batched per learner), except ``max_steps_in_episode``, the trial length, which is
static (``max_steps``).
"""
from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

#: Per-task facts: input and command names, per-step reward range, success.
TASKS = {
    "CartPole-v1": dict(
        obs_names=("cart_position", "cart_velocity", "pole_angle", "pole_velocity"),
        command_names=("PUSH_LEFT", "PUSH_RIGHT"), reward_range=(0.0, 1.0), success="survive"),
    "MountainCar-v0": dict(
        obs_names=("position", "velocity"),
        command_names=("PUSH_LEFT", "NO_PUSH", "PUSH_RIGHT"), reward_range=(-1.0, 0.0),
        success="terminal"),
    "Acrobot-v1": dict(
        obs_names=("cos_theta1", "sin_theta1", "cos_theta2", "sin_theta2", "theta1_dot",
                   "theta2_dot"),
        command_names=("TORQUE_NEGATIVE", "TORQUE_ZERO", "TORQUE_POSITIVE"),
        reward_range=(-1.0, 0.0), success="terminal"),
}
SUCCESS = ("terminal", "survive")
#: Declared bounds at or beyond this magnitude count as unbounded (CartPole's
#: velocities are declared as float32's max).
UNBOUNDED = 1e30


@struct.dataclass
class GymnaxState:
    """The adapter's state: gymnax's, plus what a trial's payoff needs."""

    env: Any              # the gymnax EnvState
    ret: jax.Array        # f32[] return so far
    t: jax.Array          # i32[] steps taken
    terminal: jax.Array   # bool[] gymnax's terminated flag


def _strong(tree):
    """Leaves as arrays of fixed (not weak) dtypes, so reset's and step's states match."""
    return jax.tree.map(lambda x: jnp.asarray(x).astype(jnp.asarray(x).dtype), tree)


class GymnaxEnv:
    """A gymnax task with discrete actions (see the module docstring).

    Args:
      name: a gymnax id (``gymnax.registered_envs``), e.g. ``"CartPole-v1"``.
      max_steps: the trial length (default: gymnax's ``max_steps_in_episode``).
      num_test_starts: greedy-test runs per FCS, each from a random start (10).
      reward_range: (low, high) per-step reward, for the payoff (default: the
        task's, or estimated for tasks not in ``TASKS``).
      success: ``"terminal"``, ``"survive"`` or a return threshold (default: the
        task's, or ``"terminal"``).
      **make_kwargs: passed to ``gymnax.make``.
    """

    _TASKS = TASKS
    batched = False
    absorbing = False
    noise_size = 0
    reset_noise_size = 0

    def __init__(self, name: str, max_steps: int | None = None, num_test_starts: int = 10,
                 reward_range=None, success=None, _continuous: bool = False, **make_kwargs):
        import gymnax
        from gymnax.environments import spaces
        self.name = name
        self._gym, params = gymnax.make(name, **make_kwargs)
        space = self._gym.action_space(params)
        want = spaces.Box if _continuous else spaces.Discrete
        if not isinstance(space, want):
            raise ValueError(f"{name} has {type(space).__name__} actions; GymnaxEnv takes "
                             "gymnax Discrete spaces, GymnaxContinuousEnv Box spaces "
                             "(fqjax.make_env picks the right one)")
        facts = self._TASKS.get(name, {})
        default_t = int(getattr(params, "max_steps_in_episode", 0)) or 1000
        if max_steps is None:
            max_steps = default_t
        if not isinstance(max_steps, int) or isinstance(max_steps, bool) or max_steps < 1:
            raise ValueError(f"max_steps must be a positive int, got {max_steps!r}")
        if not isinstance(num_test_starts, int) or isinstance(num_test_starts, bool) \
                or num_test_starts < 1:
            raise ValueError(f"num_test_starts must be a positive int, got {num_test_starts!r}")
        self.max_steps = max_steps
        self.num_test_starts = num_test_starts
        if hasattr(params, "max_steps_in_episode"):
            params = params.replace(max_steps_in_episode=max_steps)
        self.params = params
        self._make_kwargs = dict(make_kwargs)
        n_obs = int(np.prod(self._gym.observation_space(params).shape or (1,)))
        self.obs_names = tuple(facts.get("obs_names", [f"obs_{i}" for i in range(n_obs)]))
        if len(self.obs_names) != n_obs:
            self.obs_names = tuple(f"obs_{i}" for i in range(n_obs))
        if not _continuous:
            k = int(space.n)
            names = facts.get("command_names", ())
            self.command_names = tuple(names) if len(names) == k else tuple(
                f"action_{i}" for i in range(k))
        self._given = {"reward_range": reward_range, "success": success}
        if reward_range is None:
            reward_range = facts.get("reward_range") or self._estimate_reward_range()
        lo, hi = (float(x) for x in reward_range)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"reward_range must be finite numbers low < high, got {reward_range!r}")
        self.reward_range = (lo, hi)
        success = facts.get("success", "terminal") if success is None else success
        if not (success in SUCCESS + (("hold",) if _continuous else ()) or (isinstance(success, (int, float))
                                       and not isinstance(success, bool)
                                       and math.isfinite(success))):
            raise ValueError(f"success must be one of {SUCCESS} or a return threshold, "
                             f"got {success!r}")
        self.success_rule = success

    @property
    def spec(self) -> dict:
        """The ``fqjax.make_env`` arguments that rebuild this env."""
        out = {"name": self.name, "max_steps": self.max_steps,
               "num_test_starts": self.num_test_starts}
        out.update({k: v for k, v in self._given.items() if v is not None})
        return {**out, **self._make_kwargs}

    def _key(self):
        return (self.name, self.max_steps, self.num_test_starts, self.reward_range,
                self.success_rule, tuple(sorted(self._make_kwargs.items())))

    def __hash__(self):
        return hash(self._key())

    def __eq__(self, other):
        return isinstance(other, GymnaxEnv) and self._key() == other._key()

    def __repr__(self):
        return f"GymnaxEnv({self.name!r}, max_steps={self.max_steps})"

    def _estimate_reward_range(self, episodes: int = 32):
        """(min, max) per-step reward over random-action episodes from key 0."""
        p = self.params

        def episode(key):
            k0, k1 = jax.random.split(key)
            _, s = self._gym.reset_env(k0, p)

            def body(carry, key_t):
                s, done = carry
                ka, ks = jax.random.split(key_t)
                a = self._random_action(ka)
                _, s2, r, term, _ = self._gym.step_env(ks, s, a, p)
                r = jnp.where(done, jnp.nan, r)
                s2 = jax.tree.map(lambda a_, b_: jnp.where(done, a_, b_), s, s2)
                return (s2, done | term), r
            _, rs = jax.lax.scan(body, (_strong(s), jnp.zeros((), bool)),
                                 jax.random.split(k1, self.max_steps))
            return rs
        rs = np.asarray(jax.jit(jax.vmap(episode))(
            jax.random.split(jax.random.PRNGKey(0), episodes)))
        rs = rs[np.isfinite(rs)]
        lo, hi = float(rs.min()), float(rs.max())
        return (lo, hi) if hi > lo else (lo, lo + 1.0)

    def _random_action(self, key):
        """A uniformly random action (a command index here)."""
        return jax.random.randint(key, (), 0, len(self.command_names))

    # -- the fqjax environment protocol --------------------------------------------

    def obs_bounds(self, params):
        """gymnax's declared observation bounds (``inf`` where it declares none)."""
        space = self._gym.observation_space(params)
        low = np.broadcast_to(np.asarray(space.low, np.float64), space.shape).ravel()
        high = np.broadcast_to(np.asarray(space.high, np.float64), space.shape).ravel()
        low = np.where(np.abs(low) >= UNBOUNDED, -np.inf, low)
        high = np.where(np.abs(high) >= UNBOUNDED, np.inf, high)
        if low.size == 1 and len(self.obs_names) == 1:
            return ((float(low[0]), float(high[0])),)
        return tuple((float(a), float(b)) for a, b in zip(low, high))

    def check_params(self, params) -> None:
        """The trial length is static: ``max_steps_in_episode`` must equal ``max_steps``."""
        t = getattr(params, "max_steps_in_episode", None)
        if t is not None and np.any(np.asarray(t) != self.max_steps):
            bad = np.asarray(t)[np.asarray(t) != self.max_steps].flat[0] if np.ndim(t) else t
            raise ValueError(f"params.env.max_steps_in_episode = {bad!r}: the trial length is "
                             f"static ({self.max_steps}); set it with "
                             f"make_env({self.name!r}, max_steps=...)")

    def random_start(self, key, params):
        """A start state from gymnax's own ``reset_env``."""
        _, state = self._gym.reset_env(key, params)
        return _strong(state)

    def test_start(self, index, key, params):
        """The greedy test's starts are random too (gymnax's reset, the run's key)."""
        del index
        return self.random_start(key, params)

    def _obs(self, key, state, params):
        return jnp.asarray(self._gym.observe(key, state, None, params), jnp.float32).reshape(-1)

    def reset(self, start, key, noise, params):
        del noise
        state = GymnaxState(env=_strong(start), ret=jnp.zeros((), jnp.float32),
                            t=jnp.zeros((), jnp.int32), terminal=jnp.zeros((), bool))
        return state, self._obs(key, start, params)

    def step(self, state: GymnaxState, command, key, noise, params):
        del noise
        obs, env_state, reward, terminated, _ = self._gym.step_env(
            key, state.env, jnp.asarray(command, jnp.int32), params)
        reward = jnp.asarray(reward, jnp.float32)
        terminal = jnp.asarray(terminated, bool)
        new = GymnaxState(env=_strong(env_state), ret=state.ret + reward, t=state.t + 1,
                          terminal=terminal)
        return new, jnp.asarray(obs, jnp.float32).reshape(-1), reward, terminal

    def payoff(self, state: GymnaxState, params):
        lo, hi = self.reward_range
        t = jnp.float32(self.max_steps)
        return jnp.clip((state.ret - t * lo) / (t * (hi - lo)), 0.0, 1.0)

    def success(self, state: GymnaxState, params):
        if self.success_rule == "terminal":
            return state.terminal
        if self.success_rule == "survive":
            return ~state.terminal & (state.t >= self.max_steps)
        return state.ret >= jnp.float32(self.success_rule)


def make_gymnax(name: str, **kwargs):
    """The adapter for gymnax task ``name``: ``GymnaxEnv`` for a ``Discrete`` action
    space, ``gymnax_continuous.GymnaxContinuousEnv`` for a ``Box`` one."""
    import gymnax
    from gymnax.environments import spaces
    make_kwargs = {k: v for k, v in kwargs.items() if k not in _OWN_ARGS}
    gym, params = gymnax.make(name, **make_kwargs)
    if isinstance(gym.action_space(params), spaces.Box):
        from .gymnax_continuous import GymnaxContinuousEnv
        return GymnaxContinuousEnv(name, **kwargs)
    return GymnaxEnv(name, **kwargs)


#: The adapters' own arguments (the rest go to ``gymnax.make``).
_OWN_ARGS = ("max_steps", "num_test_starts", "reward_range", "success", "hold_fraction")
