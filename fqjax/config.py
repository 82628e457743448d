"""Static structure (:class:`Config`) and numeric hyperparameters (:class:`Params`).

``Config`` is hashable and fixes the shape of the compiled program: the fuzzy
partitions, the modes, the protocol. ``Params`` is a pytree of numbers; every leaf
may carry a leading learner axis, so one batch can hold learners that differ in
any hyperparameter (a sweep is just a batch of params). Both are checked on the
host, before anything compiles, with errors that name the field and the value.

(Config layer, with :mod:`fqjax.keys`: below :mod:`fqjax.env`, which builds on it
(``MAX_RULES``; an env checked against a Config), and :mod:`fqjax.defaults`. It imports
no other fqjax module, so no env is resolved by name here: :func:`fqjax.validate_params`
(:mod:`fqjax.env.validate`) resolves it, then calls :func:`check_learner_params` and
:func:`check_env_params`.)
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from flax import struct

_DEG20 = math.radians(20.0)
#: The largest rule grid a Config may have (3 sets on each of 8 inputs = 6561).
MAX_RULES = 6561

#: The strongest learner of this shape found on chase-ball (sweeps/best_search.py,
#: docs/best/): strength-based FQL (greedy on q) with optimistic initial q, the
#: Q-learning target, action-set credit and exploration decaying to ~0 by the last
#: block. Its structural defaults (Config fields left unset); its learner numbers
#: are derived from the task (``fqjax.default_params``, :mod:`fqjax.env.derived`),
#: or the task's own (chase-ball recommends the search's).
SELECTION_DEFAULTS = {
    "optimistic": {"credit": "action_set", "target": "q", "explore": "cosine"},
}
#: The structural defaults of every other selection mode.
_STRUCTURE_DEFAULTS = {"credit": "all", "target": "sarsa", "explore": "constant"}

#: Chase-ball's command count (Config's default).
_NUM_ACTIONS_DEFAULT = 6

#: Allowed values of every mode field of Config (the first is the default).
MODES: dict[str, tuple[str, ...]] = {
    "membership": ("triangle", "trapezoid", "gaussian"),
    "tnorm": ("product", "min"),
    "inference": ("vote", "max", "blend"),
    "target": ("sarsa", "q"),
    "accuracy": ("exp", "power", "signed"),
    "dq_estimate": ("latest", "average"),
    "selection": ("paper", "xcs", "egreedy", "optimistic"),
    "ga_period": ("trial", "step"),
    "credit": ("all", "action_set"),
    "fitness_update": ("plain", "weighted"),
    "best": ("payoff", "retest"),
    "start": ("paper", "random"),
    "explore": ("constant", "linear", "cosine"),
}


@dataclasses.dataclass(frozen=True)
class Config:
    """Static structure of an ABFQL learner and of the training protocol.

    The defaults are the paper's chase-ball FCS (3 inputs x 3 sets, 6 commands);
    :func:`fqjax.default_config` builds one for any environment.

    Attributes:
      centers: per input, the peak points of its fuzzy sets, ascending (the
        env's units; chase-ball: d cm, theta_b rad, theta_g rad, sets named
        NEAR/MEDIUM/FAR and RIGHT/AHEAD/LEFT). The rules are the full grid,
        row-major over inputs (3 x 3 x 3: rule m = 9 i_d + 3 i_b + i_g).
      num_actions: the number of commands (the env's ``command_names``).
      membership: ``triangle`` (strong partition with shoulders, design.md §1),
        ``trapezoid`` (strong, with plateaus of width ``plateau`` of each gap), or
        ``gaussian`` (normalised per input, so still a strong partition).
      tnorm: ``product`` (default) or ``min`` for the rule firing strength (Eq. 2).
      inference: global action from the winners: ``vote`` (fuzzy vote), ``max``
        (winner of the most activated rule) or ``blend`` (phi-weighted mean velocity).
      target: ``sarsa`` (Eq. 12) or ``q`` (max-based, Eqs. 1/4, as in FQL); unset:
        the selection's default (``q`` for ``optimistic``, else ``sarsa``).
      accuracy: ``exp`` (Eq. 9), ``power`` (Wilson's power law) or ``signed``
        (Eq. 9 on the signed share: only positive surprises are penalised).
      dq_estimate: what accuracy is computed from: the ``latest`` share (Eq. 5;
        Delta q stores it), or, as XCS computes accuracy from an averaged error,
        its exponential ``average`` (Delta q stores the running mean of |share|, or
        of the signed share with ``accuracy="signed"``, at rate chi, and kappa is
        computed from that mean).
      selection: ``paper`` (roulette on accuracy fitness + mutation), ``xcs``
        (roulette on fitness x shifted q), ``egreedy`` (strength-based FQL) or
        ``optimistic`` (egreedy with its own defaults: optimistic q_init, the Q
        target, action-set credit, exploration decaying to ~0; the strongest learner
        of this shape found on chase-ball, ``SELECTION_DEFAULTS``; its numbers and
        partitions derived from the task by ``fqjax.default_params`` /
        ``fqjax.default_config``).
      ga_period: run the GA at the start of every ``trial`` or every ``step``.
      credit: ``all`` active rules' winners get credit (FQL) or only the
        ``action_set`` (rules whose winner is the executed command); unset: the
        selection's default (``action_set`` for ``optimistic``, else ``all``).
      fitness_update: ``plain`` Eq. 10 or ``weighted`` (chi scaled by phi_m).
      best: best FCS of the last block by its trial ``payoff`` (ties to the
        latest), or ``retest`` the block's FCSs greedily from both poses.
      explore: the exploration rate over the protocol (unset: ``cosine`` for
        ``optimistic``, else ``constant``): ``constant``, or decaying
        (``linear`` or ``cosine``, optax schedules) from epsilon (egreedy) / p_mut
        (paper, xcs) at the first trial to ``explore_final`` times that at the start
        of the last block, and constant after.
      start: trial start states: ``paper`` cycles through the env's test starts
        (chase-ball: the paper's two poses alternating), ``random`` draws each
        from the env's ``random_start``.
      trials_per_block, blocks: the protocol (the paper: 10 and 30).
      plateau: trapezoid plateau, as a fraction of each gap between centres.
      actions: for an env with continuous actions (``env.action_bounds``), the K
        commands as points of its action space, one tuple of action values per
        command (``fqjax.default_config`` spreads levels over the bounds,
        :mod:`fqjax.env.actions`); the env steps on the chosen point, or with
        ``inference="blend"`` on the phi-weighted mix of the winners' points (FQL).
        None (the default) for an env of discrete commands. Given,
        ``num_actions`` is its length.
    """

    centers: tuple[tuple[float, ...], ...] = (
        (20.0, 60.0, 120.0), (-_DEG20, 0.0, _DEG20), (-_DEG20, 0.0, _DEG20))
    num_actions: int = _NUM_ACTIONS_DEFAULT
    membership: str = "triangle"
    tnorm: str = "product"
    inference: str = "vote"
    target: str | None = None
    accuracy: str = "exp"
    dq_estimate: str = "latest"
    selection: str = "paper"
    ga_period: str = "trial"
    credit: str | None = None
    fitness_update: str = "plain"
    best: str = "payoff"
    start: str = "paper"
    explore: str | None = None
    trials_per_block: int = 10
    blocks: int = 30
    plateau: float = 0.2
    actions: tuple[tuple[float, ...], ...] | None = None

    def __post_init__(self):
        if self.selection not in MODES["selection"]:
            raise ValueError(f"Config.selection must be one of {MODES['selection']}, "
                             f"got {self.selection!r}")
        for name, value in structure_defaults(self.selection, self.inference).items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
        for name, allowed in MODES.items():
            value = getattr(self, name)
            if value not in allowed:
                raise ValueError(f"Config.{name} must be one of {allowed}, got {value!r}")
        try:
            centers = tuple(tuple(float(c) for c in row) for row in self.centers)
        except (TypeError, ValueError):
            raise ValueError(f"Config.centers must be a sequence of sequences of numbers, "
                             f"got {self.centers!r}") from None
        if not centers:
            raise ValueError("Config.centers needs one row per input, got none")
        for i, row in enumerate(centers):
            if len(row) < 2:
                raise ValueError(f"Config.centers[{i}] needs at least 2 sets, got {row}")
            if not all(math.isfinite(c) for c in row):
                raise ValueError(f"Config.centers[{i}] must be finite, got {row}")
            if any(b <= a for a, b in zip(row, row[1:])):
                raise ValueError(f"Config.centers[{i}] must be strictly ascending, got {row}")
        object.__setattr__(self, "centers", centers)
        if self.actions is not None:
            object.__setattr__(self, "actions", _check_actions(self.actions))
            if self.num_actions == _NUM_ACTIONS_DEFAULT:
                object.__setattr__(self, "num_actions", len(self.actions))
        if math.prod(len(row) for row in centers) > MAX_RULES:
            raise ValueError(f"Config.centers give {math.prod(len(r) for r in centers):,} "
                             f"rules (the full grid); at most {MAX_RULES:,} are supported: "
                             "use fewer sets per input")
        for name in ("trials_per_block", "blocks", "num_actions"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"Config.{name} must be a positive int, got {value!r}")
        if self.actions is not None and len(self.actions) != self.num_actions:
            raise ValueError(f"Config.actions has {len(self.actions)} points but "
                             f"Config.num_actions = {self.num_actions}")
        if self.num_actions > 255:
            raise ValueError(f"Config.num_actions must be at most 255 (winners are stored "
                             f"as u8), got {self.num_actions}")
        if not (isinstance(self.plateau, (int, float)) and 0.0 <= self.plateau < 0.5):
            raise ValueError(f"Config.plateau must be in [0, 0.5), got {self.plateau!r}")
        if self.credit == "action_set" and self.inference == "blend":
            raise ValueError("Config.credit='action_set' needs a discrete command: "
                             "it cannot be combined with inference='blend' (a blended "
                             "step credits every active rule's pick: credit='all')")

    @property
    def num_rules(self) -> int:
        return math.prod(len(c) for c in self.centers)

    @property
    def num_inputs(self) -> int:
        return len(self.centers)

    @property
    def num_trials(self) -> int:
        return self.trials_per_block * self.blocks

    def structure(self) -> "Config":
        """This config with the protocol's length and the best-FCS rule at fixed
        values (``blocks=1, best="payoff"``): what a learner's trial and greedy-test
        programs depend on, and what a continuation must keep."""
        return self.replace(blocks=1, best="payoff")

    def replace(self, **changes) -> "Config":
        """A copy with ``changes``. A new ``selection`` also brings its structural
        defaults for the fields that still hold the old selection's defaults (and a
        new ``inference`` its credit default: ``all`` under ``blend``)."""
        selection = changes.get("selection", self.selection)
        inference = changes.get("inference", self.inference)
        if (selection, inference) != (self.selection, self.inference):
            old = structure_defaults(self.selection, self.inference)
            for name, value in structure_defaults(selection, inference).items():
                if name not in changes and getattr(self, name) == old[name]:
                    changes[name] = value
        return dataclasses.replace(self, **changes)


def structure_defaults(selection: str, inference: str = "vote") -> dict:
    """The Config fields a selection mode sets when they are left unset. Under
    ``inference="blend"`` the credit is ``all``: a blended step executes every active
    rule's pick in proportion to its firing strength, so each is credited by it (FQL;
    docs/design.md, "Continuous actions")."""
    out = {**_STRUCTURE_DEFAULTS, **SELECTION_DEFAULTS.get(selection, {})}
    if inference == "blend":
        out["credit"] = "all"
    return out



def _check_actions(actions) -> tuple[tuple[float, ...], ...]:
    """``Config.actions`` as a tuple of float tuples, checked: at least 2 distinct
    finite points of one dimension count."""
    try:
        points = tuple(tuple(float(v) for v in p) for p in actions)
    except (TypeError, ValueError):
        raise ValueError(f"Config.actions must be a sequence of points (sequences of "
                         f"numbers), got {actions!r}") from None
    if len(points) < 2:
        raise ValueError(f"Config.actions needs at least 2 points, got {points!r}")
    dims = {len(p) for p in points}
    if len(dims) != 1 or 0 in dims:
        raise ValueError(f"Config.actions' points must all have the same number (>= 1) "
                         f"of action values, got {points!r}")
    if not all(math.isfinite(v) for p in points for v in p):
        raise ValueError(f"Config.actions must be finite, got {points!r}")
    if len(set(points)) != len(points):
        raise ValueError(f"Config.actions has repeated points: {points!r}")
    return points


@struct.dataclass
class Params:
    """Numeric hyperparameters of one learner (each leaf may have a learner axis).

    alpha: TD step (Eq. 12); beta: q step (Eq. 7); gamma: discount; lambda_: trace
    decay (Eq. 6); chi: fitness rate (Eq. 10); eta, nu, dq0: accuracy scale,
    sharpness and tolerance (Eq. 9); p_mut: GA mutation probability; epsilon:
    egreedy exploration; xcs_eps: xcs's q shift; f_init, q_init: initial fitness
    and q; phi_min: a rule is active when phi_m > phi_min; q_max: q is clipped to
    [-q_max, q_max] (a guard against divergence); explore_final: with a decaying
    ``Config.explore``, the exploration rate of the last block as a fraction of the
    first's; env: the environment's numbers (None: the env's own).
    """

    # alpha, gamma, lambda_, chi and epsilon: from a random search of the egreedy
    # baseline (README, "Does ... learn"), rounded and re-checked; the paper mode
    # learns with none of the values searched.
    alpha: Any = 0.2
    beta: Any = 1.0
    gamma: Any = 0.8
    lambda_: Any = 0.75
    chi: Any = 0.6
    eta: Any = 1.0
    nu: Any = 1.0
    dq0: Any = 1e-4
    p_mut: Any = 0.1
    epsilon: Any = 0.1
    xcs_eps: Any = 0.01
    f_init: Any = 0.5
    q_init: Any = 0.0
    phi_min: Any = 0.0
    q_max: Any = 100.0
    explore_final: Any = 0.0
    env: Any = None


# (low, high, low_open, high_open) of every learner field (env fields: env.check_params).
_RANGES = {
    "alpha": (0.0, 1.0, True, False), "beta": (0.0, 1.0, True, False),
    "gamma": (0.0, 1.0, False, False), "lambda_": (0.0, 1.0, False, False),
    "chi": (0.0, 1.0, True, False), "eta": (0.0, math.inf, True, True),
    "nu": (0.0, math.inf, False, True), "dq0": (0.0, math.inf, False, True),
    "p_mut": (0.0, 1.0, False, False), "epsilon": (0.0, 1.0, False, False),
    "xcs_eps": (0.0, math.inf, True, True), "f_init": (0.0, math.inf, False, True),
    "q_init": (-math.inf, math.inf, True, True), "phi_min": (0.0, 1.0, False, True),
    "q_max": (0.0, math.inf, True, True), "explore_final": (0.0, 1.0, False, False),
}


def _check_range(path, value, rng):
    lo, hi, lo_open, hi_open = rng
    bad = (value < lo) | (value > hi)
    if lo_open:
        bad |= value == lo
    if hi_open:
        bad |= value == hi
    if np.any(bad):
        v = np.asarray(value)[np.asarray(bad)].flat[0].item() if np.ndim(value) else value.item()
        allowed = f"{'(' if lo_open else '['}{lo}, {hi}{')' if hi_open else ']'}"
        raise ValueError(f"params.{path} = {v!r} is outside its range {allowed}")


def _check_leaf(path, leaf, num_learners, want_bool=None, shape=()):
    """A leaf is a number (or a bool where ``want_bool``) that is finite, of the
    default's ``shape`` (a scalar for most) or ``(num_learners,) + shape``; returns
    (value, batched?)."""
    try:
        value = np.asarray(leaf)
    except Exception as err:  # e.g. a tracer
        raise TypeError(f"params.{path} must be a number or array, got {leaf!r}") from err
    if value.dtype == object or not (np.issubdtype(value.dtype, np.number)
                                     or value.dtype == bool):
        raise TypeError(f"params.{path} must be numeric, got {leaf!r}")
    if want_bool is True and value.dtype != bool:
        raise TypeError(f"params.{path} must be a bool (True/False), got {leaf!r}")
    if want_bool is False and value.dtype == bool:
        raise TypeError(f"params.{path} must be a number, got the bool {leaf!r}")
    shape = tuple(shape)
    batched = value.ndim == len(shape) + 1 and value.shape[1:] == shape and (
        num_learners is None or value.shape[0] == num_learners)
    if value.shape != shape and not batched:
        one = "a scalar" if not shape else f"of shape {shape}"
        want = (num_learners if num_learners is not None else "N",) + shape
        want = "(" + ", ".join(map(str, want)) + ("," if len(want) == 1 else "") + ")"
        raise ValueError(f"params.{path} must be {one} or have shape {want}, "
                         f"got shape {value.shape}")
    if value.dtype != bool and not np.all(np.isfinite(value)):
        v = value[~np.isfinite(value)].flat[0].item() if value.ndim else value.item()
        raise ValueError(f"params.{path} = {v!r} is not finite")
    return value, batched


def env_leaves(tree, prefix="env"):
    """[(path, leaf)] of an env params pytree (``env.fov``, ...), in tree order."""
    import jax
    flat, _ = jax.tree_util.tree_flatten_with_path(tree)
    out = []
    for path, leaf in flat:
        name = ".".join(str(getattr(k, "name", getattr(k, "key", getattr(k, "idx", k))))
                        for k in path)
        out.append((f"{prefix}.{name}" if name else prefix, leaf))
    return out


def env_defaults(env):
    """One learner's env numbers: the env's params class built with its own defaults
    (so ``env.params`` may itself hold per-learner arrays), or ``env.params``."""
    try:
        own = type(env.params)()
    except TypeError:
        return env.params
    import jax
    return own if jax.tree.structure(own) == jax.tree.structure(env.params) else env.params


def check_learner_params(params: Params, num_learners: int | None = None) -> dict[str, bool]:
    """The learner fields of ``params`` checked on the host, before anything compiles
    (the first half of :func:`fqjax.validate_params`); returns {field: batched?}.

    A leaf is a scalar (shared by all learners) or has shape ``(num_learners,)`` and
    lies in its field's range; ``q_init`` lies within the q guard. Raises
    ValueError/TypeError naming the field and the value."""
    if not isinstance(params, Params):
        raise TypeError(f"params must be fqjax.Params, got {type(params).__name__}")
    batched = {}
    for f in dataclasses.fields(params):
        if f.name == "env":
            continue
        value, batched[f.name] = _check_leaf(f.name, getattr(params, f.name), num_learners,
                                             want_bool=False)
        _check_range(f.name, value.astype(np.float64), _RANGES[f.name])
    q_init, q_max = np.broadcast_arrays(np.asarray(params.q_init, np.float64),
                                        np.asarray(params.q_max, np.float64))
    outside = np.abs(q_init) > q_max
    if np.any(outside):
        raise ValueError(f"params.q_init = {q_init[outside].flat[0].item()!r} is outside "
                         "[-q_max, q_max] (the q guard)")
    return batched


def check_env_params(params: Params, num_learners: int | None, env) -> dict[str, bool]:
    """``params.env`` checked against ``env`` (an environment object, not a name: the
    second half of :func:`fqjax.validate_params`, which resolves it); returns
    {``env.path``: batched?}.

    ``params.env = None`` means ``env.params``. Every leaf must be a finite number, or a
    bool where ``env``'s default is a bool (a number is never read as a bool, nor a bool
    as a number), of the default's shape, optionally with a leading learner axis; then
    ``env.check_params`` checks the numbers. Raises ValueError/TypeError naming the
    field and the value."""
    import jax
    env_params = env.params if params.env is None else params.env
    want, got = jax.tree.structure(env.params), jax.tree.structure(env_params)
    if want != got:
        given = dict(env_leaves(env_params))
        for path, _ in env_leaves(env.params):      # name the first leaf that is not a number
            if path not in given:
                value = env_params
                for part in path.split(".")[1:]:
                    value = getattr(value, part, value[part] if isinstance(value, dict)
                                    and part in value else None)
                raise TypeError(f"params.{path} must be a number or array, got {value!r}")
        raise TypeError(f"params.env must have the structure of {type(env).__name__}'s "
                        f"params ({type(env.params).__name__}), got "
                        f"{type(env_params).__name__}")
    defaults = dict(env_leaves(env_defaults(env)))
    batched = {}
    for path, leaf in env_leaves(env_params):
        default = np.asarray(defaults[path])
        _, batched[path] = _check_leaf(path, leaf, num_learners,
                                       want_bool=default.dtype == bool, shape=default.shape)
    env.check_params(env_params)
    return batched
