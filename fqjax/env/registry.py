"""Environments by name: ``make_env``, ``register_env``, ``resolve``, ``spec``."""
from __future__ import annotations

import importlib

from fqjax.env.protocol import check_env


def spec(env) -> dict:
    """The ``make_env`` arguments recorded for ``env`` (at least its name)."""
    s = getattr(env, "spec", None)
    return dict(s) if isinstance(s, dict) else {"name": str(getattr(env, "name", type(env).__name__))}


#: Names ``make_env`` knows besides any gymnax id (``gymnax.registered_envs``).
BUILTIN = ("chase_ball", "inverted_pendulum")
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
    ``"inverted_pendulum"`` (brax's, ``fqjax_envs.brax_control.BraxControlEnv``),
    any gymnax id: with discrete actions (``"CartPole-v1"``, ``"MountainCar-v0"``,
    ``"Acrobot-v1"``, ...) through ``fqjax_envs.GymnaxEnv``, with continuous ones
    (``"Pendulum-v1"``, ``"MountainCarContinuous-v0"``) through
    ``fqjax_envs.GymnaxContinuousEnv``, a name given to
    :func:`register_env`, or ``"package.module:Factory"``. ``kwargs`` go to the
    env's constructor (e.g. ``max_steps``)."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"env name must be a non-empty string, got {name!r}")
    if name == "chase_ball":
        from fqjax_envs.chase_ball import ChaseBall
        return ChaseBall(**kwargs)
    if name == "inverted_pendulum":
        from fqjax_envs.brax_control import BraxControlEnv
        return BraxControlEnv(name, **kwargs)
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
    from fqjax_envs.gymnax_env import make_gymnax
    return make_gymnax(name, **kwargs)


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
