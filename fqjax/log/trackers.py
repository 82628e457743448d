"""The trackers: MLflow, TensorBoard (tensorboardX) and W&B, each written through its
own library. A :class:`Tracker` is a ``train`` callback (``callback=tracker``: one row
of metrics per block, while the run goes on) with three more calls: ``log_run`` (the
config, params and versions), ``log_metrics`` (any numbers at a step) and
``log_outputs`` (a folder's tables, figures, report and FCS as artifacts)."""
from __future__ import annotations

import contextlib
import importlib
import netrc
import os
import re
import time
from pathlib import Path

from fqjax.log.metrics import block_metrics, run_params, versions
from fqjax.version import __version__

#: Each tracker's library and the extra that installs it.
LIBRARIES = {"mlflow": "mlflow", "tensorboard": "tensorboardX", "wandb": "wandb"}
INSTALL = "pip install 'fqjax[track]'"
#: What ``log_outputs`` leaves out of a run folder: the loadable run files (large:
#: every learner's state), the checkpoint, and the trackers' own stores.
SKIP = {"result.npz", "test.npz", "checkpoint.npz", "mlflow.db", "mlartifacts", "tensorboard",
        "wandb"}


def require(name: str):
    """The tracker library ``name`` (a key of LIBRARIES), or an ImportError naming it and
    its install line."""
    module = LIBRARIES[name]
    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise ImportError(f"--log {name} needs the {module} package: {INSTALL} (or pip "
                          f"install {module}); {err}") from None


def outputs(folder, names=None) -> list[Path]:
    """The files of ``folder`` to log as artifacts (``names``: these only), sorted."""
    folder = Path(folder)
    if names is not None:
        return [folder / n for n in names if (folder / n).is_file()]
    return sorted(p for p in folder.iterdir() if p.is_file() and not p.name.startswith(".")
                  and p.name not in SKIP)


class Tracker:
    """A run in an experiment tracker; a ``train`` callback. Use as a context manager
    (or call :meth:`close`): the run is marked failed if the block raises."""

    name = "tracker"

    def __init__(self):
        self._last = time.perf_counter()
        self._step = 0                  # the last step logged
        #: The last block a reopened run already holds (its callbacks are not repeated).
        self.logged_through = 0

    # --- what fqjax calls -----------------------------------------------------------
    def __call__(self, block: int, out) -> None:
        """``train``'s callback: block ``block``'s metrics at step ``block + 1``."""
        now = time.perf_counter()
        if block + 1 > self.logged_through:
            self.log_metrics(block_metrics(out, now - self._last), step=block + 1)
        self._last = now

    def log_run(self, config=None, params=None, env=None, **info) -> None:
        """The config's fields, the params, the env and ``info`` (e.g. learners, seed,
        command), and the versions, as the run's parameters."""
        self._params({**run_params(config, params, env, **info),
                      **versions(self.name, importlib.import_module(LIBRARIES[self.name]))})
        self._last = time.perf_counter()

    def log_metrics(self, metrics: dict, step: int) -> None:
        self._metrics({k: float(v) for k, v in metrics.items()}, int(step))
        self._step = max(self._step, int(step))

    def log_summary(self, metrics: dict) -> None:
        """The run's final numbers (the test's success rate): at the last step logged
        (W&B: its run summary, since its steps only go up)."""
        self.log_metrics(metrics, self._step)

    def log_outputs(self, folder, names=None) -> list[Path]:
        """The folder's outputs (tables, figures, report.html, fcs.json; not the
        ``.npz`` run files or the trackers' stores) as artifacts; returns them."""
        paths = outputs(folder, names)
        if paths:
            self._artifacts(paths)
        return paths

    def ident(self):
        """What reopens this run (``resume=``): a resumed ``fqjax train`` keeps logging
        to the same run."""
        return None

    def close(self, failed: bool = False) -> None:
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, kind, err, tb):
        self.close(failed=kind is not None)

    # --- what each tracker writes ---------------------------------------------------
    def _params(self, flat: dict) -> None:
        raise NotImplementedError

    def _metrics(self, metrics: dict, step: int) -> None:
        raise NotImplementedError

    def _artifacts(self, paths: list[Path]) -> None:
        raise NotImplementedError


class MLflow(Tracker):
    """An MLflow run. Default store: ``OUT/mlflow.db`` (SQLite) with artifacts in
    ``OUT/mlartifacts``; see it with ``mlflow ui --backend-store-uri
    sqlite:///OUT/mlflow.db``. ``tracking_uri``: a server (or any MLflow store) instead."""

    name = "mlflow"

    def __init__(self, out="runs", *, tracking_uri: str | None = None,
                 experiment: str = "fqjax", run_name: str | None = None, resume=None):
        super().__init__()
        lib = require("mlflow")
        import logging

        from mlflow.tracking import MlflowClient
        self._entities = importlib.import_module("mlflow.entities")
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        self.tracking_uri = tracking_uri or f"sqlite:///{(out / 'mlflow.db').resolve()}"
        quiet = logging.getLogger("mlflow.store.db.utils")
        level, quiet.level = quiet.level, logging.WARNING   # "Creating initial tables..."
        try:
            self.client = MlflowClient(self.tracking_uri)
        finally:
            quiet.setLevel(level)
        if resume is not None:
            self.run_id = resume
            self.client.update_run(resume, status="RUNNING")
            self.logged_through = max((m.step for m in self.client.get_metric_history(
                resume, "payoff")), default=0)
            return
        exp = self.client.get_experiment_by_name(experiment)
        if exp is not None:
            exp_id = exp.experiment_id
        else:
            where = None if tracking_uri else (out / "mlartifacts").resolve().as_uri()
            exp_id = self.client.create_experiment(experiment, artifact_location=where)
        self.run_id = self.client.create_run(
            exp_id, run_name=run_name, tags={"fqjax.version": __version__,
                                             "mlflow.version": lib.__version__}).info.run_id

    def ident(self):
        return self.run_id

    def _params(self, flat):
        Param = self._entities.Param
        items = [Param(k[:250], str(v)[:6000]) for k, v in flat.items()]
        for i in range(0, len(items), 100):           # MLflow's batch limit
            self.client.log_batch(self.run_id, params=items[i:i + 100])

    def _metrics(self, metrics, step):
        Metric = self._entities.Metric
        ms = int(time.time() * 1000)
        self.client.log_batch(self.run_id, metrics=[Metric(k, v, ms, step)
                                                    for k, v in metrics.items()])

    def _artifacts(self, paths):
        for p in paths:
            self.client.log_artifact(self.run_id, str(p))

    def close(self, failed=False):
        self.client.set_terminated(self.run_id, "FAILED" if failed else "FINISHED")


class TensorBoard(Tracker):
    """TensorBoard event files (tensorboardX) in ``OUT/tensorboard/RUN``; see them with
    ``tensorboard --logdir OUT/tensorboard``. Metrics are scalars (tensorboardX's writer
    thread puts them in the file within ``flush_seconds``), the params a text table,
    figures images, tables and JSON text."""

    name = "tensorboard"

    def __init__(self, out="runs", *, run_name: str | None = None, resume=None,
                 flush_seconds: float = 1.0):
        super().__init__()
        lib = require("tensorboard")
        name = re.sub(r"[^A-Za-z0-9._-]+", "_", run_name or "run").strip("_")
        self.logdir = Path(resume) if resume is not None else \
            Path(out) / "tensorboard" / f"{time.strftime('%Y%m%d-%H%M%S')}-{name}"
        self.writer = lib.SummaryWriter(str(self.logdir), flush_secs=flush_seconds)

    def ident(self):
        return str(self.logdir)

    def _params(self, flat):
        rows = "\n".join(f"| {k} | {v} |" for k, v in flat.items())
        self.writer.add_text("run/params", "| name | value |\n|---|---|\n" + rows)

    def _metrics(self, metrics, step):
        for k, v in metrics.items():
            self.writer.add_scalar(k, v, step)

    def _artifacts(self, paths):
        for p in paths:
            if p.suffix == ".png":
                try:
                    from matplotlib import image
                except ImportError:
                    continue
                self.writer.add_image(f"outputs/{p.name}", image.imread(p)[..., :3],
                                      dataformats="HWC")
            elif p.suffix in (".csv", ".json", ".txt", ".toml") and p.stat().st_size < 2**20:
                self.writer.add_text(f"outputs/{p.name}", "```\n" + p.read_text() + "\n```")

    def close(self, failed=False):
        self.writer.close()


def _logged_in() -> bool:
    """Whether W&B has credentials: WANDB_API_KEY, or a netrc entry for its host (what
    ``wandb login`` writes)."""
    if os.environ.get("WANDB_API_KEY"):
        return True
    host = os.environ.get("WANDB_BASE_URL", "https://api.wandb.ai").split("://")[-1]
    try:
        return netrc.netrc(os.environ.get("NETRC")).authenticators(host.split("/")[0]) \
            is not None
    except (OSError, netrc.NetrcParseError):
        return False


class Wandb(Tracker):
    """A W&B run in ``OUT/wandb``: offline unless the user has logged in (or set
    ``WANDB_MODE``); ``wandb sync OUT/wandb/offline-run-*`` uploads an offline one.
    ``flush_seconds``: how often W&B writes the run's ``.wandb`` file (its default
    15 s)."""

    name = "wandb"

    def __init__(self, out="runs", *, project: str = "fqjax", run_name: str | None = None,
                 mode: str | None = None, flush_seconds: float | None = None, resume=None):
        super().__init__()
        lib = require("wandb")
        mode = mode or os.environ.get("WANDB_MODE") or ("online" if _logged_in() else "offline")
        extra = {} if flush_seconds is None else {
            "x_transaction_log_flush_interval": float(flush_seconds)}
        Path(out).mkdir(parents=True, exist_ok=True)
        self.run = lib.init(project=project, dir=str(out), mode=mode, name=run_name,
                            id=resume, resume="allow" if resume else None,
                            reinit="create_new",
                            settings=lib.Settings(console="off", silent=True, **extra))
        self._lib = lib

    def ident(self):
        return self.run.id

    def _params(self, flat):
        self.run.config.update(flat, allow_val_change=True)

    def _metrics(self, metrics, step):
        self.run.log(metrics, step=step, commit=True)   # written now, not at the next step

    def log_summary(self, metrics):
        self.run.summary.update({k: float(v) for k, v in metrics.items()})

    def _artifacts(self, paths):
        art = self._lib.Artifact(f"outputs-{self.run.id}", type="fqjax-outputs")
        for p in paths:
            art.add_file(str(p))
        self.run.log_artifact(art)

    def close(self, failed=False):
        self.run.finish(exit_code=1 if failed else 0)


KINDS = {"mlflow": MLflow, "tensorboard": TensorBoard, "wandb": Wandb}


def open_trackers(names, out, *, tracking_uri=None, run_name=None, resume=None):
    """The trackers ``names`` (e.g. ``["mlflow"]``) for a run in folder ``out``;
    ``resume``: {name: ident} of the runs to reopen. Every library is checked before
    any run is opened."""
    names = list(dict.fromkeys(names or ()))
    for n in names:
        if n not in KINDS:
            raise ValueError(f"--log: unknown tracker {n!r}; known: {sorted(KINDS)}")
        require(n)
    if tracking_uri is not None and "mlflow" not in names:
        raise ValueError("--tracking-uri is for --log mlflow")
    resume = resume or {}
    opened = []
    for n in names:
        kw = {"tracking_uri": tracking_uri} if n == "mlflow" else {}
        opened.append(KINDS[n](out, run_name=run_name, resume=resume.get(n), **kw))
    return opened


@contextlib.contextmanager
def closing(trackers):
    """Closes every tracker when the block ends: as failed if it raised."""
    try:
        yield trackers
    except BaseException:
        for t in trackers:
            t.close(failed=True)
        raise
    for t in trackers:
        t.close()
