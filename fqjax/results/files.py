"""Saved runs, the file format: ``Result.save(path)`` and ``fqjax.load_result(path)``.

A result file is one NumPy ``.npz`` archive (written atomically: complete or absent)
holding every array of a :class:`fqjax.Result` losslessly (payoffs, successes,
steps, best FCSs, the final learner state, the params of every learner, the root
key and learner ids; the re-test's env steps where ``best="retest"`` ran one) and a JSON header: the format and version, the config, the
environment's ``make_env`` spec and the fqjax version. ``load_result`` checks the
format, the version, every array's presence, shape and dtype, and fails with
:class:`ResultFileError` naming the problem. A loaded result continues
bit-identically: ``fqjax.train(None, init=fqjax.load_result(path))``.
"""
from __future__ import annotations

import dataclasses
import json

import jax
import numpy as np

from fqjax.config import Config, Params, env_leaves
from fqjax.env.registry import resolve, spec
from fqjax import files
from fqjax.learner.state import LearnerState
from fqjax.version import __version__

FORMAT = "fqjax-result"
VERSION = 1
_STATE = ("q", "dq", "fitness", "winners", "fired")


class ResultFileError(ValueError):
    """A result file is missing, damaged, of another version or inconsistent."""


def _require(cond, msg):
    if not cond:
        raise ResultFileError(msg)


def save_result(path, result) -> None:
    """Writes ``result`` (a :class:`fqjax.Result`) to ``path`` (``.npz``), atomically."""
    env = resolve(result.env)
    header = {"format": FORMAT, "version": VERSION, "fqjax": __version__,
              "config": dataclasses.asdict(result.config), "env": spec(env),
              "learners": int(result.num_learners)}
    arrays = {"payoff": result.payoff, "success": result.success, "steps": result.steps,
              "best_fcs": result.best_fcs, "best_payoff": result.best_payoff,
              "key": np.asarray(result.key), "learner_ids": result.learner_ids}
    if getattr(result, "retest_steps", None) is not None:
        arrays["retest_steps"] = np.asarray(result.retest_steps, np.int64)
    for name in _STATE:
        arrays[f"state.{name}"] = np.asarray(getattr(result.state, name))
    params = jax.device_get(result.params)
    for f in dataclasses.fields(params):
        if f.name != "env":
            arrays[f"params.{f.name}"] = np.asarray(getattr(params, f.name))
    for path_, leaf in env_leaves(params.env):
        arrays[f"params.{path_}"] = np.asarray(leaf)
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), np.uint8)
    with files.atomic_path(path) as tmp:
        with files._open(tmp, "wb") as f:   # (tests swap in a full disk)
            np.savez(f, **arrays)      # uncompressed: 10,000 learners write in a blink


def _read_archive(path):
    """(header dict, {name: array}) of a result file, the format and version checked."""
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise ResultFileError(f"result file {path}: no such file") from None
    except Exception as err:  # a truncated or foreign file: zipfile / pickle errors
        raise ResultFileError(f"result file {path} is not a readable .npz archive "
                              f"(truncated?): {err}") from None
    _require("header" in data, f"result file {path}: no header (not an fqjax result)")
    try:
        head = json.loads(bytes(data.pop("header")).decode())
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise ResultFileError(f"result file {path}: the header is not valid JSON") from None
    _require(isinstance(head, dict) and head.get("format") == FORMAT,
             f"result file {path}: format must be {FORMAT!r}")
    _require(head.get("version") == VERSION, f"result file {path}: version "
             f"{head.get('version')!r} is not supported (this fqjax reads {VERSION})")
    return head, data


def _config_and_env(path, head, env):
    """The run's Config and env (rebuilt from the file's spec unless given)."""
    try:
        cfg = dict(head["config"])
        cfg["centers"] = tuple(tuple(r) for r in cfg["centers"])
        config = Config(**cfg)
    except (KeyError, TypeError, ValueError) as err:
        raise ResultFileError(f"result file {path}: bad config: {err}") from None
    if env is None:
        try:
            env = resolve(dict(head["env"]))
        except (KeyError, TypeError, ValueError) as err:
            raise ResultFileError(f"result file {path}: cannot rebuild its env {head.get('env')}"
                                  f" ({err}); pass env=") from None
    env = resolve(env)
    _require(spec(env).get("name") == head["env"].get("name"),
             f"result file {path}: trained on {head['env'].get('name')!r}, not "
             f"{spec(env).get('name')!r}")
    return config, env


def _check_arrays(path, data, n, config):
    """Every array of the run is present with its shape and dtype."""
    trials, m, k = config.num_trials, config.num_rules, config.num_actions
    want = {"payoff": ((n, trials), np.float32), "success": ((n, trials), np.bool_),
            "steps": ((n, trials), np.int32), "best_fcs": ((n, m), np.int32),
            "best_payoff": ((n,), np.float32), "key": ((2,), np.uint32),
            "learner_ids": ((n,), np.int32), "state.q": ((n, m, k), np.float32),
            "state.dq": ((n, m, k), np.float32), "state.fitness": ((n, m, k), np.float32),
            "state.winners": ((n, m), np.uint8)}
    for name, (shape, dtype) in want.items():
        _require(name in data, f"result file {path}: array {name!r} is missing")
        a = data[name]
        _require(a.shape == shape and a.dtype == dtype, f"result file {path}: {name} is "
                 f"{a.dtype}{list(a.shape)}, expected {np.dtype(dtype).name}{list(shape)}")
    _require("retest_steps" not in data or (data["retest_steps"].shape == (n,) and
                                            data["retest_steps"].dtype == np.int64),
             f"result file {path}: retest_steps must be int64[{n}]")
    _require("state.fired" in data and data["state.fired"].shape == (n, m),
             f"result file {path}: state.fired must have shape {(n, m)}")


def _params(path, data, n, env) -> Params:
    """Every learner's params (learner and env leaves, each with a leading N axis)."""
    learner = {}
    for f in dataclasses.fields(Params):
        if f.name == "env":
            continue
        name = f"params.{f.name}"
        _require(name in data and data[name].shape == (n,),
                 f"result file {path}: {name} must have shape ({n},)")
        learner[f.name] = data[name]
    leaves, tree = jax.tree.flatten(env.params)
    paths = [p for p, _ in env_leaves(env.params)]
    env_leaf = []
    for p_, default in zip(paths, leaves):
        name = f"params.{p_}"
        shape = (n,) + np.shape(default)
        _require(name in data and data[name].shape == shape,
                 f"result file {path}: {name} must have shape {shape} for {spec(env)['name']}")
        env_leaf.append(data[name])
    return Params(**learner, env=jax.tree.unflatten(tree, env_leaf))


def read_result(path, env=None) -> dict:
    """Reads and checks a result file; returns the fields of a :class:`fqjax.Result`
    (``fqjax.load_result`` builds it). ``env``: the environment (default: rebuilt
    from the file's spec with ``fqjax.make_env``)."""
    head, data = _read_archive(path)
    config, env = _config_and_env(path, head, env)
    n = int(head["learners"])
    _check_arrays(path, data, n, config)
    state = LearnerState(**{s: data[f"state.{s}"] for s in _STATE})
    return dict(payoff=data["payoff"], success=data["success"], steps=data["steps"],
                best_fcs=data["best_fcs"], best_payoff=data["best_payoff"], state=state,
                config=config, params=_params(path, data, n, env), key=data["key"],
                learner_ids=data["learner_ids"], env=env,
                retest_steps=data.get("retest_steps"))
