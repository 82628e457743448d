"""The trackers (``fqjax.log``; ``fqjax train/sweep/tune --log``), each read back with its
own reader: MLflow with ``MlflowClient`` on the local store, TensorBoard with its
EventAccumulator,
W&B from its offline run files (its ``.wandb`` transaction log, whose records are W&B's
own protobuf messages). Each gets the run's params, every block's metrics while the
run is under way (read inside the run's callback, before it ends) and the outputs at
the end; a resumed ``fqjax train`` keeps logging to the same MLflow run."""
import csv
import struct
import time
from pathlib import Path

import numpy as np
import pytest

import fqjax
from _optional import require
from fqjax.app.cli import main
from fqjax.log import trackers as trk

CFG = fqjax.Config(blocks=3, trials_per_block=2)
N = 24


def _mlflow_client(out):
    require("mlflow")
    from mlflow.tracking import MlflowClient
    return MlflowClient(f"sqlite:///{Path(out).resolve() / 'mlflow.db'}")


def _mlflow_runs(out):
    c = _mlflow_client(out)
    return c, c.search_runs([c.get_experiment_by_name("fqjax").experiment_id])


def _tensorboard(logdir):
    """TensorBoard's own reader (its EventAccumulator) on a run's event files, loaded."""
    require("tensorboard")
    from tensorboard.backend.event_processing import event_accumulator as ea
    acc = ea.EventAccumulator(str(logdir), size_guidance={ea.SCALARS: 0, ea.IMAGES: 0,
                                                          ea.TENSORS: 0})
    acc.Reload()
    return acc


def _tb_steps(logdir, tag="payoff"):
    acc = _tensorboard(logdir)
    return [e.step for e in acc.Scalars(tag)] if tag in acc.Tags()["scalars"] else []


def _tb_text(acc, tag):
    return acc.Tensors(tag)[0].tensor_proto.string_val[0].decode()


def wandb_records(run_dir):
    """The records of a W&B run's ``.wandb`` file: W&B's protobuf ``Record`` messages in
    LevelDB-log framing (32 KiB blocks; each chunk a 7-byte header: checksum, length,
    type full/first/middle/last) after the file's 7-byte header. W&B 0.32 ships no
    Python reader of its own."""
    pb = require("wandb.proto.wandb_internal_pb2")
    data = next(Path(run_dir).glob("run-*.wandb")).read_bytes()
    assert data[:4] == b":W&B"
    pos, block, buf, out = 7, 32768, b"", []
    while pos + 7 <= len(data):
        if block - pos % block < 7:
            pos += block - pos % block
            continue
        _, n, kind = struct.unpack("<IHB", data[pos:pos + 7])
        if n == 0 and kind == 0:
            break
        buf += data[pos + 7:pos + 7 + n]
        pos += 7 + n
        if kind in (1, 4):
            rec = pb.Record()
            rec.ParseFromString(buf)
            out.append(rec)
            buf = b""
    return out


def wandb_history(run_dir, key="payoff"):
    """[(step, value)] of a metric in a W&B run's history records."""
    import json
    rows = []
    for rec in wandb_records(run_dir):
        if rec.WhichOneof("record_type") == "history":
            items = {i.key or "/".join(i.nested_key): json.loads(i.value_json)
                     for i in rec.history.item}
            if key in items:
                rows.append((items["_step"], items[key]))
    return rows


def _wandb_dir(out):
    return next(Path(out, "wandb").glob("offline-run-*"))


def _train_with(tracker, readback, out):
    """Trains CFG with ``tracker`` as the callback; after each block records what the
    tracker's own reader shows (the run still under way); returns that and the result."""
    seen = []

    def callback(b, block_out):
        tracker(b, block_out)
        seen.append(readback(b + 1))
    with tracker:
        tracker.log_run(CFG, fqjax.default_params(CFG), learners=N, seed=0)
        result = fqjax.train(0, CFG, num_learners=N, callback=callback)
        (out / "blocks.csv").write_text("block,payoff\n1,0.5\n")
        (out / "result.npz").write_bytes(b"not logged")
        _png(out / "curve.png")
        tracker.log_outputs(out)
    return seen, result


def _png(path):
    require("matplotlib")
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    fig = plt.figure(figsize=(1, 1))
    fig.savefig(path)
    plt.close(fig)


def _block_means(result):
    return result.block_mean("payoff").mean(axis=0)


def test_mlflow_reads_back(tmp_path):
    tracker = fqjax.log.mlflow(tmp_path, run_name="api")
    client = _mlflow_client(tmp_path)

    def readback(blocks):
        return [m.step for m in client.get_metric_history(tracker.run_id, "payoff")]
    seen, result = _train_with(tracker, readback, tmp_path)
    assert seen == [[1], [1, 2], [1, 2, 3]]             # each block while the run went on
    run = client.get_run(tracker.run_id)
    assert run.info.status == "FINISHED"
    assert run.data.params["config.blocks"] == "3" and run.data.params["learners"] == "24"
    assert "version.jax" in run.data.params and "version.mlflow" in run.data.params
    history = client.get_metric_history(tracker.run_id, "payoff")
    np.testing.assert_allclose([m.value for m in history], _block_means(result), rtol=1e-12)
    names = {a.path for a in client.list_artifacts(tracker.run_id)}
    assert names == {"blocks.csv", "curve.png"}         # not the run's .npz files


def test_tensorboard_reads_back(tmp_path):
    tracker = fqjax.log.tensorboard(tmp_path, run_name="api")

    def readback(blocks):
        deadline = time.time() + 20                # tensorboardX writes within 1 s
        while True:
            steps = _tb_steps(tracker.logdir)
            if len(steps) >= blocks or time.time() > deadline:
                return steps
            time.sleep(0.05)
    seen, result = _train_with(tracker, readback, tmp_path)
    assert seen == [[1], [1, 2], [1, 2, 3]]
    acc = _tensorboard(tracker.logdir)
    np.testing.assert_allclose([e.value for e in acc.Scalars("payoff")], _block_means(result),
                               rtol=1e-6)                 # TensorBoard keeps float32
    assert acc.Tags()["images"] == ["outputs/curve.png"]
    assert "| config.blocks | 3 |" in _tb_text(acc, "run/params/text_summary")
    assert "block,payoff" in _tb_text(acc, "outputs/blocks.csv/text_summary")


def test_wandb_reads_back_offline(tmp_path, monkeypatch):
    require("wandb")
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    tracker = fqjax.log.wandb(tmp_path, run_name="api", flush_seconds=0.1)

    def readback(blocks):
        deadline = time.time() + 20                      # W&B writes its file every 0.1 s
        while True:
            steps = [s for s, _ in wandb_history(_wandb_dir(tmp_path))]
            if len(steps) >= blocks or time.time() > deadline:
                return steps
            time.sleep(0.05)
    seen, result = _train_with(tracker, readback, tmp_path)
    assert seen == [[1], [1, 2], [1, 2, 3]]
    history = wandb_history(_wandb_dir(tmp_path))
    np.testing.assert_allclose([v for _, v in history], _block_means(result), rtol=1e-12)
    records = wandb_records(_wandb_dir(tmp_path))
    kinds = [r.WhichOneof("record_type") for r in records]
    config = next(r.config for r in records if r.WhichOneof("record_type") == "config")
    assert "config.blocks" in {u.key for u in config.update}
    art = next(r.artifact for r in records if r.WhichOneof("record_type") == "artifact")
    assert {c.path for c in art.manifest.contents} == {"blocks.csv", "curve.png"}
    assert kinds[-1] == "exit"


def test_a_missing_tracker_names_its_install_line(monkeypatch, tmp_path, capsys):
    real = trk.importlib.import_module

    def missing(name, *a):
        if name == "wandb":
            raise ImportError("No module named 'wandb'")
        return real(name, *a)
    monkeypatch.setattr(trk.importlib, "import_module", missing)
    with pytest.raises(ImportError, match=r"--log wandb needs the wandb package: pip install "
                                          r"'fqjax\[track\]'"):
        fqjax.log.wandb(tmp_path)
    assert main(["train", "--learners", "16", "--blocks", "1", "--out", str(tmp_path / "x"),
                 "--log", "wandb"]) == 2
    assert "pip install 'fqjax[track]'" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()              # refused before anything ran
    assert main(["train", "--learners", "16", "--blocks", "1", "--out", str(tmp_path / "y"),
                 "--tracking-uri", "http://x"]) == 2
    assert "--tracking-uri is for --log mlflow" in capsys.readouterr().err


from test_checkpoint import FLAGS  # noqa: E402  (one small fqjax train for both files)


def test_cli_logs_to_every_tracker(tmp_path, monkeypatch):
    require("mlflow"), require("tensorboard"), require("wandb")
    monkeypatch.setenv("WANDB_MODE", "offline")
    out = tmp_path / "run"
    assert main(FLAGS + ["--out", str(out), "--report", "--log", "mlflow", "--log",
                         "tensorboard", "--log", "wandb"]) == 0
    with open(out / "blocks.csv", newline="") as f:
        blocks = list(csv.DictReader(f))
    client, runs = _mlflow_runs(out)
    (run,) = runs
    for name in ("payoff", "payoff_lo", "payoff_hi", "success", "success_lo", "success_hi"):
        got = [m.value for m in client.get_metric_history(run.info.run_id, name)]
        np.testing.assert_allclose(got, [float(b[name]) for b in blocks], rtol=1e-5)  # csv: 6 digits
    summary = (out / "summary.json").read_text()
    import json
    rate = json.loads(summary)["test_success_all"]["rate"]
    assert run.data.metrics["test_success"] == pytest.approx(rate)
    names = {a.path for a in client.list_artifacts(run.info.run_id)}
    assert {"blocks.csv", "fcs.json", "report.html", "learning_curve.png",
            "summary.json"} <= names and "result.npz" not in names
    assert _tb_steps(next((out / "tensorboard").iterdir())) == [1, 2, 3, 4]
    assert [s for s, _ in wandb_history(_wandb_dir(out))] == [1, 2, 3, 4]


def test_cli_resume_keeps_logging_to_the_same_mlflow_run(tmp_path):
    require("mlflow")
    from test_checkpoint import _Stop, fqjax_train_until
    out = tmp_path / "run"
    with pytest.raises(_Stop):
        fqjax_train_until(out, 1, "--log", "mlflow")
    client, (run,) = _mlflow_runs(out)
    assert run.info.status == "FAILED"
    assert main(FLAGS + ["--out", str(out), "--log", "mlflow"]) == 0
    client, runs = _mlflow_runs(out)
    assert [r.info.run_id for r in runs] == [run.info.run_id]      # the same run, reopened
    steps = [m.step for m in client.get_metric_history(run.info.run_id, "payoff")]
    assert steps == [1, 2, 3, 4]                        # block 2 logged once, not again
    assert client.get_run(run.info.run_id).info.status == "FINISHED"


SWEEP = """
[sweep]
seeds = 8
chunk = 4
seed = 11
[config]
blocks = 2
trials_per_block = 2
[[grid]]
selection = ["paper", "egreedy"]
"""


def test_sweep_logs_chunks_and_summary(tmp_path):
    require("mlflow")
    (tmp_path / "s.toml").write_text(SWEEP)
    out = tmp_path / "out"
    assert main(["sweep", str(tmp_path / "s.toml"), "--out", str(out), "--log", "mlflow"]) == 0
    client, (run,) = _mlflow_runs(out)
    assert [m.step for m in client.get_metric_history(run.info.run_id, "chunks_done")] == \
        [1, 2, 3, 4]
    assert len(client.get_metric_history(run.info.run_id, "config1/success")) == 2
    with open(out / "summary.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert run.data.metrics["config1/final/p_success_all"] == pytest.approx(
        float(rows[1]["p_success_all"]))
    assert "summary.csv" in {a.path for a in client.list_artifacts(run.info.run_id)}
    assert run.data.params["flag.file"].endswith("s.toml")


def test_tune_logs_each_configuration(tmp_path):
    require("optuna"), require("tensorboard")
    from test_tune import TINY
    (tmp_path / "t.toml").write_text(TINY)
    out = tmp_path / "out"
    assert main(["tune", str(tmp_path / "t.toml"), "--out", str(out), "--log", "tensorboard"]) \
        == 0
    logdir = next((out / "tensorboard").iterdir())
    assert _tb_steps(logdir, "value") == [1, 2, 3, 4]
    assert len(_tb_steps(logdir, "best_value")) == 2        # one per batch
