"""fqjax: accuracy-based fuzzy Q-learning (Gu & Hu), vectorised in JAX.

Names are re-exported lazily (PEP 562) so that ``fqjax.deploy`` can be imported
without JAX. When JAX and brax are installed, importing fqjax also registers the
``chase_ball`` environment with brax.
"""
from __future__ import annotations

import importlib
import importlib.util

__version__ = "0.1.0"

_EXPORTS = {
    "Config": "fqjax.config",
    "Params": "fqjax.config",
    "MODES": "fqjax.config",
    "default_params": "fqjax.config",
    "validate_params": "fqjax.config",
    "memberships": "fqjax.fuzzy",
    "firing_strengths": "fqjax.fuzzy",
    "rule_strengths": "fqjax.fuzzy",
    "accuracy": "fqjax.fitness",
    "update_fitness": "fqjax.fitness",
    "LearnerState": "fqjax.learner",
    "init": "fqjax.learner",
    "run_trial": "fqjax.learner",
    "select_winners": "fqjax.ga",
    "train": "fqjax.trainer",
    "Result": "fqjax.trainer",
    "test_fcs": "fqjax.trainer",
    "rollout": "fqjax.greedy",
    "Rollout": "fqjax.greedy",
    "save_fcs": "fqjax.rules",
    "rule_table": "fqjax.rules",
    "population_summary": "fqjax.rules",
    "sweep": "fqjax.sweeps",
    "load_sweep": ("fqjax.sweeps", "load"),
    "parse_sweep": ("fqjax.sweeps", "parse"),
    "SweepError": "fqjax.sweeps",
    "read_results": "fqjax.results",
    "ResultsError": "fqjax.results",
    "seed_study": ("fqjax.seeds", "study"),
    "seed_report": ("fqjax.seeds", "report"),
    "bootstrap_mean_ci": "fqjax.stats",
    "wilson_ci": "fqjax.stats",
    "probability_of_improvement": "fqjax.stats",
}

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'fqjax' has no attribute {name!r}")
    module, attr = module if isinstance(module, tuple) else (module, name)
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__():
    return __all__


try:  # a missing (or broken) JAX must not stop `import fqjax.deploy`
    if importlib.util.find_spec("jax") is not None and importlib.util.find_spec("brax") is not None:
        import envs as _envs  # noqa: F401  (registers "chase_ball" with brax)
except ImportError:
    pass
