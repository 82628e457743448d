"""Chase-ball: a kinematic legged soccer robot that must get behind the ball.

Spec sheet (docs/design.md §5, §9; all lengths in cm, times in s, angles in rad)
---------------------------------------------------------------------
Pitch       300 x 200 cm, origin at a corner, y up, heading counter-clockwise
            positive (LEFT = positive angle). Ball at (120, 125), goal centre at
            (300, 125). The robot is clipped to the pitch; the ball does not move.
Action      ``step`` takes an integer command index in [0, 6), or a float vector
            of length ``action_size`` = 6 read as command preferences (argmax;
            NaN counts as -inf, so a non-finite vector never crashes: an all-NaN
            vector selects command 0). Integer indices outside [0, 6) are clipped.
            Commands (speed cm/s, turn rate):
              0 MOVE_FORWARD (20, 0)        1 LEFT_FORWARD  (15, +20 deg/s)
              2 RIGHT_FORWARD (15, -20 deg/s) 3 LEFT_TURN   (0, +45 deg/s)
              4 RIGHT_TURN   (0, -45 deg/s)   5 STOP        (0, 0)
            applied for one control step of dt = 0.2 s (unicycle, midpoint heading).
Motion      Gaussian noise: speed x (1 + 0.1 n), heading + 2 deg n per step
            while moving (a STOPped robot does not drift).
Observation f32[3] = (d, theta_b, theta_g): distance to the ball, angle to the
            ball and angle to the goal, relative to the heading, wrapped to
            (-pi, pi]. Sensing noise: d x (1 + 0.05 n), angles + 3 deg n.
Camera      (``camera`` param, on by default) the robot sees the ball (d and
            theta_b) and the goal (theta_g) only inside a +-28 deg horizontal
            field of view (a Sony AIBO's camera). Out of view the input holds the
            last seen reading, re-read each step with noise whose std grows as
            sigma x (1 + g x steps-since-seen), g = ``memory_noise_growth``. At
            reset the memory holds the true value plus sensing noise. With the
            camera off every input is always seen.
Reward      potential-based: r = Phi(s') - Phi(s) with
            Phi = -|p - p*| / 100 cm - 0.5 |theta_b| / pi, computed on the true
            state, where p* = ball - 25 cm * u and u points from ball to goal;
            plus ``success_bonus`` (1) on success.
Termination the true distance d < d_near (20 cm) ends the trial (terminal). The
            trial is a *success* ("behind the ball") if then |theta_b| < 20 deg
            and |wrap(theta_g - theta_b)| < 25 deg. The time limit
            (``max_steps`` = 100 steps) is a truncation, not a termination.
            A terminal state is absorbing: stepping it again leaves the pose,
            t, terminal and success as they were, with reward 0.
Payoff      normalised trial payoff in [0, 1]: success -> 1 - 0.5 t / max_steps;
            failure -> 0.5 clip(1 - D_end / D_0, 0, 1), D the distance to p*.
Start       the paper's two test poses (x cm, y cm, heading): A = (50, 110, -30 deg)
            needs about 42 deg of left turn, B = (30, 140, 40 deg) about 50 deg of
            right turn. ``reset`` picks one of them at random (``start="paper"``)
            or a uniform random pose in the left part of the pitch
            (``start="random"``); ``reset_to`` starts from a given pose.

Termination and payoff use the true state (the paper's overhead camera); only
the learner's inputs go through the camera model. Every number above is a leaf
of :class:`EnvParams`, so a batch of environments can differ in any of them.

The functional core (``reset_to``, ``step_command``, ``step_velocity``,
``payoff``) is pure and takes its noise as explicit arrays of standard normals
(``f32[RESET_NOISE_SIZE]`` at reset, ``f32[NOISE_SIZE]`` per step), so a trainer
can draw a whole trial's noise at once. It is written for one environment, and
every array may also carry trailing batch axes (pose ``f32[3, B...]``, params
leaves ``[B...]``), so a trainer can step a batch with the batch axis last and
no ``vmap``. The :class:`ChaseBall` brax ``Env`` wraps it with default params and
keeps its noise key in ``state.info["rng"]``.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs import base as brax_base
from flax import struct

from . import trig

COMMANDS = ("MOVE_FORWARD", "LEFT_FORWARD", "RIGHT_FORWARD", "LEFT_TURN", "RIGHT_TURN", "STOP")
NUM_COMMANDS = len(COMMANDS)
OBS_NAMES = ("distance", "ball_angle", "goal_angle")
NOISE_SIZE = 5  # standard normals per step: speed, heading, d, theta_b, theta_g
RESET_NOISE_SIZE = 3  # standard normals at reset: d, theta_b, theta_g
PAPER_POSES = ((50.0, 110.0, math.radians(-30.0)), (30.0, 140.0, math.radians(40.0)))


@struct.dataclass
class EnvParams:
    """Numbers of the chase-ball world (cm, s, rad). Every field may be batched."""

    field_width: float = 300.0
    field_height: float = 200.0
    ball_x: float = 120.0
    ball_y: float = 125.0
    goal_x: float = 300.0
    goal_y: float = 125.0
    dt: float = 0.2
    v_forward: float = 20.0
    v_diagonal: float = 15.0
    w_diagonal: float = math.radians(20.0)
    w_turn: float = math.radians(45.0)
    motion_noise: float = 0.1            # fraction of speed (std)
    heading_noise: float = math.radians(2.0)  # rad per moving step (std)
    sense_noise_d: float = 0.05          # fraction of distance (std)
    sense_noise_angle: float = math.radians(3.0)
    camera: bool = True                  # field-of-view model on/off
    fov: float = math.radians(28.0)      # half-angle of the camera's view
    memory_noise_growth: float = 0.2     # out-of-view std factor per unseen step
    d_near: float = 20.0
    behind_ball_angle: float = math.radians(20.0)
    behind_goal_angle: float = math.radians(25.0)
    behind_offset: float = 25.0
    success_bonus: float = 1.0


@struct.dataclass
class EnvState:
    """True world state (brax's ``pipeline_state``)."""

    pose: jax.Array       # f32[3]  robot x, y (cm), heading (rad)
    memory: jax.Array     # f32[3]  last seen (d, theta_b, theta_g)
    unseen: jax.Array     # i32[2]  steps since the ball / the goal were seen
    t: jax.Array          # i32[]   steps taken this trial
    d0: jax.Array         # f32[]   distance to p* at reset
    potential: jax.Array  # f32[]   Phi of the current true state (reward shaping)
    terminal: jax.Array   # bool[]  the true distance fell below d_near
    success: jax.Array    # bool[]  terminal and behind the ball


def wrap_angle(a):
    """Wraps angles to (-pi, pi]: ``a - 2 pi ceil((a - pi) / 2 pi)``.

    (A ``ceil`` vectorises on XLA:CPU; ``mod`` there calls ``fmodf`` per element.)
    """
    two_pi = jnp.float32(2.0 * math.pi)
    return a - two_pi * jnp.ceil((a - jnp.float32(math.pi)) / two_pi)


def command_velocities(params: EnvParams):
    """(v f32[6] cm/s, w f32[6] rad/s) of the six commands, in COMMANDS order."""
    z = jnp.zeros_like(jnp.asarray(params.v_forward, jnp.float32))
    vf, vd = params.v_forward + z, params.v_diagonal + z
    wd, wt = params.w_diagonal + z, params.w_turn + z
    v = jnp.stack([vf, vd, vd, z, z, z])
    w = jnp.stack([z, wd, -wd, wt, -wt, z])
    return v, w


def _true_relative(pose, params: EnvParams):
    """True (d, theta_b, theta_g) and the distance to the behind-ball point p*."""
    x, y, h = pose[0], pose[1], pose[2]
    bx, by = params.ball_x - x, params.ball_y - y
    gx, gy = params.goal_x - x, params.goal_y - y
    d = jnp.sqrt(bx * bx + by * by)
    tb = wrap_angle(trig.atan2(by, bx) - h)
    tg = wrap_angle(trig.atan2(gy, gx) - h)
    ux, uy = params.goal_x - params.ball_x, params.goal_y - params.ball_y
    un = jnp.maximum(jnp.sqrt(ux * ux + uy * uy), 1e-6)
    px = params.ball_x - params.behind_offset * ux / un
    py = params.ball_y - params.behind_offset * uy / un
    dstar = jnp.sqrt((px - x) ** 2 + (py - y) ** 2)
    return jnp.stack([d, tb, tg]), dstar


def _potential(rel, dstar):
    return -dstar / 100.0 - 0.5 * jnp.abs(rel[1]) / jnp.pi


def _read(value, noise3, scale, params: EnvParams):
    """A noisy reading of (d, theta_b, theta_g); ``scale`` f32[3] multiplies the std."""
    d = value[0] * (1.0 + params.sense_noise_d * scale[0] * noise3[0])
    tb = value[1] + params.sense_noise_angle * scale[1] * noise3[1]
    tg = value[2] + params.sense_noise_angle * scale[2] * noise3[2]
    return jnp.stack([jnp.maximum(d, 0.0), wrap_angle(tb), wrap_angle(tg)])


def reset_to(pose, params: EnvParams, noise):
    """Starts a trial from ``pose`` f32[3]; ``noise`` f32[RESET_NOISE_SIZE] normals.

    Returns (EnvState, obs f32[3]).
    """
    pose = jnp.asarray(pose, jnp.float32)
    rel, dstar = _true_relative(pose, params)
    obs = _read(rel, noise, jnp.ones((3,), jnp.float32), params)
    batch = rel.shape[1:]
    state = EnvState(pose=pose, memory=obs, unseen=jnp.zeros((2,) + batch, jnp.int32),
                     t=jnp.zeros(batch, jnp.int32), d0=dstar,
                     potential=_potential(rel, dstar),
                     terminal=jnp.zeros(batch, bool), success=jnp.zeros(batch, bool))
    return state, obs


def step_velocity(state: EnvState, v, w, params: EnvParams, noise):
    """One control step at speed ``v`` (cm/s) and turn rate ``w`` (rad/s).

    ``noise`` is f32[NOISE_SIZE] of standard normals. Returns
    (EnvState, obs f32[3], reward f32[], terminal bool[]).
    """
    x, y, h = state.pose[0], state.pose[1], state.pose[2]
    # A terminal state is absorbing: the robot stands still (x + 0 = x exactly, so
    # the pose, terminal and success stay as they were), t stops, the reward is 0.
    v = jnp.where(state.terminal, 0.0, v)
    w = jnp.where(state.terminal, 0.0, w)
    moving = ((v != 0.0) | (w != 0.0)).astype(jnp.float32)
    speed = v * (1.0 + params.motion_noise * noise[0])
    dh = w * params.dt + moving * params.heading_noise * noise[1]
    hm = h + 0.5 * dh
    sin_hm, cos_hm = trig.sincos(hm)
    x = jnp.clip(x + speed * params.dt * cos_hm, 0.0, params.field_width)
    y = jnp.clip(y + speed * params.dt * sin_hm, 0.0, params.field_height)
    pose = jnp.stack([x, y, wrap_angle(h + dh)])

    rel, dstar = _true_relative(pose, params)
    # Camera: the ball (d, theta_b) and the goal (theta_g) are seen inside the fov.
    seen = jnp.stack([jnp.abs(rel[1]) <= params.fov, jnp.abs(rel[2]) <= params.fov])
    seen = seen | ~jnp.asarray(params.camera, bool)
    unseen = jnp.where(seen, 0, state.unseen + 1)
    seen3 = jnp.stack([seen[0], seen[0], seen[1]])
    unseen3 = jnp.stack([unseen[0], unseen[0], unseen[1]]).astype(jnp.float32)
    scale = 1.0 + params.memory_noise_growth * unseen3
    obs = _read(jnp.where(seen3, rel, state.memory), noise[2:5], scale, params)
    memory = jnp.where(seen3, obs, state.memory)

    terminal = rel[0] < params.d_near
    behind = (jnp.abs(rel[1]) < params.behind_ball_angle) & (
        jnp.abs(wrap_angle(rel[2] - rel[1])) < params.behind_goal_angle)
    success = terminal & behind
    potential = _potential(rel, dstar)
    reward = potential - state.potential
    reward = reward + params.success_bonus * success.astype(jnp.float32)
    reward = jnp.where(state.terminal, 0.0, reward)
    new = EnvState(pose=pose, memory=memory, unseen=unseen.astype(jnp.int32),
                   t=state.t + (~state.terminal).astype(jnp.int32), d0=state.d0,
                   potential=potential,
                   terminal=terminal, success=success)
    return new, obs, reward, terminal


def step_command(state: EnvState, command, params: EnvParams, noise):
    """One control step with command index ``command`` (see COMMANDS)."""
    command = jnp.asarray(command)
    k = jnp.arange(NUM_COMMANDS).reshape((NUM_COMMANDS,) + (1,) * command.ndim)
    onehot = (command[None] == k).astype(jnp.float32)  # f32[6, B...], no gather
    vs, ws = command_velocities(params)
    return step_velocity(state, jnp.sum(onehot * vs, axis=0), jnp.sum(onehot * ws, axis=0),
                         params, noise)


def payoff(state: EnvState, params: EnvParams, max_steps: int):
    """Normalised trial payoff in [0, 1] of a finished (or timed-out) trial."""
    _, dstar = _true_relative(state.pose, params)
    fast = 1.0 - 0.5 * state.t.astype(jnp.float32) / max_steps
    progress = 0.5 * jnp.clip(1.0 - dstar / jnp.maximum(state.d0, 1e-6), 0.0, 1.0)
    return jnp.where(state.success, fast, progress)


def random_pose(u, params: EnvParams):
    """A uniform random start pose left of the ball, at least 2 d_near away from it,
    from ``u`` f32[3] uniforms in [0, 1)."""
    x = u[0] * jnp.maximum(params.ball_x - 2.0 * params.d_near, 1.0)
    y = u[1] * params.field_height
    h = (2.0 * u[2] - 1.0) * jnp.pi
    return jnp.stack([x, y, h])


def command_index(action):
    """An integer command from an index or from a f32[6] preference vector."""
    action = jnp.asarray(action)
    if jnp.issubdtype(action.dtype, jnp.integer) or action.dtype == bool:
        if action.ndim != 0:
            raise ValueError(f"integer action must be a scalar, got shape {action.shape}")
        return jnp.clip(action.astype(jnp.int32), 0, NUM_COMMANDS - 1)
    if action.shape != (NUM_COMMANDS,):
        raise ValueError(f"float action must have shape ({NUM_COMMANDS},), got {action.shape}")
    return jnp.argmax(jnp.where(jnp.isnan(action), -jnp.inf, action)).astype(jnp.int32)


def _check_range(name, value, lo, hi, lo_open=False, hi_open=False, why=""):
    """Raises ValueError naming ``env.name`` if any entry of ``value`` is outside."""
    v = np.asarray(value, np.float64)
    bad = (v < lo) | (v > hi)
    if lo_open:
        bad |= v == lo
    if hi_open:
        bad |= v == hi
    if np.any(bad):
        first = v[bad].flat[0] if v.ndim else v.item()
        allowed = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
        raise ValueError(f"params.env.{name} = {float(first)!r} is outside its range "
                         f"{allowed}{why}")


def check_params(params: EnvParams) -> None:
    """Host-side range checks of chase-ball's numbers (each leaf a scalar or f32[N]).

    Raises ValueError naming the field, the value and what is allowed: positive
    sizes, speeds, times and d_near; ball and goal on the pitch and apart; angles in
    range; the paper's test poses on the pitch.
    """
    p = jax.tree.map(lambda x: np.asarray(x, np.float64) if not isinstance(x, bool)
                     and np.asarray(x).dtype != bool else np.asarray(x), params)
    inf = math.inf
    for name in ("field_width", "field_height", "dt", "d_near"):
        _check_range(name, getattr(p, name), 0.0, inf, lo_open=True, hi_open=True)
    for name in ("v_forward", "v_diagonal", "w_diagonal", "w_turn", "motion_noise",
                 "heading_noise", "sense_noise_d", "sense_noise_angle", "memory_noise_growth",
                 "behind_offset", "success_bonus"):
        _check_range(name, getattr(p, name), 0.0, inf, hi_open=True)
    for name in ("fov", "behind_ball_angle", "behind_goal_angle"):
        _check_range(name, getattr(p, name), 0.0, math.pi, lo_open=True)
    for name, size in (("ball_x", "field_width"), ("goal_x", "field_width"),
                       ("ball_y", "field_height"), ("goal_y", "field_height")):
        v, hi = np.broadcast_arrays(getattr(p, name), getattr(p, size))
        bad = (v < 0) | (v > hi)
        if np.any(bad):
            raise ValueError(f"params.env.{name} = {float(v[bad].flat[0])!r} is off the pitch: "
                             f"it must lie in [0, {size}] = [0, {float(hi[bad].flat[0]):g}]")
    same = (np.asarray(p.ball_x) == np.asarray(p.goal_x)) & (
        np.asarray(p.ball_y) == np.asarray(p.goal_y))
    if np.any(same):
        raise ValueError("params.env.goal_x/goal_y equal ball_x/ball_y: the goal must differ "
                         "from the ball (it defines which side is 'behind')")
    for i, (x, y, _) in enumerate(PAPER_POSES):
        if np.any(np.asarray(p.field_width) < x) or np.any(np.asarray(p.field_height) < y):
            raise ValueError(f"params.env.field_width/field_height: the test pose "
                             f"{'AB'[i]} ({x:g}, {y:g}) would lie off the pitch")


#: Linguistic labels of the default three sets of each input (ascending centres).
SET_LABELS = (("NEAR", "MEDIUM", "FAR"), ("RIGHT", "AHEAD", "LEFT"), ("RIGHT", "AHEAD", "LEFT"))
#: The default fuzzy partitions (cm, rad): ball angle and goal angle at +-20 degrees.
DEFAULT_CENTERS = ((20.0, 60.0, 120.0), (-math.radians(20.0), 0.0, math.radians(20.0)),
                   (-math.radians(20.0), 0.0, math.radians(20.0)))


class ChaseBall(brax_base.Env):
    """The chase-ball task: a brax ``Env`` and an fqjax environment (see the module
    docstring: its spec sheet).

    Args:
      params: :class:`EnvParams` (default: the documented numbers).
      max_steps: the trial's time limit in steps (a truncation), which also
        normalises the payoff. brax's ``EpisodeWrapper`` applies its own limit
        (``episode_length``); the fqjax trainer uses this one as the trial length.
      start: the start schedule: ``"paper"`` (the test poses; brax's ``reset``
        picks one at random) or ``"random"``; None (the default) leaves it to the
        fqjax trainer's ``Config.start`` (brax's ``reset`` then uses ``"paper"``).
        The trainer refuses an env whose ``start`` differs from ``Config.start``.
    """

    name = "chase_ball"
    obs_names = OBS_NAMES
    command_names = COMMANDS
    set_labels = SET_LABELS
    default_centers = DEFAULT_CENTERS
    #: The learner numbers this task recommends per selection mode (``fqjax.default_params``
    #: puts them over those derived from its facts): ``optimistic``'s, found by
    #: ``sweeps/best_search.py`` (docs/best/) and rounded.
    recommended_params = {"optimistic": {"alpha": 0.13, "gamma": 0.975, "lambda_": 0.75,
                                         "epsilon": 0.025, "q_init": 0.75,
                                         "explore_final": 0.01, "q_max": 100.0}}
    #: reset, step, payoff and success take trailing batch axes (no vmap needed).
    batched = True
    #: A terminal state is absorbing (``step_*`` leave pose, t, terminal and
    #: success unchanged), so the trainer need not freeze the env state itself.
    absorbing = True
    noise_size = NOISE_SIZE
    reset_noise_size = RESET_NOISE_SIZE
    #: The paper's two test poses (x cm, y cm, heading rad).
    test_poses = PAPER_POSES
    num_test_starts = len(PAPER_POSES)
    #: The start schedule ``fqjax.default_config`` picks: the paper's poses in turn.
    default_start = "paper"

    def __init__(self, params: EnvParams | None = None, max_steps: int = 100,
                 start: str | None = None):
        if start not in (None, "paper", "random"):
            raise ValueError(f"start must be 'paper', 'random' or None, got {start!r}")
        if not isinstance(max_steps, int) or isinstance(max_steps, bool) or max_steps < 1:
            raise ValueError(f"max_steps must be a positive int, got {max_steps!r}")
        if params is not None and not isinstance(params, EnvParams):
            raise TypeError(f"params must be EnvParams, got {type(params).__name__}")
        self.params = EnvParams() if params is None else params
        self.max_steps = max_steps
        self.start = start

    @property
    def spec(self) -> dict:
        """The ``fqjax.make_env`` arguments that rebuild this env (its numbers are
        recorded separately, as params)."""
        out = {"name": self.name, "max_steps": self.max_steps}
        return out if self.start is None else {**out, "start": self.start}

    # Hashable by its settings, so jitted trainers can take the env as static.
    def _key(self):
        return (type(self), self.max_steps, self.start,
                tuple((np.shape(x), tuple(np.ravel(np.asarray(x)).tolist()))
                      for x in jax.tree_util.tree_leaves(self.params)))

    def __hash__(self):
        return hash(self._key())

    def __eq__(self, other):
        return isinstance(other, ChaseBall) and self._key() == other._key()

    def __repr__(self):
        return f"ChaseBall(max_steps={self.max_steps}, start={self.start!r})"

    # -- the fqjax environment protocol (numbers from ``params``, not self.params) --

    @staticmethod
    def obs_bounds(params: EnvParams):
        """distance in [0, the pitch's diagonal], angles in [-pi, pi]."""
        diag = math.hypot(float(np.max(params.field_width)), float(np.max(params.field_height)))
        return ((0.0, diag), (-math.pi, math.pi), (-math.pi, math.pi))

    @staticmethod
    def check_params(params: EnvParams) -> None:
        check_params(params)

    @staticmethod
    def random_start(key, params: EnvParams):
        """A uniform random pose left of the ball (:func:`random_pose`)."""
        return random_pose(jax.random.uniform(key, (3,), jnp.float32), params)

    @staticmethod
    def test_start(index, key, params: EnvParams):
        """Test pose ``index`` (0: A, 1: B), selected by a one-hot mask."""
        del key, params
        poses = jnp.asarray(PAPER_POSES, jnp.float32)
        onehot = (jnp.arange(len(PAPER_POSES)) == index).astype(jnp.float32)
        return jnp.sum(onehot[:, None] * poses, axis=0)

    def reset(self, *args):
        """fqjax: ``reset(start, key, noise, params) -> (EnvState, obs)``; brax:
        ``reset(rng) -> brax State`` (:meth:`brax_reset`). Told apart by the number
        of arguments, so one object serves both APIs."""
        if len(args) == 1:
            return self.brax_reset(*args)
        start, key, noise, params = args
        return reset_to(start, params, noise)

    def step(self, *args):
        """fqjax: ``step(state, command, key, noise, params) -> (EnvState, obs,
        reward, terminal)``; brax: ``step(state, action) -> brax State``
        (:meth:`brax_step`)."""
        if len(args) == 2:
            return self.brax_step(*args)
        state, command, key, noise, params = args
        return step_command(state, command, params, noise)

    @staticmethod
    def step_blend(state, weights, key, noise, params: EnvParams):
        """A step at the ``weights``-mixed (v, w) of the six commands (FQL's blend)."""
        del key
        vs, ws = command_velocities(params)
        return step_velocity(state, jnp.sum(weights * vs, axis=0),
                             jnp.sum(weights * ws, axis=0), params, noise)

    def payoff(self, state, params: EnvParams):
        return payoff(state, params, self.max_steps)

    @staticmethod
    def success(state, params: EnvParams):
        del params
        return state.success

    # The functional core, as methods (kept for callers of the first API).
    @staticmethod
    def reset_to(pose, params: EnvParams, noise):
        return reset_to(pose, params, noise)

    @staticmethod
    def step_command(state, command, params: EnvParams, noise):
        return step_command(state, command, params, noise)

    @staticmethod
    def step_velocity(state, v, w, params: EnvParams, noise):
        return step_velocity(state, v, w, params, noise)

    @staticmethod
    def command_velocities(params: EnvParams):
        return command_velocities(params)

    @staticmethod
    def random_pose(u, params: EnvParams):
        return random_pose(u, params)

    # -- the brax Env -------------------------------------------------------------

    def start_pose(self, key):
        """brax ``reset``'s start pose (``start``: None or "paper" -> a test pose)."""
        if self.start == "random":
            return random_pose(jax.random.uniform(key, (3,), jnp.float32), self.params)
        poses = jnp.asarray(PAPER_POSES, jnp.float32)
        return jnp.where(jax.random.bernoulli(key), poses[1], poses[0])

    def brax_reset(self, rng: jax.Array) -> brax_base.State:
        k_pose, k_obs, k_next = jax.random.split(rng, 3)
        noise = jax.random.normal(k_obs, (RESET_NOISE_SIZE,), jnp.float32)
        es, obs = reset_to(self.start_pose(k_pose), self.params, noise)
        zero = jnp.zeros((), jnp.float32)
        return brax_base.State(pipeline_state=es, obs=obs, reward=zero, done=zero,
                               metrics={"success": zero, "payoff": zero},
                               info={"rng": k_next})

    def brax_step(self, state: brax_base.State, action: jax.Array) -> brax_base.State:
        k_noise, k_next = jax.random.split(state.info["rng"])
        noise = jax.random.normal(k_noise, (NOISE_SIZE,), jnp.float32)
        es, obs, reward, terminal = step_command(
            state.pipeline_state, command_index(action), self.params, noise)
        info = dict(state.info, rng=k_next)
        done = terminal | (es.t >= self.max_steps)
        metrics = dict(state.metrics, success=es.success.astype(jnp.float32),
                       payoff=jnp.where(done, payoff(es, self.params, self.max_steps), 0.0))
        return state.replace(pipeline_state=es, obs=obs, reward=reward,
                             done=terminal.astype(jnp.float32), metrics=metrics, info=info)

    @property
    def observation_size(self) -> int:
        return len(OBS_NAMES)

    @property
    def action_size(self) -> int:
        return NUM_COMMANDS

    @property
    def backend(self) -> str:
        return "kinematic"
