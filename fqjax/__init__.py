"""fqjax: accuracy-based fuzzy Q-learning (Gu & Hu), vectorised in JAX, on any task.

Names are re-exported lazily (PEP 562), so that ``fqjax.deploy`` imports without
JAX and ``fqjax.core`` (the paper's equations) without any environment. Importing
fqjax gives JAX one CPU device per core when nobody chose a count and JAX has
not started yet (:mod:`fqjax.cpu`).
"""
from __future__ import annotations

import importlib
import importlib.util

__version__ = "0.2.0"

_EXPORTS = {
    # structure, params, environments
    "Config": "fqjax.config",
    "Params": "fqjax.config",
    "MODES": "fqjax.config",
    "default_params": "fqjax.config",
    "validate_params": "fqjax.config",
    "default_config": "fqjax.partitions",
    "Environment": "fqjax.env",
    "make_env": "fqjax.env",
    "register_env": "fqjax.env",
    # the paper's equations (fqjax.core)
    "memberships": "fqjax.core.fuzzy",
    "firing_strengths": "fqjax.core.fuzzy",
    "rule_strengths": "fqjax.core.fuzzy",
    "accuracy": "fqjax.core.fitness",
    "update_fitness": "fqjax.core.fitness",
    "select_winners": "fqjax.core.ga",
    # one learner, the population trainer, the greedy test
    "LearnerState": "fqjax.learner",
    "init": "fqjax.learner",
    "run_trial": "fqjax.learner",
    "train": "fqjax.trainer",
    "Result": "fqjax.trainer",
    "evaluate": "fqjax.trainer",
    "make_train": "fqjax.pure",
    "load_result": "fqjax.result_file",
    "ResultFileError": "fqjax.result_file",
    "test_fcs": "fqjax.trainer",
    "rollout": "fqjax.greedy",
    "Rollout": "fqjax.greedy",
    # learned rules
    "save_fcs": "fqjax.portable.rules",
    "rule_table": "fqjax.portable.rules",
    "population_summary": "fqjax.portable.rules",
    # sweeps and seed studies
    "sweep": "fqjax.studies.sweeps",
    "load_sweep": ("fqjax.studies.sweeps", "load"),
    "parse_sweep": ("fqjax.studies.sweeps", "parse"),
    "SweepError": "fqjax.studies.sweeps",
    "read_results": "fqjax.studies.results",
    "ResultsError": "fqjax.studies.results",
    "seed_study": ("fqjax.studies.seeds", "study"),
    "seed_report": ("fqjax.studies.seeds", "report"),
    "bootstrap_mean_ci": "fqjax.studies.stats",
    "wilson_ci": "fqjax.studies.stats",
    "probability_of_improvement": "fqjax.studies.stats",
    # hyperparameter search (needs optuna: fqjax[tune])
    "tune": "fqjax.studies.tune",
    "load_tune": ("fqjax.studies.tune", "load"),
    "parse_tune": ("fqjax.studies.tune", "parse"),
    "TuneError": "fqjax.studies.tune",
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
    if importlib.util.find_spec("jax") is not None:
        from fqjax import cpu as _cpu
        _cpu.configure()
except ImportError:
    pass
