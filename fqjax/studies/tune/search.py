"""The search loop (:func:`run`): the folder and the study opened, batches of
configurations claimed (:mod:`fqjax.studies.claims`), trained and told until none is
left, and, once every configuration is told, the outputs written by the process that
told the last (:mod:`fqjax.studies.tune.confirm`)."""
from __future__ import annotations

import math
import time
from pathlib import Path

from fqjax import files
from fqjax.studies import claims
from fqjax.studies.tune.confirm import write_outputs
from fqjax.studies.tune.optuna_parts import distributions, make_sampler, quiet, require_optuna
from fqjax.studies.tune.spec import RESULT, Tune, point_of
from fqjax.studies.tune.storage import check_folder, finished, open_study
from fqjax.studies.tune.training import evaluate_batch
from fqjax.studies.tune.tune_file import load


def _tell(study, entries, results, log):
    """Each configuration's result to its Optuna trial (pruned, or its value)."""
    from optuna.exceptions import UpdateFinishedTrialError
    from optuna.trial import TrialState
    for trial, k, _ in entries:
        res = results[k]
        try:
            trial.set_user_attr(RESULT, res)
            if "pruned_at" in res:
                study.tell(trial, state=TrialState.PRUNED)
            else:
                study.tell(trial, res["value"])
        except UpdateFinishedTrialError:    # taken for gone (a stalled heartbeat)
            log(f"trial {trial.number} (configuration {k}) was failed by another "
                "process meanwhile; its queued copy counts instead")


def _log_batch(spec: Tune, study, entries, results, seconds, log):
    """A batch's progress line: its configurations, how many were pruned, its time,
    the configurations told so far and the best value yet."""
    from optuna.trial import TrialState
    done = finished(spec, study)
    best = max((t for t in done.values() if t.state == TrialState.COMPLETE),
               key=lambda t: (t.value, -t.user_attrs[claims.K]), default=None)
    ks = sorted(k for _, k, _ in entries)
    log(f"batch {ks[0] // spec.batch + 1}/{math.ceil(spec.trials / spec.batch)}: "
        f"configurations {', '.join(map(str, ks))}: "
        f"{sum('pruned_at' in results[k] for k in ks)} pruned, "
        f"{seconds:.1f} s; {len(done)}/{spec.trials} told"
        + (f", best {best.value:.4f} (configuration {best.user_attrs[claims.K]})"
           if best else ""))


def best_value(spec: Tune, study):
    """The best value of the configurations told so far (None before any)."""
    from optuna.trial import TrialState
    values = [t.value for t in finished(spec, study).values() if t.state == TrialState.COMPLETE]
    return max(values, default=None)


def _search(spec: Tune, study, owner, embedded: bool, heartbeat, log, on_batch=None):
    """Claims batches of configurations until none is left, runs and tells each."""
    dists = distributions(spec)
    pruning = spec.pruner != "none"
    while True:
        got = claims.claim(study, owner, dists, lambda s: make_sampler(spec, s), spec.seed,
                           spec.trials, spec.batch, embedded,
                           on_trial=heartbeat.add if heartbeat else None)
        if not got:
            return
        t0 = time.perf_counter()
        entries = [(t, k, point_of(spec, t.params)) for t, k in got]
        results = evaluate_batch(spec, entries, pruning)
        _tell(study, entries, results, log)
        if heartbeat:
            heartbeat.clear()
        _log_batch(spec, study, entries, results, time.perf_counter() - t0, log)
        if on_batch is not None:
            on_batch({k: results[k] for _, k, _ in entries}, best_value(spec, study))


def run(spec: Tune, out, storage: str | None = None, log=None, on_batch=None):
    """Runs (or resumes, or joins) the search of ``spec`` into folder ``out``; returns
    the summary (``out/summary.json``), or None when configurations are still
    running in other processes (the last process to finish writes the outputs).

    ``storage``: an Optuna RDB URL (``postgresql://...``) shared by the processes of
    several hosts; default ``out/study.db`` (SQLite). ``log(line)`` gets progress;
    ``on_batch({configuration: its result, e.g. {"value": ...} or {"pruned_at": ...}},
    best value so far)`` each batch run here (the trackers' metrics).
    """
    require_optuna()
    log = log or (lambda line: None)
    out = Path(out)
    check_folder(spec, out)          # before touching anything
    out.mkdir(parents=True, exist_ok=True)
    owner = claims.Owner(out)
    heartbeat = None
    try:
        with quiet():
            with owner.claim_lock():
                check_folder(spec, out)
                if not (out / "tune.toml").exists():
                    files.write_text(out / "tune.toml", spec.source)
                study, embedded, where = open_study(spec, out, storage)
            if not embedded:
                heartbeat = claims.Heartbeat(study._storage)
            _search(spec, study, owner, embedded, heartbeat, log, on_batch)
            done = finished(spec, study)
            if len(done) < spec.trials:
                log(f"{spec.trials - len(done)} configuration(s) still run in other processes; "
                    "the last process to finish writes the outputs (or run this again later)")
                return None
            with owner.claim_lock():
                return write_outputs(spec, out, study, done, where, log)
    finally:
        if heartbeat:
            heartbeat.close()
        owner.close()


def tune(file, out, storage: str | None = None, log=None, on_batch=None):
    """Runs (or resumes, or joins) a tune file (a path, or a parsed :class:`Tune`) into
    ``out``; returns the summary dict, or None while other processes still run
    configurations. See :func:`run`."""
    spec = file if isinstance(file, Tune) else load(file)
    return run(spec, out, storage, log, on_batch)
