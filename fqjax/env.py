"""The environment protocol: what fqjax's learner and trainer call, and ``make_env``.

An environment is a stateless object holding a few static facts and pure
functions, in the style of gymnax and brax: whatever changes during a trial lives
in an explicit *state* pytree, and every number that configures the task lives in
an explicit *params* pytree (a ``flax.struct`` dataclass), passed last, so that a
batch of learners can differ in any of them. fqjax never imports an environment
module; it calls these members (see "Writing an environment" in the README, and
``tests/test_user_env.py`` for a complete one written from this page alone).

Randomness is handed in, never drawn from a global: each function that may be
random gets a ``key`` (raw ``u32[2]`` key data, as ``jax.random`` accepts), and an
env that prefers standard normals drawn for it says how many (``noise_size``,
``reset_noise_size``) and gets them as ``noise`` (``f32[size]``, drawn from the
same ``key`` stream by the trainer; ``f32[0]`` when the size is 0). Use one or
the other.

Batching: fqjax runs thousands of learners with the learner axis *last*. An env
whose ``reset``/``step``/``payoff``/``success`` accept trailing batch axes on every
argument (``batched = True``, as chase-ball does for speed) is called directly;
otherwise (the default) fqjax ``vmap``\\ s them over the trailing axes, so an env
author writes every function for one environment. The start functions
(``random_start``, ``test_start``) are always written for one environment.
"""
from __future__ import annotations

import importlib
from typing import Any, Protocol, Sequence, runtime_checkable

import jax
import jax.numpy as jnp

#: Members an environment must have (the protocol below); checked by check_env.
REQUIRED = ("name", "obs_names", "command_names", "max_steps", "params", "obs_bounds",
            "check_params", "random_start", "test_start", "num_test_starts", "reset", "step",
            "payoff", "success")


@runtime_checkable
class Environment(Protocol):
    """The interface of an fqjax environment (attributes, then pure functions).

    Attributes:
      name: the env's name (``make_env(name)`` rebuilds a registered one).
      obs_names: names of the observation's inputs; the observation is
        ``f32[len(obs_names)]`` and the FCS has one fuzzy partition per input.
      command_names: names of the discrete commands; a command is an index into it.
      max_steps: the trial length in steps (static). Reaching it is a time-limit
        *truncation*: SARSA bootstraps there; only ``terminal`` ends without one.
      params: the default numeric params (a pytree; each leaf a number or bool).
      num_test_starts: how many start states the greedy test uses (and the
        ``Config(start="paper")`` schedule cycles through, trial t using
        ``test_start(t % num_test_starts)``).
      noise_size, reset_noise_size: standard normals per step / per reset the
        trainer draws for the env (optional, default 0).
      batched: ``reset``/``step``/``payoff``/``success`` take trailing batch axes
        (optional, default False: fqjax vmaps them).
      absorbing: stepping a terminal state leaves it unchanged with reward 0
        (optional, default False: fqjax freezes a finished learner's env state
        with ``where``).
      spec: ``dict`` of ``make_env`` arguments that rebuild this env, recorded in
        results and FCS files (optional).

    Functions (``key`` first, ``params`` last; see the module docstring for keys,
    noise and batching):
      obs_bounds(params) -> ((low, high), ...) per input: the declared range, for
        :func:`fqjax.default_config`'s partitions (``inf`` for unbounded inputs).
      check_params(params) -> None: host-side checks of the env's numbers (each leaf
        a scalar or ``f32[N]``); raise ``ValueError`` naming ``env.FIELD``, the value
        and what is allowed. fqjax has already checked that every leaf is a finite
        number (or a bool where the default is a bool) of a valid shape.
      random_start(key, params) -> start: a random start state spec (any pytree).
      test_start(index, key, params) -> start: the index-th start of the greedy
        test (``index`` a traced int; ``key`` for envs whose test starts are random).
      reset(start, key, noise, params) -> (state, obs f32[inputs]).
      step(state, command, key, noise, params) -> (state, obs, reward f32[],
        terminal bool[]): one control step on command index ``command`` (i32[]).
      payoff(state, params) -> f32[] in [0, 1]: the trial's normalised payoff,
        from its final state (1 = the best possible trial).
      success(state, params) -> bool[]: the trial achieved the task.
      step_blend(state, weights, key, noise, params) (optional): a step on the
        convex mix ``weights f32[commands]`` of the commands (``inference="blend"``).
    """

    name: str
    obs_names: Sequence[str]
    command_names: Sequence[str]
    max_steps: int
    params: Any
    num_test_starts: int

    def obs_bounds(self, params) -> Sequence[tuple[float, float]]: ...

    def check_params(self, params) -> None: ...

    def random_start(self, key, params): ...

    def test_start(self, index, key, params): ...

    def reset(self, start, key, noise, params): ...

    def step(self, state, command, key, noise, params): ...

    def payoff(self, state, params): ...

    def success(self, state, params): ...


def check_env(env) -> None:
    """Checks that ``env`` has the protocol's members, with an error naming the first
    one missing or malformed (host-side, before anything compiles)."""
    missing = [m for m in REQUIRED if not hasattr(env, m)]
    if missing:
        raise TypeError(f"env {type(env).__name__} lacks {missing}: an fqjax environment "
                        "needs the members of fqjax.env.Environment (README, 'Writing an "
                        "environment')")
    for attr in ("obs_names", "command_names"):
        names = tuple(getattr(env, attr))
        if not names or not all(isinstance(n, str) and n for n in names):
            raise ValueError(f"env.{attr} must be a non-empty sequence of names, got {names!r}")
        if len(set(names)) != len(names):
            raise ValueError(f"env.{attr} has repeated names: {names!r}")
    for attr in ("max_steps", "num_test_starts"):
        value = getattr(env, attr)
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"env.{attr} must be a positive int, got {value!r}")
    for attr in ("noise_size", "reset_noise_size"):
        value = getattr(env, attr, 0)
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise ValueError(f"env.{attr} must be an int >= 0, got {value!r}")


def spec(env) -> dict:
    """The ``make_env`` arguments recorded for ``env`` (at least its name)."""
    s = getattr(env, "spec", None)
    return dict(s) if isinstance(s, dict) else {"name": str(getattr(env, "name", type(env).__name__))}


# -- calling an env on learner-last batches --------------------------------------


def _vmap_trailing(fn, batch_ndim: int, in_axes):
    """``fn`` vmapped over ``batch_ndim`` trailing axes (in_axes: -1 or None per arg)."""
    for _ in range(batch_ndim):
        fn = jax.vmap(fn, in_axes=in_axes, out_axes=-1)
    return fn


def _batched(env) -> bool:
    return bool(getattr(env, "batched", False))


def reset(env, start, key, noise, params, batch_ndim: int):
    """``env.reset`` on arguments with ``batch_ndim`` trailing batch axes."""
    if batch_ndim == 0 or _batched(env):
        return env.reset(start, key, noise, params)
    return _vmap_trailing(env.reset, batch_ndim, -1)(start, key, noise, params)


def step(env, state, command, key, noise, params, batch_ndim: int):
    """``env.step`` (``command`` i32[B...]) on learner-last batches."""
    if batch_ndim == 0 or _batched(env):
        return env.step(state, command, key, noise, params)
    return _vmap_trailing(env.step, batch_ndim, -1)(state, command, key, noise, params)


def step_blend(env, state, weights, key, noise, params, batch_ndim: int):
    """``env.step_blend`` (``weights`` f32[commands, B...]) on learner-last batches."""
    if batch_ndim == 0 or _batched(env):
        return env.step_blend(state, weights, key, noise, params)
    return _vmap_trailing(env.step_blend, batch_ndim, -1)(state, weights, key, noise, params)


def payoff(env, state, params, batch_ndim: int):
    if batch_ndim == 0 or _batched(env):
        return env.payoff(state, params)
    return _vmap_trailing(env.payoff, batch_ndim, -1)(state, params)


def success(env, state, params, batch_ndim: int):
    if batch_ndim == 0 or _batched(env):
        return jnp.asarray(env.success(state, params), bool)
    return jnp.asarray(_vmap_trailing(env.success, batch_ndim, -1)(state, params), bool)


def random_start(env, key, params, batch_ndim: int):
    """``env.random_start`` per learner (always written for one env)."""
    return _vmap_trailing(env.random_start, batch_ndim, -1)(key, params)


def test_start(env, index, key, params, batch_ndim: int):
    """``env.test_start(index, ...)`` per learner; ``index`` is shared."""
    return _vmap_trailing(lambda k, p: env.test_start(index, k, p), batch_ndim, -1)(key, params)


# -- the named environments -------------------------------------------------------

#: Names ``make_env`` knows besides any gymnax id (``gymnax.registered_envs``).
BUILTIN = ("chase_ball",)
_REGISTRY: dict = {}


def register_env(name: str, factory) -> None:
    """Makes ``make_env(name, **kw)`` (and so sweep files' ``env = "name"``, ``fqjax
    train --env``, saved results) build ``factory(**kw)``. A name of the form
    ``"package.module:Factory"`` works without registering, in any process."""
    if not isinstance(name, str) or not name or ":" in name:
        raise ValueError(f"env name must be a non-empty string without ':', got {name!r}")
    if name in BUILTIN:
        raise ValueError(f"{name!r} is a built-in env name")
    if not callable(factory):
        raise TypeError(f"factory must be callable, got {factory!r}")
    _REGISTRY[name] = factory


def make_env(name: str, **kwargs):
    """An environment by name: ``"chase_ball"`` (the paper's task, ``fqjax_envs.ChaseBall``),
    any gymnax id with discrete actions (``"CartPole-v1"``, ``"MountainCar-v0"``,
    ``"Acrobot-v1"``, ...) through ``fqjax_envs.GymnaxEnv``, a name given to
    :func:`register_env`, or ``"package.module:Factory"``. ``kwargs`` go to the
    env's constructor (e.g. ``max_steps``)."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"env name must be a non-empty string, got {name!r}")
    if name == "chase_ball":
        from fqjax_envs.chase_ball import ChaseBall
        return ChaseBall(**kwargs)
    if name in _REGISTRY:
        return _checked(_REGISTRY[name](**kwargs))
    if ":" in name:
        module, _, attr = name.partition(":")
        try:
            factory = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as err:
            raise ValueError(f"env {name!r}: cannot import {attr!r} from {module!r} "
                             f"({err})") from None
        return _checked(factory(**kwargs))
    try:
        gymnax = importlib.import_module("gymnax")
    except ImportError:
        raise ValueError(f"unknown env {name!r}: fqjax knows {list(BUILTIN)}, names given to "
                         "fqjax.register_env, 'module:Factory', and, with gymnax installed "
                         "(pip install 'fqjax[gymnax]'), gymnax's ids") from None
    if name not in gymnax.registered_envs:
        raise ValueError(f"unknown env {name!r}; known: {list(BUILTIN)}, "
                         f"{sorted(_REGISTRY)} (fqjax.register_env), 'module:Factory', and "
                         f"gymnax's {sorted(gymnax.registered_envs)}")
    from fqjax_envs.gymnax_env import GymnaxEnv
    return GymnaxEnv(name, **kwargs)


def _checked(env):
    check_env(env)
    return env


def resolve(env):
    """``env`` itself, a name for :func:`make_env`, or a spec dict (``{"name": ...}``);
    None gives chase-ball."""
    if env is None:
        return make_env("chase_ball")
    if isinstance(env, str):
        return make_env(env)
    if isinstance(env, dict):
        kw = dict(env)
        return make_env(kw.pop("name"), **kw)
    check_env(env)
    return env
