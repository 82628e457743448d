"""What a run gives back: :class:`Result` (host NumPy arrays, learners first), and
:func:`load_result` for a saved one."""
from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from fqjax.config import Config, Params
from fqjax.learner.state import LearnerState
from fqjax.portable import deploy, rules
from fqjax.results.fcs import fcs_dict
from fqjax.results.files import read_result, save_result


@dataclasses.dataclass
class Result:
    """What ``train`` returns (host NumPy arrays; leading axis = learners)."""

    payoff: np.ndarray       # f32[N, trials] normalised trial payoff in [0, 1]
    success: np.ndarray      # bool[N, trials]
    steps: np.ndarray        # i32[N, trials] environment steps each trial took
    best_fcs: np.ndarray     # i32[N, rules] winners of the best trial of the last block
    best_payoff: np.ndarray  # f32[N] its payoff (config.best="retest": mean re-test payoff)
    state: LearnerState      # final learner state, leaves with a leading N axis
    config: Config
    params: Params           # the params as used (every leaf broadcast to [N])
    key: np.ndarray          # the root key
    learner_ids: np.ndarray  # i32[N]
    env: Any = None          # the environment trained on
    retest_steps: np.ndarray | None = None  # i64[N] env steps of best="retest"'s re-test
    #                                         (each distinct FCS of the last block once)

    @property
    def num_learners(self) -> int:
        return self.payoff.shape[0]

    def block_mean(self, name: str = "payoff") -> np.ndarray:
        """f32[N, blocks]: per-learner mean of ``payoff``/``success``/``steps`` per block."""
        x = np.asarray(getattr(self, name), np.float64)
        return x.reshape(x.shape[0], self.config.blocks, self.config.trials_per_block).mean(-1)

    def rule_table(self, i: int, sort: str | None = None):
        """Learner ``i``'s best FCS as linguistic rules (see ``fqjax.portable.rules``)."""
        return rules.rule_table(deploy.from_dict(fcs_dict(self, i)), sort)

    def learner_key(self, i: int):
        return jax.random.fold_in(jnp.asarray(self.key), int(self.learner_ids[i]))

    def save(self, path) -> None:
        """Writes the run to ``path`` (``.npz``, atomic); ``fqjax.load_result`` reads it
        back, and ``fqjax.train(None, init=...)`` continues it bit-identically."""
        save_result(path, self)


def load_result(path, env=None) -> Result:
    """Reads and checks a result file (:mod:`fqjax.results.files`); returns the
    :class:`Result`. ``env``: the environment (default: rebuilt from the file's spec
    with ``fqjax.make_env``)."""
    return Result(**read_result(path, env))
