"""Experiment trackers for fqjax runs: MLflow, TensorBoard and W&B, each through its own
library (``pip install 'fqjax[track]'``).

Each tracker is a ``train`` callback that logs every block's payoff and success (with
95% intervals) and learner-steps/s while the run goes on::

    with fqjax.log.mlflow("runs/mine") as log:           # OUT/mlflow.db, mlflow ui
        log.log_run(config, params, env, learners=1000, seed=0)
        result = fqjax.train(0, config, params, 1000, env, callback=log)
        log.log_outputs("runs/mine")                     # tables, figures, fcs.json

``fqjax train/sweep/seeds/tune --log mlflow|tensorboard|wandb`` does the same.
"""
from fqjax.log.trackers import (
    KINDS,
    MLflow,
    TensorBoard,
    Tracker,
    Wandb,
    closing,
    open_trackers,
)


def mlflow(out="runs", **kw) -> MLflow:
    """An MLflow run (:class:`MLflow`): ``out``, ``tracking_uri``, ``experiment``,
    ``run_name``."""
    return MLflow(out, **kw)


def tensorboard(out="runs", **kw) -> TensorBoard:
    """TensorBoard event files in ``out/tensorboard`` (:class:`TensorBoard`)."""
    return TensorBoard(out, **kw)


def wandb(out="runs", **kw) -> Wandb:
    """A W&B run in ``out/wandb``, offline unless logged in (:class:`Wandb`)."""
    return Wandb(out, **kw)


__all__ = ["KINDS", "MLflow", "TensorBoard", "Tracker", "Wandb", "closing", "mlflow",
           "open_trackers", "tensorboard", "wandb"]
