"""Checkpoints and resume (``fqjax.train(..., checkpoint=DIR)``, ``fqjax train --out
DIR``): a resumed run is bit-identical to an uninterrupted one (lockstep and lanes,
chase-ball and CartPole-v1); another run's checkpoint is refused; a damaged one is
named; a full disk, a SIGKILL during a checkpoint write and a Ctrl-C leave the run
resumable with nothing half-written. The slow tier SIGKILLs ``fqjax train`` at random
moments and resumes each time."""
import errno
import os
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest
from test_faults import _Disk

import fqjax
from _optional import require
from fqjax import files
from fqjax.app.cli import main
from fqjax.population import queue
from fqjax.results import checkpoint as checkpoints

CFG = fqjax.Config(selection="optimistic", blocks=3, trials_per_block=2)   # cosine decay
N = 21                                   # not a multiple of 16
FIELDS = ("payoff", "success", "steps", "best_fcs", "best_payoff")


def _env(name):
    if name == "chase_ball":
        return None
    require("gymnax")
    return fqjax.make_env(name, max_steps=60)


def _same(a, b, what=""):
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=f"{what} {name}")
    for x, y in zip(jax.tree.leaves(a.state), jax.tree.leaves(b.state)):
        np.testing.assert_array_equal(x, y, err_msg=f"{what} state")


class _Stop(Exception):
    """A callback's way to stop a run after a block (what a kill leaves on disk)."""


def _stop_after(block):
    def callback(b, out):
        if b == block:
            raise _Stop
    return callback


CASES = [("chase_ball", "lockstep"), ("chase_ball", "lanes"), ("CartPole-v1", "lockstep"),
         ("CartPole-v1", "lanes")]


@pytest.mark.parametrize("env_name,stepping", CASES)
def test_resume_is_bit_identical(tmp_path, monkeypatch, env_name, stepping):
    env = _env(env_name)
    config = fqjax.default_config(env).replace(blocks=3, trials_per_block=2) if env else CFG
    kw = dict(env=env, stepping=stepping)
    whole = fqjax.train(5, config, num_learners=N, **kw)
    monkeypatch.setattr(queue, "SEGMENT_TICKS", 25)    # lanes: checkpoints between blocks
    with pytest.raises(_Stop):
        fqjax.train(5, config, num_learners=N, checkpoint=tmp_path, callback=_stop_after(1),
                    checkpoint_every=1, **kw)
    done = checkpoints.read(tmp_path)[0]["blocks_done"]
    assert 1 <= done < config.blocks
    seen = []
    more = fqjax.train(5, config, num_learners=N, checkpoint=tmp_path,
                       callback=lambda b, out: seen.append(b), **kw,
                       **({"chunk_size": 16} if stepping == "lockstep" else {}))
    _same(whole, more, f"{env_name} {stepping} resumed after {done} blocks")
    assert seen == list(range(done, config.blocks))     # callbacks: the blocks run here
    assert checkpoints.read(tmp_path)[0]["blocks_done"] == config.blocks
    again = fqjax.train(5, config, num_learners=N, checkpoint=tmp_path, **kw)   # finished
    _same(whole, again, "a finished checkpoint")


def test_another_runs_checkpoint_is_refused(tmp_path):
    fqjax.train(5, CFG, num_learners=N, checkpoint=tmp_path)
    with pytest.raises(fqjax.CheckpointError, match=r"differs in key: \[0, 5\] there, \[0, 6\]"):
        fqjax.train(6, CFG, num_learners=N, checkpoint=tmp_path)
    with pytest.raises(fqjax.CheckpointError, match="learners: 21 there, 22 here"):
        fqjax.train(5, CFG, num_learners=N + 1, checkpoint=tmp_path)
    with pytest.raises(fqjax.CheckpointError, match="config.trials_per_block: 2 there, 3"):
        fqjax.train(5, CFG.replace(trials_per_block=3), num_learners=N, checkpoint=tmp_path)
    params = fqjax.default_params(CFG).replace(alpha=0.3)
    with pytest.raises(fqjax.CheckpointError, match=r"params \(their digests differ\)"):
        fqjax.train(5, CFG, params, N, checkpoint=tmp_path)
    with pytest.raises(fqjax.CheckpointError, match="stepping: 'lockstep' there, 'lanes'"):
        fqjax.train(5, CFG, num_learners=N, checkpoint=tmp_path, stepping="lanes")
    lanes = tmp_path / "lanes"
    fqjax.train(5, CFG, num_learners=N, checkpoint=lanes, stepping="lanes")
    with pytest.raises(fqjax.CheckpointError, match="layout.lanes: 128 there, 32 here"):
        fqjax.train(5, CFG, num_learners=N, checkpoint=lanes, stepping="lanes", lanes=32)
    with pytest.raises(ValueError, match="checkpoint_every must be None or a whole number >= 0"):
        fqjax.train(5, CFG, num_learners=N, checkpoint=tmp_path, checkpoint_every=-1)
    with pytest.raises(TypeError, match="checkpoint must be a folder"):
        fqjax.train(5, CFG, num_learners=N, checkpoint=3)
    with pytest.raises(ValueError, match="checkpoint_every=2 applies with checkpoint=FOLDER"):
        fqjax.train(5, CFG, num_learners=N, checkpoint_every=2)
    with pytest.raises(ValueError, match=r"give it as Checkpoint\(folder, every=2\)"):
        fqjax.train(5, CFG, num_learners=N, checkpoint=fqjax.Checkpoint(tmp_path),
                    checkpoint_every=2)


def test_a_damaged_checkpoint_is_named(tmp_path):
    fqjax.train(5, CFG, num_learners=N, checkpoint=tmp_path)
    path = tmp_path / checkpoints.FILE
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(fqjax.CheckpointError, match="checkpoint.npz is not readable.*remove it"):
        fqjax.train(5, CFG, num_learners=N, checkpoint=tmp_path)


@pytest.mark.parametrize("kw,want", [({"every": 2}, [2, 4, 5]), ({"every": 0}, [5]),
                                     ({"seconds": 0.0}, [1, 2, 3, 4, 5]),
                                     ({"seconds": 1e9}, [5])])
def test_checkpoint_every(tmp_path, kw, want):
    """Every N blocks, only at the end, or (the default) once ``seconds`` have passed:
    always after the last block."""
    writes = []
    ckpt = fqjax.Checkpoint(tmp_path, **kw)
    real = ckpt.save
    ckpt.save = lambda done, arrays: (writes.append(done), real(done, arrays))
    fqjax.train(5, CFG.replace(blocks=5), num_learners=N, checkpoint=ckpt)
    assert writes == want


def test_full_disk_keeps_the_last_checkpoint(tmp_path, monkeypatch):
    """The second checkpoint's write fails like a full disk: the error names the file
    and the cause, the first checkpoint stays whole, no temporary file stays, and the
    run resumes bit-identically once there is room."""
    whole = fqjax.train(5, CFG, num_learners=N)
    first = tmp_path / "sizes"
    disk = _Disk()
    monkeypatch.setattr(files, "_open", disk.open)
    fqjax.train(5, CFG.replace(blocks=1), num_learners=N, checkpoint=first)
    folder = tmp_path / "run"
    monkeypatch.setattr(files, "_open", _Disk(disk.written + 100).open)
    with pytest.raises(OSError, match=r"could not write the checkpoint .*checkpoint.npz "
                                      r"\(No space left on device\)"):
        fqjax.train(5, CFG, num_learners=N, checkpoint=folder, checkpoint_every=1)
    assert checkpoints.read(folder)[0]["blocks_done"] == 1
    assert not [p for p in folder.iterdir() if p.name != checkpoints.FILE]
    monkeypatch.setattr(files, "_open", open)
    _same(whole, fqjax.train(5, CFG, num_learners=N, checkpoint=folder), "after a full disk")


# --- fqjax train --out DIR ----------------------------------------------------------

FLAGS = ["train", "--learners", "24", "--blocks", "4", "--trials-per-block", "2",
         "--seed", "3", "--checkpoint-every", "1"]
OUTPUTS = ("blocks.csv", "trials.csv", "rules_population.csv", "fcs.json")


def _outputs(folder):
    with np.load(folder / "result.npz") as z:
        arrays = {k: z[k] for k in z.files}
    return arrays, {name: (folder / name).read_text() for name in OUTPUTS}


def _same_outputs(a, b):
    assert a[1] == b[1]
    assert sorted(a[0]) == sorted(b[0])
    for name in a[0]:
        np.testing.assert_array_equal(a[0][name], b[0][name], err_msg=name)


@pytest.fixture(scope="module")
def cli_reference(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cli_ref")
    assert main(FLAGS + ["--out", str(folder)]) == 0
    assert not (folder / checkpoints.FILE).exists()     # removed once every output is written
    return _outputs(folder)


def test_cli_refuses_other_flags(tmp_path, capsys):
    folder = tmp_path / "run"
    with pytest.raises(_Stop):
        fqjax_train_until(folder, 1)
    assert main(FLAGS + ["--out", str(folder), "--blocks", "5"]) == 2
    err = capsys.readouterr().err
    assert "holds an unfinished run with other flags (--blocks 4 there, 5 here)" in err, err
    assert main(FLAGS + ["--out", str(folder), "--checkpoint-every", "-1"]) == 2
    assert "--checkpoint-every must be >= 0" in capsys.readouterr().err


def fqjax_train_until(folder, block, *extra):
    """``fqjax train FLAGS --out folder *extra``, stopped by a callback after ``block``."""
    from fqjax.app import train_command
    real = train_command._progress

    def progress(config, done=0):
        show, close = real(config, done)

        def callback(b, out):
            show(b, out)
            if b == block:
                raise _Stop
        return callback, close
    train_command._progress = progress
    try:
        main(FLAGS + ["--out", str(folder), *extra])
    finally:
        train_command._progress = real


def test_cli_resumes_bit_identically(tmp_path, cli_reference, capsys):
    folder = tmp_path / "run"
    with pytest.raises(_Stop):
        fqjax_train_until(folder, 2)
    assert checkpoints.read(folder)[0]["blocks_done"] == 2
    assert main(FLAGS + ["--out", str(folder)]) == 0
    assert "resuming the run in" in capsys.readouterr().out
    _same_outputs(_outputs(folder), cli_reference)
    assert not (folder / checkpoints.FILE).exists()


def test_cli_full_disk_at_any_write(tmp_path, cli_reference, monkeypatch):
    """A disk that fills at any of the command's writes (checkpoints, tables, result
    files): the error names the cause, nothing is half-written, and the same command
    on a disk with room finishes with the uninterrupted run's outputs."""
    disk = _Disk()
    monkeypatch.setattr(files, "_open", disk.open)
    assert main(FLAGS + ["--out", str(tmp_path / "count")]) == 0
    budgets = sorted(set(np.random.default_rng(0).integers(1, disk.written, 4).tolist()))
    for k, budget in enumerate(budgets):
        folder = tmp_path / f"run{k}"
        monkeypatch.setattr(files, "_open", _Disk(budget).open)
        assert main(FLAGS + ["--out", str(folder)]) == 1
        assert not [p for p in folder.rglob(".*") if p.is_file()], budget
        if (folder / checkpoints.FILE).exists():
            checkpoints.read(folder)                     # whole
        monkeypatch.setattr(files, "_open", open)
        assert main(FLAGS + ["--out", str(folder)]) == 0
        _same_outputs(_outputs(folder), cli_reference)


def _subprocess(folder, *extra, patch=""):
    """``fqjax train FLAGS --out folder`` in a process of its own, without the suite's
    compilation cache (a killed process could leave half an entry in it)."""
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    code = (f"import sys\n{patch}\nfrom fqjax.app.cli import main\n"
            f"sys.exit(main({FLAGS + ['--out', str(folder), *extra]!r}))")
    return subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def test_ctrl_c_saves_a_checkpoint_and_says_how_to_resume(tmp_path, cli_reference):
    folder = tmp_path / "run"
    # A slow block 2: the first Ctrl-C comes while it runs.
    patch = ("import fqjax.population.train as t, time\nreal = t._save_lockstep\n"
             "def slow(ckpt, parts, bounds, outs, done, last):\n"
             "    real(ckpt, parts, bounds, outs, done, last)\n"
             "    if done == 1: print('SAVED', flush=True); time.sleep(2)\n"
             "t._save_lockstep = slow")
    proc = _subprocess(folder, patch=patch)
    for line in proc.stdout:                   # (FLAGS save every block)
        if line.startswith("SAVED"):
            break
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "checkpoint saved after block 1 of 4" in err and "Run the same command" in err, err
    assert checkpoints.read(folder)[0]["blocks_done"] == 1
    assert main(FLAGS + ["--out", str(folder)]) == 0
    _same_outputs(_outputs(folder), cli_reference)


def test_sigkill_during_a_checkpoint_write(tmp_path, cli_reference):
    """The process kills itself half-way through writing its second checkpoint: the
    first stays whole, and the same command resumes from it (removing the killed
    writer's temporary file) to the uninterrupted run's outputs."""
    folder = tmp_path / "run"
    patch = ("import os, signal\nfrom fqjax import files\nopened = []\n"
             "def open_(path, mode='r', *a, **k):\n"
             "    f = open(path, mode, *a, **k)\n"
             "    if '.checkpoint.npz.' in str(path):\n"
             "        opened.append(path)\n"
             "        if len(opened) == 2:\n"
             "            class Dying:\n"
             "                def write(self, b):\n"
             "                    f.write(b[:len(b) // 2]); f.flush()\n"
             "                    os.kill(os.getpid(), signal.SIGKILL)\n"
             "                def __getattr__(self, name): return getattr(f, name)\n"
             "                def __enter__(self): return self\n"
             "                def __exit__(self, *e): f.close()\n"
             "            return Dying()\n"
             "    return f\n"
             "files._open = open_")
    proc = _subprocess(folder, patch=patch)
    proc.communicate(timeout=300)
    assert proc.returncode == -signal.SIGKILL
    assert checkpoints.read(folder)[0]["blocks_done"] == 1
    assert [p for p in folder.iterdir() if p.name.startswith(".checkpoint.npz.")]  # its temp
    assert main(FLAGS + ["--out", str(folder)]) == 0
    assert not [p for p in folder.iterdir() if p.name.startswith(".")]
    _same_outputs(_outputs(folder), cli_reference)


@pytest.mark.slow
@pytest.mark.parametrize("env_name,stepping", [("chase_ball", "lockstep"),
                                               ("CartPole-v1", "lanes")])
def test_sigkill_at_random_moments(tmp_path, env_name, stepping):
    """5 kills spread over a run's life (start-up, compile, blocks, checkpoint writes,
    the test and the files); after each the same command resumes; the last run's
    outputs equal an uninterrupted run's. Both steppings and both tasks, in two cases
    (each case is about 2 minutes of the slow tier; the default suite's resume test
    covers all four pairs)."""
    if env_name != "chase_ball":
        require("gymnax")
    extra = ["--stepping", stepping] + (["--env", env_name, "--selection", "optimistic",
                                         "--sets", "3"] if env_name != "chase_ball" else [])
    ref = tmp_path / "ref"
    t0 = time.perf_counter()
    proc = _subprocess(ref, *extra)
    proc.communicate()
    assert proc.returncode == 0
    span = time.perf_counter() - t0
    folder = tmp_path / "killed"
    for delay in np.random.default_rng(len(env_name) + len(stepping)).uniform(0, span, 5):
        proc = _subprocess(folder, *extra)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.communicate()
        for p in folder.glob("*.npz") if folder.exists() else ():
            if p.name == checkpoints.FILE:
                checkpoints.read(folder)               # whole, or absent
    proc = _subprocess(folder, *extra)
    proc.communicate()
    assert proc.returncode == 0
    _same_outputs(_outputs(folder), _outputs(ref))
