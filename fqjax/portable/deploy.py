"""Run a trained FCS anywhere NumPy runs: no JAX needed (``import fqjax.deploy``).

A portable FCS file (JSON, :data:`FORMAT` version :data:`VERSION`) holds the
fuzzy partitions with the env's input names and set labels, the rule grid, the
env's command names, the winners and each individual's q, Delta q, fitness, how
often each rule fired, the config and the learner's params it came from, and
the environment it was trained on (its ``make_env`` spec and numbers; for an env with
continuous actions the commands' points are ``config["actions"]``). ``load``
checks the version, the keys and every shape, and fails with
:class:`FCSFileError` naming what is wrong; version 1 files (chase-ball, before
environments had names) still load. :class:`Controller` maps observations
(``f32[inputs]``, in the env's units) to command indices, or to continuous actions
(``Controller.action``: the blend of the winners' points), as the trained FCS does in
JAX (``fqjax.core.fuzzy`` + ``fqjax.core.fcs``; tested on random
observations).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

FORMAT = "fqjax-fcs"
VERSION = 2
#: Versions ``load`` reads (1: chase-ball files written before environments had names).
READS = (1, 2)
#: Chase-ball's names, for version 1 files.
COMMANDS = ("MOVE_FORWARD", "LEFT_FORWARD", "RIGHT_FORWARD", "LEFT_TURN", "RIGHT_TURN", "STOP")
INPUTS = ("distance", "ball_angle", "goal_angle")
LABELS = (("NEAR", "MEDIUM", "FAR"), ("RIGHT", "AHEAD", "LEFT"), ("RIGHT", "AHEAD", "LEFT"))
#: Labels of n sets of an input with no names of its own (ascending centres).
GENERIC_LABELS = {2: ("LOW", "HIGH"), 3: ("LOW", "MEDIUM", "HIGH"),
                  4: ("VERY_LOW", "LOW", "HIGH", "VERY_HIGH"),
                  5: ("VERY_LOW", "LOW", "MEDIUM", "HIGH", "VERY_HIGH")}
GAUSSIAN_CUTOFF = 1e-6
F32 = np.float32


class FCSFileError(ValueError):
    """A portable FCS file is missing, truncated, of another version or inconsistent."""


def set_labels(n_sets: int, input_index: int, env_labels=None):
    """Linguistic labels of an input's sets (ascending centres): the env's own
    (``env.set_labels[i]``, chase-ball's NEAR/MEDIUM/FAR ...) when it names that
    many sets, else LOW/MEDIUM/HIGH-style labels (S0, S1, ... beyond five)."""
    if env_labels is not None and input_index < len(env_labels) \
            and len(env_labels[input_index]) == n_sets:
        return list(env_labels[input_index])
    return list(GENERIC_LABELS.get(n_sets, [f"S{j}" for j in range(n_sets)]))


def memberships(x, centers, shape="triangle", plateau=0.2):
    """Memberships ``f32[K, B]`` of inputs ``x`` f32[B]: the same formulas as
    ``fqjax.core.fuzzy.memberships`` (strong partitions with shoulders)."""
    x = np.asarray(x, F32)
    c = np.asarray(centers, F32).reshape(-1, 1)
    if shape == "gaussian":
        gaps = c[1:] - c[:-1]
        sigma = F32(0.5) * np.concatenate([gaps[:1], np.minimum(gaps[:-1], gaps[1:]), gaps[-1:]])
        g = np.exp(F32(-0.5) * np.square((np.clip(x, c[0], c[-1]) - c) / sigma))
        g = np.where(g >= F32(GAUSSIAN_CUTOFF), g, F32(0))
        return (g / g.sum(axis=0)).astype(F32)
    big = F32(1e30)
    left = np.concatenate([c[:1] - big, c[:-1]])
    right = np.concatenate([c[1:], c[-1:] + big])
    lo_r, hi_r, lo_f, hi_f = left, c, c, right
    if shape == "trapezoid":
        p = F32(plateau)
        lo_r, hi_r = lo_r + p * (hi_r - lo_r), hi_r - p * (hi_r - lo_r)
        lo_f, hi_f = lo_f + p * (hi_f - lo_f), hi_f - p * (hi_f - lo_f)
    with np.errstate(over="ignore", invalid="ignore"):
        rise = (x - lo_r) / (hi_r - lo_r)
        fall = (hi_f - x) / (hi_f - lo_f)
    return np.clip(np.minimum(rise, fall), F32(0), F32(1)).astype(F32)


@dataclass
class FCS:
    """A loaded FCS (NumPy arrays)."""

    centers: list          # per input, ascending centres
    membership: str
    tnorm: str
    inference: str
    plateau: float
    winners: np.ndarray    # i32[rules]
    q: np.ndarray          # f32[rules, actions]
    dq: np.ndarray
    fitness: np.ndarray
    fired: np.ndarray      # i32[rules]
    config: dict
    meta: dict
    inputs: list = None    # the env's input names
    commands: list = None  # the env's command names
    labels: list = None    # per input, its sets' labels
    env: dict = None       # {"spec": make_env arguments, "params": the env's numbers}
    params: dict = None    # the learner's numeric params (alpha, ..., xcs_eps)
    action_names: list = None  # continuous actions: the env's action dimensions

    @property
    def num_rules(self) -> int:
        return self.winners.shape[0]

    @property
    def num_actions(self) -> int:
        return len(self.commands)

    @property
    def actions(self):
        """``f32[K, dims]``: the commands' points of a continuous-action FCS
        (``config["actions"]``), else None."""
        points = self.config.get("actions")
        return None if points is None else np.asarray(points, F32)


class Controller:
    """Observation -> command, NumPy only. ``command(obs)`` takes f32[inputs] or
    f32[B, inputs]."""

    def __init__(self, fcs: FCS):
        self.fcs = fcs
        self.onehot = (fcs.winners[:, None] == np.arange(fcs.num_actions)[None]).astype(F32)

    def firing_strengths(self, obs):
        obs = np.atleast_2d(np.asarray(obs, F32))
        f = self.fcs
        if obs.shape[1] != len(f.centers):
            raise ValueError(f"obs must have {len(f.centers)} inputs {tuple(f.inputs)}, got "
                             f"shape {obs.shape}")
        mus = [memberships(obs[:, i], c, f.membership, f.plateau)
               for i, c in enumerate(f.centers)]
        delta = mus[0]
        for mu in mus[1:]:
            if f.tnorm == "product":
                delta = (delta[:, None] * mu[None, :]).reshape(-1, obs.shape[0])
            else:
                delta = np.minimum(delta[:, None], mu[None, :]).reshape(-1, obs.shape[0])
        delta = np.where(delta >= np.finfo(F32).tiny, delta, F32(0))
        total = delta.sum(axis=0)
        safe = np.where(total > 0, total, F32(1))
        return np.where(total > 0, delta / safe, F32(1.0 / delta.shape[0])).astype(F32)

    def command(self, obs):
        """Command index (i32) per observation, by the FCS's inference mode."""
        if self.fcs.inference == "blend":
            raise ValueError("a 'blend' FCS outputs a mix of its winners' commands, not a "
                             "command index; use action(obs) (continuous actions) or "
                             "blend_weights(obs) and the commands' own values")
        single = np.asarray(obs).ndim == 1
        phi = self.firing_strengths(obs)                         # [rules, B]
        if self.fcs.inference == "max":
            a = self.fcs.winners[np.argmax(phi, axis=0)]
        else:
            votes = (phi[:, None, :] * self.onehot[:, :, None]).sum(axis=0)
            a = np.argmax(votes, axis=0)
        a = a.astype(np.int32)
        return int(a[0]) if single else a


    def blend_weights(self, obs):
        """``f32[K]`` (or ``f32[B, K]``): each command's share of a blended output,
        ``sum_m phi_m [w_m = k]`` (``fqjax.core.fcs.blend_weights``)."""
        single = np.asarray(obs).ndim == 1
        phi = self.firing_strengths(obs)                         # [rules, B]
        w = (phi[:, None, :] * self.onehot[:, :, None]).sum(axis=0).T.astype(F32)
        return w[0] if single else w

    def action(self, obs):
        """The continuous action ``f32[dims]`` (or ``f32[B, dims]``) of an FCS over
        command points (``config["actions"]``): the blend ``sum_m phi_m a_{w_m}``, or
        the voted (max) command's point (``fqjax.core.fcs.mix_points``)."""
        points = self.fcs.actions
        if points is None:
            raise ValueError("this FCS chooses among discrete commands "
                             f"{tuple(self.fcs.commands)}: use command(obs)")
        single = np.asarray(obs).ndim == 1
        if self.fcs.inference == "blend":
            w = np.atleast_2d(self.blend_weights(obs))
            u = (w[:, :, None] * points[None]).sum(axis=1).astype(F32)
        else:
            u = points[np.atleast_1d(self.command(obs))]
        return u[0] if single else u


def _require(cond, msg):
    if not cond:
        raise FCSFileError(msg)


def _names(value, what, n=None):
    _require(isinstance(value, list) and value and all(isinstance(v, str) and v for v in value)
             and len(set(value)) == len(value),
             f"FCS file: {what} must be a list of distinct non-empty names, got {value!r}")
    _require(n is None or len(value) == n, f"FCS file: {what} has {len(value)} names, "
             f"expected {n}")
    return list(value)


def _check_head(d):
    """The format and version (returned) and the top-level keys."""
    _require(isinstance(d, dict), "FCS file: top level must be a JSON object")
    _require(d.get("format") == FORMAT, f"FCS file: format must be {FORMAT!r}, "
             f"got {d.get('format')!r}")
    version = d.get("version")
    _require(version in READS and not isinstance(version, bool),
             f"FCS file: version {version!r} is not supported (this fqjax reads versions "
             f"{', '.join(map(str, READS))})")
    for key in ("partitions", "rules", "config"):
        _require(key in d, f"FCS file: missing key {key!r}")
    return version


def _centers(parts, version):
    """partitions.centers: per input >= 2 finite, ascending centres, fit for float32."""
    _require(isinstance(parts, dict) and isinstance(parts.get("centers"), list)
             and parts["centers"], "FCS file: partitions.centers must list the inputs' centres")
    _require(version >= 2 or len(parts["centers"]) == 3,
             "FCS file: a version 1 file has 3 inputs (partitions.centers)")
    centers = []
    for i, c in enumerate(parts["centers"]):
        _require(isinstance(c, list) and len(c) >= 2 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            for v in c),
            f"FCS file: partitions.centers[{i}] must be >= 2 finite numbers, got {c!r}")
        _require(all(b > a for a, b in zip(c, c[1:])),
                 f"FCS file: partitions.centers[{i}] must be strictly ascending, got {c}")
        # The inference runs in float32: the centres must fit it and stay apart in it.
        big = [v for v in c if abs(v) > float(np.finfo(F32).max)]
        _require(not big, f"FCS file: partitions.centers[{i}] has values outside the range "
                 f"of float32: {big[:3]}")
        c32 = np.asarray(c, F32)
        _require(bool(np.all(c32[1:] > c32[:-1])),
                 f"FCS file: partitions.centers[{i}] must be strictly ascending in float32, "
                 f"got {c}")
        centers.append([float(v) for v in c])
    return centers


def _names_and_env(d, parts, version, centers):
    """(inputs, commands, set labels, env, params) of a version 2 file, or chase-ball's
    for version 1."""
    if version < 2:
        labels = [list(x) if len(x) == len(c) else set_labels(len(c), i)
                  for i, (x, c) in enumerate(zip(LABELS, centers))]
        return list(INPUTS), list(COMMANDS), labels, {"spec": {"name": "chase_ball"}}, {}
    inputs = _names(parts.get("inputs"), "partitions.inputs", len(centers))
    commands = _names(d.get("commands"), "commands")
    labels = parts.get("labels")
    _require(isinstance(labels, list) and len(labels) == len(centers),
             "FCS file: partitions.labels must list each input's set labels")
    labels = [_names(lab, f"partitions.labels[{i}]", len(c))
              for i, (lab, c) in enumerate(zip(labels, centers))]
    env = d.get("env", {})
    _require(isinstance(env, dict), "FCS file: env must be a JSON object")
    params = d.get("params", {})
    _require(isinstance(params, dict) and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in params.values()),
        "FCS file: params must map names to numbers")
    return inputs, commands, labels, env, params


def _rule_arrays(rules, m: int, k: int) -> dict:
    """rules.winners, q, dq, fitness, fired: shapes, finite, in their dtype's range,
    whole numbers where integer, winners command indices."""
    _require(isinstance(rules, dict), "FCS file: rules must be a JSON object")
    arrays = {}
    for name, shape, dtype in (("winners", (m,), np.int32), ("q", (m, k), F32),
                               ("dq", (m, k), F32), ("fitness", (m, k), F32),
                               ("fired", (m,), np.int64)):
        _require(name in rules, f"FCS file: rules.{name} is missing")
        try:
            a = np.asarray(rules[name], dtype=np.float64)
        except (TypeError, ValueError):
            raise FCSFileError(f"FCS file: rules.{name} must be numbers") from None
        _require(a.shape == shape, f"FCS file: rules.{name} has shape {a.shape}, "
                 f"expected {shape} for {m} rules and {k} commands")
        _require(np.all(np.isfinite(a)), f"FCS file: rules.{name} has non-finite values")
        info = np.iinfo(dtype) if np.issubdtype(dtype, np.integer) else np.finfo(dtype)
        bad = (a < info.min) | (a > info.max)
        _require(not np.any(bad), f"FCS file: rules.{name} has values outside the range of "
                 f"{np.dtype(dtype).name}: {a[bad][:3].tolist()}")
        if np.issubdtype(dtype, np.integer):
            _require(np.all(a == np.round(a)), f"FCS file: rules.{name} must be whole numbers, "
                     f"got {a[a != np.round(a)][:3].tolist()}")
        arrays[name] = a.astype(dtype)
    _require(np.all((arrays["winners"] >= 0) & (arrays["winners"] < k)),
             f"FCS file: rules.winners must be command indices in [0, {k})")
    return arrays


def _check_points(points, k: int):
    """config.actions (continuous actions): None, or k points of one length, finite."""
    if points is None:
        return
    _require(isinstance(points, (list, tuple)) and len(points) == k and all(
        isinstance(p, (list, tuple)) and p and len(p) == len(points[0]) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            for v in p) for p in points),
        f"FCS file: config.actions must list {k} points (one per command) of finite "
        f"numbers, got {points!r}")


def from_dict(d) -> FCS:
    """Checks and converts the JSON content of an FCS file."""
    version = _check_head(d)
    parts = d["partitions"]
    centers = _centers(parts, version)
    membership = parts.get("membership")
    _require(membership in ("triangle", "trapezoid", "gaussian"),
             f"FCS file: partitions.membership {membership!r} is unknown")
    tnorm = parts.get("tnorm")
    _require(tnorm in ("product", "min"), f"FCS file: partitions.tnorm {tnorm!r} is unknown")
    _require(isinstance(d["config"], dict), "FCS file: config must be a JSON object")
    inference = d["config"].get("inference")
    _require(inference in ("vote", "max", "blend"),
             f"FCS file: config.inference {inference!r} is unknown")
    inputs, commands, labels, env, params = _names_and_env(d, parts, version, centers)
    _check_points(d["config"].get("actions"), len(commands))
    action_names = d.get("action_names")
    if action_names is not None:
        action_names = _names(action_names, "action_names",
                              len(d["config"]["actions"][0]) if d["config"].get("actions")
                              else None)
    arrays = _rule_arrays(d["rules"], int(np.prod([len(c) for c in centers])), len(commands))
    return FCS(centers=centers, membership=membership, tnorm=tnorm, inference=inference,
               plateau=float(parts.get("plateau", 0.2)), config=d["config"],
               meta=d.get("meta", {}), inputs=inputs, commands=commands, labels=labels,
               env=env, params=params, action_names=action_names, **arrays)


def load(path) -> FCS:
    """Reads and checks a portable FCS file."""
    try:
        with open(path) as f:
            text = f.read()
    except OSError as err:
        raise FCSFileError(f"FCS file {path}: {err.strerror}") from err
    try:
        d = json.loads(text)
    except json.JSONDecodeError as err:
        raise FCSFileError(f"FCS file {path} is not valid JSON (truncated?): {err}") from None
    return from_dict(d)


def to_dict(centers, membership, tnorm, plateau, config: dict, winners, q, dq, fitness,
            fired, meta=None, *, inputs=INPUTS, commands=COMMANDS, labels=None, env=None,
            params=None, action_names=None) -> dict:
    """The content of a version-2 FCS file (see the module docstring); the names
    default to chase-ball's; ``action_names`` (continuous actions: the env's action
    dimensions) is written where given."""
    if labels is None:
        labels = [set_labels(len(c), i, LABELS if tuple(inputs) == INPUTS else None)
                  for i, c in enumerate(centers)]
    return {
        "format": FORMAT, "version": VERSION,
        "partitions": {"centers": [[float(v) for v in c] for c in centers],
                       "membership": membership, "tnorm": tnorm, "plateau": float(plateau),
                       "inputs": list(inputs), "labels": [list(x) for x in labels]},
        "commands": list(commands),
        "rules": {"winners": np.asarray(winners).astype(int).tolist(),
                  "q": np.asarray(q, np.float64).tolist(),
                  "dq": np.asarray(dq, np.float64).tolist(),
                  "fitness": np.asarray(fitness, np.float64).tolist(),
                  "fired": np.asarray(fired).astype(int).tolist()},
        "config": config, "env": env or {}, "params": params or {}, "meta": meta or {},
        **({} if action_names is None else {"action_names": list(action_names)}),
    }


def save(path, d: dict):
    """Writes an FCS file atomically (complete or absent), after checking it loads."""
    from fqjax import files  # standard library only, like this module
    from_dict(d)
    with files.atomic_open(path) as f:
        json.dump(d, f, indent=1)
