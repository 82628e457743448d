"""A learner's best FCS as a portable file (:mod:`fqjax.portable.deploy`'s format).

``fcs_dict(result, i)`` gives the file's content; ``save_fcs`` writes it (atomic).
"""
from __future__ import annotations

import dataclasses

import jax
import numpy as np

from fqjax.config import env_leaves
from fqjax.env import actions
from fqjax.env.registry import resolve, spec
from fqjax.portable import deploy


def _plain(x):
    x = np.asarray(x)
    if x.ndim:
        return x.tolist()
    return bool(x) if x.dtype == bool else x.item()


def fcs_dict(result, i: int) -> dict:
    """The portable-file content of learner ``i``'s best FCS of the last block: the
    partitions with the env's names, the rules, the config, learner i's params and
    the env it was trained on (its ``make_env`` spec and learner i's env numbers)."""
    c, env = result.config, resolve(result.env)
    learner = {f.name: _plain(np.asarray(getattr(result.params, f.name))[i])
               for f in dataclasses.fields(result.params) if f.name != "env"}
    env_numbers = {path[4:]: _plain(np.asarray(x)[i]) for path, x in env_leaves(
        jax.device_get(result.params.env))}
    labels = [deploy.set_labels(len(row), j, getattr(env, "set_labels", None))
              for j, row in enumerate(c.centers)]
    return deploy.to_dict(
        c.centers, c.membership, c.tnorm, c.plateau, dataclasses.asdict(c),
        winners=result.best_fcs[i], q=result.state.q[i], dq=result.state.dq[i],
        fitness=result.state.fitness[i], fired=result.state.fired[i],
        meta={"learner_id": int(result.learner_ids[i]), "key": np.asarray(result.key).tolist(),
              "best_payoff": float(result.best_payoff[i])},
        inputs=list(env.obs_names), commands=list(actions.command_names(env, c)), labels=labels,
        env={"spec": spec(env), "params": env_numbers}, params=learner,
        action_names=list(env.action_names) if actions.is_continuous(env) else None)


def save_fcs(path, result, i: int):
    """Saves learner ``i``'s best FCS as a portable JSON file (atomic)."""
    deploy.save(path, fcs_dict(result, i))
