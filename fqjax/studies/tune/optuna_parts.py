"""The Optuna side of a search, built from a :class:`~fqjax.studies.tune.spec.Tune`:
the searched distributions, the sampler, the pruner, and Optuna imported (lazily: only
``fqjax tune`` needs it) and kept quiet."""
from __future__ import annotations

import contextlib
import warnings

from fqjax.studies.tune.spec import PRUNERS, SAMPLERS, Tune, TuneError


def require_optuna():
    """The ``optuna`` module, or a TuneError saying how to install it."""
    try:
        import optuna
    except ImportError:
        raise TuneError("fqjax tune needs optuna: pip install 'fqjax[tune]'") from None
    return optuna


@contextlib.contextmanager
def quiet():
    """Optuna's log at WARNING and its experimental, future and heartbeat warnings
    off, for the ``with`` block."""
    optuna = require_optuna()
    level = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            warnings.simplefilter("ignore", FutureWarning)
            warnings.filterwarnings("ignore", message="Heartbeat of storage is supposed")
            yield
    finally:
        optuna.logging.set_verbosity(level)


def distributions(spec: Tune) -> dict:
    """The Optuna distributions of ``[search]``."""
    optuna = require_optuna()
    out = {}
    for key, d in spec.search.items():
        if "choices" in d:
            out[key] = optuna.distributions.CategoricalDistribution(d["choices"])
        else:
            out[key] = optuna.distributions.FloatDistribution(d["low"], d["high"], log=d["log"],
                                                              step=d["step"])
    return out


def make_sampler(spec: Tune, seed: int):
    """The file's sampler (``[tune] sampler`` with the ``[sampler]`` keyword
    arguments) seeded with ``seed``; a TuneError naming ``[sampler]`` if Optuna
    refuses them."""
    optuna = require_optuna()
    cls = getattr(optuna.samplers, SAMPLERS[spec.sampler])
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return cls(seed=seed, **spec.sampler_kw)
    except (TypeError, ValueError, ImportError) as err:
        raise TuneError(f"{spec.path}: [sampler] {spec.sampler}: {err}") from None


def make_pruner(spec: Tune):
    """The file's pruner (``[tune] pruner`` with the ``[pruner]`` keyword
    arguments); a TuneError naming ``[pruner]`` if Optuna refuses them."""
    optuna = require_optuna()
    cls = getattr(optuna.pruners, PRUNERS[spec.pruner])
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return cls(**spec.pruner_kw)
    except (TypeError, ValueError) as err:
        raise TuneError(f"{spec.path}: [pruner] {spec.pruner}: {err}") from None
