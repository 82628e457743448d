"""Where a search lives: its Optuna study (the embedded ``DIR/study.db`` or a shared
RDB URL), checked to be this tune file's; the folder's guard (``DIR/tune.toml``); and
the configurations told so far. Who runs which configuration is
:mod:`fqjax.studies.claims`'s."""
from __future__ import annotations

import hashlib
from pathlib import Path

from fqjax.studies import claims
from fqjax.studies.tune.optuna_parts import make_pruner, quiet, require_optuna
from fqjax.studies.tune.spec import SOURCE, Tune, TuneError


def _redact(url: str) -> str:
    """``url`` with its password hidden (for messages)."""
    try:
        from sqlalchemy.engine import make_url
        return make_url(url).render_as_string(hide_password=True)
    except Exception:  # noqa: BLE001  (a message only)
        return "<storage URL>"


def _check_source(spec: Tune, study, url: str):
    """Marks a new study as this tune file's (the SHA-256 of its text); refuses a
    study made otherwise or from another file."""
    sha = hashlib.sha256(spec.source.encode()).hexdigest()
    have = study.user_attrs.get(SOURCE)
    if have is None and study.trials:
        raise TuneError(f"the study {spec.name!r} in {_redact(url)} was not made by fqjax tune; "
                        "use another [tune] name")
    if have is not None and have != sha:
        raise TuneError(f"the study {spec.name!r} in {_redact(url)} was made from another tune "
                        f"file; use another [tune] name (or storage) for {spec.path}")
    if have is None:
        study.set_user_attr(SOURCE, sha)


def open_study(spec: Tune, out: Path, storage: str | None):
    """The study (created, or loaded and checked to be this file's) and whether its
    storage is the embedded one."""
    optuna = require_optuna()
    embedded = storage is None
    url = f"sqlite:///{(out / 'study.db').resolve()}" if embedded else storage
    kw = {"engine_kwargs": {"connect_args": {"timeout": 60}}} if url.startswith("sqlite") else {}
    if not embedded:
        kw.update(heartbeat_interval=claims.HEARTBEAT_S, grace_period=claims.GRACE_S,
                  heartbeat_stale_trial_callback=claims.heartbeat_stale)
    try:
        with quiet():
            rdb = optuna.storages.RDBStorage(url, **kw)
            study = optuna.create_study(storage=rdb, study_name=spec.name, direction="maximize",
                                        pruner=make_pruner(spec), load_if_exists=True)
    except Exception as err:  # noqa: BLE001  (sqlalchemy's, the driver's, optuna's)
        raise TuneError(f"storage {_redact(url)}: {type(err).__name__}: {err}") from None
    _check_source(spec, study, url)
    return study, embedded, _redact(url)


def finished(spec: Tune, study):
    """{k: the told trial} of the configurations told so far."""
    from optuna.trial import TrialState
    by_k = {}
    for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.PRUNED)):
        k = t.user_attrs.get(claims.K)
        if k is not None and k < spec.trials:
            by_k.setdefault(k, t)
    return by_k


def check_folder(spec: Tune, out: Path):
    """Refuses a folder that holds another search (its ``tune.toml`` differs)."""
    guard = out / "tune.toml"
    if guard.exists() and guard.read_text() != spec.source:
        raise TuneError(f"{out} holds a different search (tune.toml differs from "
                        f"{spec.path}); use a new folder")
