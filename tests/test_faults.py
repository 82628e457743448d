"""Faults: a full disk (a failing writer) at any write, corrupted and truncated chunk
files, SIGKILL at random moments; each resumes to byte-identical tables."""
import errno
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from fqjax import files
from fqjax.studies import tables as results
from fqjax.studies import sweeps as sw

TINY = """
[sweep]
seeds = 5
chunk = 4
seed = 11
[config]
blocks = 2
trials_per_block = 2
[[grid]]
selection = ["paper", "egreedy"]
nu = [1.0, 30.0]
"""
TABLES = ("results.csv", "learners.csv", "curves.csv", "summary.csv")


class _Disk:
    """Counts the bytes written through fqjax.files; with a budget, fails like a full disk."""

    def __init__(self, budget=None):
        self.budget, self.written = budget, 0

    def open(self, path, mode="r", *args, **kw):
        real = open(path, mode, *args, **kw)
        disk = self

        class Handle:
            def write(self, text):
                if disk.budget is not None and disk.written + len(text) > disk.budget:
                    real.write(text[:max(0, disk.budget - disk.written)])
                    disk.written = disk.budget
                    raise OSError(errno.ENOSPC, "No space left on device (simulated)")
                disk.written += len(text)
                return real.write(text)

            def __getattr__(self, name):     # read, seek, tell, flush (np.savez's zip)
                return getattr(real, name)

            def __enter__(self):
                return self

            def __exit__(self, *exc):
                real.close()

        return Handle()


def _tables(folder):
    return {name: (folder / name).read_text() for name in TABLES}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ref")
    disk = _Disk()
    files._open, saved = disk.open, files._open
    try:
        sw.run(sw.parse(TINY), folder)
    finally:
        files._open = saved
    return _tables(folder), disk.written


def test_full_disk_at_any_write_loses_nothing(tmp_path, reference, monkeypatch):
    tables, total = reference
    budgets = sorted(set(np.random.default_rng(0).integers(1, total, 8).tolist()))
    for k, budget in enumerate(budgets):
        folder = tmp_path / f"run{k}"
        monkeypatch.setattr(files, "_open", _Disk(budget).open)
        with pytest.raises(OSError, match="No space left"):
            sw.run(sw.parse(TINY), folder)
        # Nothing half-written: every file present is complete, no temp files remain.
        assert not [p for p in folder.rglob(".*") if p.is_file()]
        for chunk in (folder / "chunks").glob("*.csv"):
            g, c = (int(x[1:]) for x in chunk.stem.split("_"))
            learners = next(u[2] for u in sw.units(sw.parse(TINY)) if u[:2] == (g, c))
            results.read_chunk(chunk, sw.axes(sw.parse(TINY)), len(learners) * 2)
        monkeypatch.setattr(files, "_open", open)
        sw.run(sw.parse(TINY), folder)                 # resume on a disk with room
        assert _tables(folder) == tables, budget


@pytest.mark.parametrize("damage", ["truncate", "flip_digit", "drop_line", "empty"])
def test_damaged_chunks_are_detected_not_reused(tmp_path, reference, damage):
    spec = sw.parse(TINY)
    sw.run(spec, tmp_path)
    chunk = sorted((tmp_path / "chunks").glob("g*.csv"))[1]
    text = chunk.read_text()
    if damage == "truncate":
        text = text[: len(text) // 2]
    elif damage == "flip_digit":
        i = text.index("0.", 80)
        text = text[:i] + "1" + text[i + 1:]
    elif damage == "drop_line":
        lines = text.splitlines(True)
        text = "".join(lines[:3] + lines[4:])
    else:
        text = ""
    chunk.write_text(text)
    with pytest.raises(results.ResultsError, match=f"{chunk.name} is corrupt or truncated"):
        sw.run(spec, tmp_path)
    chunk.unlink()                                      # the message's advice
    sw.run(spec, tmp_path)
    assert _tables(tmp_path) == reference[0]


def _cli(folder, kill_after=None):
    cmd = [sys.executable, "-m", "fqjax", "sweep", str(folder / "tiny.toml"),
           "--out", str(folder / "out")]
    if kill_after is None:
        subprocess.run(cmd, check=True, capture_output=True)
        return
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(kill_after)
    proc.send_signal(signal.SIGKILL)
    proc.wait()


@pytest.mark.slow
def test_sigkill_at_random_moments(tmp_path, reference):
    """10 kills spread over a run's whole life (start-up, compile, chunks, merge)."""
    t0 = time.perf_counter()
    (tmp_path / "tiny.toml").write_text(TINY)
    _cli(tmp_path)
    span = time.perf_counter() - t0
    assert _tables(tmp_path / "out") == reference[0]
    for k, delay in enumerate(np.random.default_rng(1).uniform(0, span, 10)):
        folder = tmp_path / f"k{k}"
        folder.mkdir()
        (folder / "tiny.toml").write_text(TINY)
        _cli(folder, kill_after=float(delay))
        _cli(folder)
        assert _tables(folder / "out") == reference[0], delay
        assert not [p for p in (folder / "out").rglob(".*") if p.is_file()]
