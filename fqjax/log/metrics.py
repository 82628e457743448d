"""What the trackers log, as plain numbers and strings: a block's payoff and success
with their 95% intervals and its learner-steps/s, the run's config and params, the
versions."""
from __future__ import annotations

import dataclasses
import platform

import numpy as np

from fqjax.config import env_leaves
from fqjax.studies import stats
from fqjax.version import __version__


def block_metrics(out, seconds: float) -> dict[str, float]:
    """A block's (``BlockOutput``) mean payoff and success rate over the learners, each
    with its 95% bootstrap interval (the intervals of ``blocks.csv``: the same
    per-learner block means and resamples), the live learner-steps and their rate
    over ``seconds``."""
    pay = np.asarray(out.payoff, np.float64).mean(axis=1)
    suc = np.asarray(out.success, np.float64).mean(axis=1)
    mean, lo, hi = stats.bootstrap_mean_ci(np.stack([pay, suc], axis=1))
    steps = int(np.asarray(out.steps, np.int64).sum())
    return {"payoff": float(mean[0]), "payoff_lo": float(lo[0]), "payoff_hi": float(hi[0]),
            "success": float(mean[1]), "success_lo": float(lo[1]), "success_hi": float(hi[1]),
            "learner_steps": float(steps), "block_seconds": float(seconds),
            "learner_steps_per_s": steps / max(seconds, 1e-9)}


def _value(x):
    """A leaf as a number or a short string: one value if every learner shares it,
    else its range."""
    a = np.asarray(x)
    if a.size == 0:
        return "[]"
    if a.ndim == 0 or bool(np.all(a == a.reshape(-1)[0])):
        v = a.reshape(-1)[0].item()
        return v if isinstance(v, (int, float, bool)) else str(v)
    return f"{a.min().item():g}..{a.max().item():g} over {a.shape[0]} learners"


def run_params(config=None, params=None, env=None, **info) -> dict:
    """The config's fields (``config.NAME``), the params (``params.NAME``, environment
    numbers ``params.env.NAME``), the env's name and anything in ``info``, flat."""
    flat = {k: v for k, v in info.items() if v is not None}
    if env is not None:
        flat["env"] = getattr(env, "name", str(env))
    if config is not None:
        for f in dataclasses.fields(config):
            v = getattr(config, f.name)
            flat[f"config.{f.name}"] = v if isinstance(v, (int, float, bool, str)) or v is None \
                else str(v)
    if params is not None:
        for f in dataclasses.fields(params):
            if f.name == "env":
                for path, leaf in env_leaves(params.env):
                    flat[f"params.{path}"] = _value(leaf)
            else:
                flat[f"params.{f.name}"] = _value(getattr(params, f.name))
    return {k: ("None" if v is None else v) for k, v in flat.items()}


def versions(tracker: str | None = None, module=None) -> dict[str, str]:
    """fqjax's, JAX's, Python's and the tracker library's versions."""
    import jax
    import jaxlib
    out = {"version.fqjax": __version__, "version.jax": jax.__version__,
           "version.jaxlib": jaxlib.__version__, "version.python": platform.python_version()}
    if tracker is not None:
        out[f"version.{tracker}"] = getattr(module, "__version__", "?")
    return out
