"""fqjax: accuracy-based fuzzy Q-learning (Gu & Hu), vectorised in JAX, on any task.

The package in layers, each importing only the ones below it (docs/design.md;
``tests/test_layers.py`` checks it): ``core`` (the paper's equations) and the base
modules ``files``, ``plotting``, ``version``, ``testing``, ``xla_options`` → ``portable`` (FCS files
and rules, NumPy only) → the spec, in three layers: ``config`` (with ``keys``) →
``env`` → ``defaults`` → then ``learner`` → ``results`` → ``population`` →
``studies`` → ``app`` (the command line, reports, figures, bench).

Names are re-exported lazily (PEP 562), so that ``fqjax.deploy`` imports without
JAX and ``fqjax.core`` (the paper's equations) without any environment. Importing
fqjax gives JAX one CPU device per core when nobody chose a count and JAX has
not started yet (:mod:`fqjax.population.devices`), and lets XLA:CPU compile the
trainer's small loops into one kernel each (:mod:`fqjax.xla_options`; the same
bits, faster).
"""
from __future__ import annotations

import importlib
import importlib.util

from fqjax.version import __version__

_EXPORTS = {
    # structure, params, environments
    "Config": "fqjax.config",
    "Params": "fqjax.config",
    "MODES": "fqjax.config",
    "default_params": "fqjax.defaults",
    "validate_params": "fqjax.env.validate",
    "default_config": "fqjax.studies.resolution",
    "resolution_pilot": "fqjax.studies.resolution",
    "Pilot": "fqjax.studies.resolution",
    "Environment": "fqjax.env.protocol",
    "make_env": "fqjax.env.registry",
    "register_env": "fqjax.env.registry",
    # the paper's equations (fqjax.core)
    "memberships": "fqjax.core.fuzzy",
    "firing_strengths": "fqjax.core.fuzzy",
    "rule_strengths": "fqjax.core.fuzzy",
    "accuracy": "fqjax.core.fitness",
    "update_fitness": "fqjax.core.fitness",
    "select_winners": "fqjax.core.ga",
    "wheel_weights": "fqjax.core.ga",
    # one learner, the population trainer, the greedy test
    "LearnerState": "fqjax.learner.state",
    "init": "fqjax.learner.state",
    "run_trial": "fqjax.learner.trial",
    "train": "fqjax.population.train",
    "Result": "fqjax.results.result",
    "evaluate": "fqjax.population.evaluate",
    "make_train": "fqjax.learner.protocol",
    "compiler_options": "fqjax.xla_options",
    "load_result": "fqjax.results.result",
    "ResultFileError": "fqjax.results.files",
    "Checkpoint": "fqjax.results.checkpoint",
    "CheckpointError": "fqjax.results.checkpoint",
    "Interrupted": "fqjax.results.checkpoint",
    "test_fcs": "fqjax.population.evaluate",
    "retest": "fqjax.population.evaluate",
    "rollout": "fqjax.results.rollout",
    "Rollout": "fqjax.learner.rollout",
    # learned rules
    "save_fcs": "fqjax.results.fcs",
    "rule_table": "fqjax.portable.rules",
    "population_summary": "fqjax.portable.rules",
    # sweeps and seed studies
    "sweep": "fqjax.studies.sweeps",
    "load_sweep": ("fqjax.studies.sweeps", "load"),
    "parse_sweep": ("fqjax.studies.sweeps", "parse"),
    "SweepError": "fqjax.studies.sweeps",
    "read_results": "fqjax.studies.tables",
    "ResultsError": "fqjax.studies.tables",
    "seed_study": ("fqjax.studies.seeds", "study"),
    "seed_report": ("fqjax.studies.seeds", "report"),
    "bootstrap_mean_ci": "fqjax.studies.stats",
    "wilson_ci": "fqjax.studies.stats",
    "probability_of_improvement": "fqjax.studies.stats",
    # what study scripts share (sweeps/): atomic files, figures, the machine
    "write_json": "fqjax.files",
    "write_text": "fqjax.files",
    "pyplot": "fqjax.plotting",
    "save_figure": ("fqjax.plotting", "save"),
    "block_curves": "fqjax.plotting",
    "machine_facts": "fqjax.population.devices",
    # hyperparameter search (needs optuna: fqjax[tune])
    "tune": "fqjax.studies.tune",
    "load_tune": ("fqjax.studies.tune", "load"),
    "parse_tune": ("fqjax.studies.tune", "parse"),
    "TuneError": "fqjax.studies.tune",
}

__all__ = sorted(_EXPORTS) + ["__version__", "log"]


#: Subpackages reached as attributes (``fqjax.log.mlflow(...)``), imported on first use.
_SUBPACKAGES = {"log": "fqjax.log"}


def __getattr__(name):
    if name in _SUBPACKAGES:
        value = importlib.import_module(_SUBPACKAGES[name])
        globals()[name] = value
        return value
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
        from fqjax import xla_options as _xla_options
        from fqjax.population import devices as _devices
        _devices.configure()
        _xla_options.configure_small_loops(_devices.PLANNED, _devices.cores())
except ImportError:
    pass
