"""Declarative sweeps: validation, tidy results, kill-and-resume."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fqjax.studies import tables as results
from fqjax.studies import sweeps as sw
from _optional import require

TINY = """
[sweep]
seeds = 6
chunk = 4
seed = 3
[config]
blocks = 2
trials_per_block = 2
[[grid]]
selection = ["paper", "egreedy"]
"env.camera" = [true, false]
[[grid]]
nu = [1.0, 50.0]
"""


@pytest.mark.parametrize("text, match", [
    ("[sweep]\nseedz = 3\n", r"\[sweep\] unknown key 'seedz'"),
    ("[sweep]\nseeds = 'many'\n", r"\[sweep\] seeds must be int"),
    ("[sweep]\nseeds = 0\n", r"seeds must be in \[1, 2\^31\), got 0"),
    ("[sweep]\nseed = -1\n", r"seed must be in \[0, 2\^32\), got -1"),
    ("[params]\nalpah = 0.1\n", r"unknown key 'alpah'"),
    ("[params]\nalpha = 'x'\n", r"alpha must be a number"),
    ("[params]\nselection = 'xcs'\n", r"is a Config field"),
    ("[[grid]]\nalpha = [0.1, 2.0]\n", r"'alpha': 2.0}: params.alpha = 2.0 is outside"),
    ("[[grid]]\nselection = ['paper', 'greedy']\n", r"Config.selection must be one of"),
    ("[[grid]]\nnu = 3\n", r"nu must be a non-empty list"),
    ("[bogus]\n", r"unknown table"),
    ("[sweep\n", r"not valid TOML"),
])
def test_bad_sweep_files_are_rejected_by_key(text, match):
    with pytest.raises(sw.SweepError, match=match):
        sw.parse(text)


def test_expansion_and_grouping():
    spec = sw.parse(TINY)
    assert len(spec.configs) == 6          # 2 x 2 + 2
    units = sw.units(spec)
    assert len({u[3] for u in units}) == 2  # paper and egreedy: two compiled programs
    assert sum(len(u[2]) for u in units) == 6 * 6


def _run_cli(folder, wait_for_chunk=False):
    cmd = [sys.executable, "-m", "fqjax", "sweep", str(folder / "tiny.toml"),
           "--out", str(folder / "out")]
    if not wait_for_chunk:
        subprocess.run(cmd, check=True, capture_output=True)
        return
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    chunks = folder / "out" / "chunks"
    deadline = time.time() + 120
    while time.time() < deadline and not (chunks.exists() and list(chunks.glob("g*.csv"))):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()


@pytest.mark.slow   # 48 s; the slow tier also kills a sweep at ten random moments
def test_kill_and_resume_gives_identical_results(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        d.mkdir()
        (d / "tiny.toml").write_text(TINY)
    _run_cli(a)                                   # uninterrupted
    _run_cli(b, wait_for_chunk=True)              # SIGKILL after the first chunk
    done = sorted(p.name for p in (b / "out" / "chunks").glob("g*.csv"))
    assert 1 <= len(done) < len(sw.units(sw.parse(TINY)))
    assert not (b / "out" / "results.csv").exists()
    _run_cli(b)                                   # resume
    assert (a / "out" / "results.csv").read_text() == (b / "out" / "results.csv").read_text()
    assert (a / "out" / "summary.csv").read_text() == (b / "out" / "summary.csv").read_text()
    table = results.read_results(b / "out")
    assert set(table) >= {"config_id", "selection", "env.camera", "nu", "seed", "block",
                          "payoff", "success", "test_all"}
    assert len(table["seed"]) == 6 * 6 * 2       # 2 blocks per learner
    leftovers = [p for p in (b / "out").rglob(".*") if p.is_file()]
    assert not leftovers, leftovers


def test_other_sweep_into_same_folder_is_refused(tmp_path):
    spec = sw.parse(TINY)
    (tmp_path / "sweep.toml").write_text("[sweep]\nseeds = 1\n")
    with pytest.raises(sw.SweepError, match="different sweep"):
        sw.run(spec, tmp_path)


def test_shipped_sweep_files_parse():
    root = os.path.join(os.path.dirname(__file__), "..", "sweeps")
    for name in ("paper.toml", "selection.toml", "sensitivity.toml"):
        spec = sw.load(os.path.join(root, name))
        assert spec.configs and spec.seeds >= 64
    assert len(sw.load(os.path.join(root, "sensitivity.toml")).configs) == 20 + 12
    np.testing.assert_equal(len(sw.load(os.path.join(root, "selection.toml")).configs), 6)


def test_corrupted_chunk_is_reported_not_reused(tmp_path):
    spec = sw.parse(TINY.replace("seeds = 6", "seeds = 2"))
    sw.run(spec, tmp_path)
    chunk = sorted((tmp_path / "chunks").glob("g*.csv"))[0]
    lines = chunk.read_text().splitlines()
    chunk.write_text("\n".join(lines[:-2]) + "\n")          # lose two rows
    with pytest.raises(results.ResultsError, match="is corrupt"):
        sw.run(spec, tmp_path)


def test_random_axes():
    text = """
[sweep]
seeds = 2
seed = 7
[[random]]
n = 5
nu = {low = 1.0, high = 1e4, log = true}
gamma = {low = 0.5, high = 0.99}
"""
    a, b = sw.parse(text), sw.parse(text)
    assert len(a.configs) == 5
    nus = [p["nu"] for _, p, _, _ in a.configs]
    assert all(1.0 <= v <= 1e4 for v in nus) and nus == [p["nu"] for _, p, _, _ in b.configs]
    assert all(0.5 <= p["gamma"] <= 0.99 for _, p, _, _ in a.configs)
    with pytest.raises(sw.SweepError, match=r"\[\[random\]\] #1 nu: need numbers low < high"):
        sw.parse("[[random]]\nn = 2\nnu = {low = 0.0, high = 1.0, log = true}\n")
    with pytest.raises(sw.SweepError, match="needs n = a positive int"):
        sw.parse("[[random]]\nnu = {low = 1.0, high = 2.0}\n")
    with pytest.raises(sw.SweepError, match="params.alpha = "):
        sw.parse("[[random]]\nn = 3\nalpha = {low = 0.5, high = 3.0}\n")


def test_parquet_tables_match_the_csv(tmp_path):
    require("pyarrow")
    spec = sw.parse(TINY.replace("seeds = 6", "seeds = 3"))
    sw.run(spec, tmp_path)
    for name in ("results", "learners"):
        pq = results.read_results(tmp_path, name)
        (tmp_path / f"{name}.parquet").rename(tmp_path / f"{name}.parquet.off")
        csv = results.read_results(tmp_path, name)
        assert set(pq) == set(csv)
        for col in ("config_id", "seed", "test_all", "block" if name == "results" else "seed"):
            np.testing.assert_array_equal(pq[col].astype(np.int64), csv[col])
        key = "payoff" if name == "results" else "final_payoff"
        np.testing.assert_allclose(pq[key], csv[key], rtol=1e-6)
        np.testing.assert_array_equal(pq["nu"].astype(float), csv["nu"])
    require("matplotlib")
    from fqjax.studies.figures import plot
    names = {p.name for p in plot(tmp_path)}          # TINY has a 2-D grid
    assert names == {"curves.png", "heatmap_selection_env.camera.png",
                     "final_distribution.png"}


def _cli_sweep(folder, toml, env=None, extra=()):
    """Starts ``fqjax sweep`` in the background; its output goes to a log file (a
    pipe nobody reads while the test waits on another process could fill up)."""
    (folder / "s.toml").write_text(toml)
    log = open(folder / f"log{len(list(folder.glob('log*')))}.txt", "w")
    proc = subprocess.Popen([sys.executable, "-m", "fqjax", "sweep", str(folder / "s.toml"),
                             "--out", str(folder / "out"), *extra], env=env,
                            stdout=log, stderr=subprocess.STDOUT, text=True)
    log.close()  # the child holds its own copy
    proc.log = Path(log.name)
    return proc


SMALL = TINY.replace("seeds = 6", "seeds = 5").split("[[grid]]\nnu")[0]


@pytest.mark.slow   # 48 s: three sweeps, two of them multi-process
def test_sweep_tables_identical_on_1_and_4_devices_and_2_processes(tmp_path):
    # All four processes start together (compile-bound: on 2 cores this halves the wait).
    procs = {}
    for name, count in (("one", 1), ("four", 4)):
        d = tmp_path / name
        d.mkdir()
        env = {**os.environ, "XLA_FLAGS": f"--xla_force_host_platform_device_count={count}"}
        procs[name] = [_cli_sweep(d, SMALL, env)]
    # Two processes on this host under jax.distributed, one device each.
    d = tmp_path / "dist"
    d.mkdir()
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=1"}
    port = 20000 + os.getpid() % 20000
    procs["dist"] = [_cli_sweep(d, SMALL, env, ["--coordinator", f"localhost:{port}",
                                                "--num-processes", "2", "--process-id", str(i)])
                     for i in range(2)]
    for group in procs.values():
        for p in group:
            assert p.wait(300) == 0, p.log.read_text()
    tables = {name: (tmp_path / name / "out" / "results.csv").read_text() for name in procs}
    assert tables["dist"] == tables["one"] == tables["four"]
    assert json.loads((tmp_path / "four" / "out" / "manifest.json").read_text())["devices"] == 4
    assert json.loads((d / "out" / "manifest.json").read_text())["processes"] == 2


def test_process_split_covers_every_chunk_once(tmp_path):
    spec = sw.parse(SMALL)
    assert sw.run(spec, tmp_path, process=(1, 3)) is None       # others still to run
    mine = {p.name for p in (tmp_path / "chunks").glob("g*.csv")}
    n = len(sw.units(spec))
    assert mine == {results.chunk_path(tmp_path, g, c).name
                    for k, (g, c, _, _) in enumerate(sw.units(spec)) if k % 3 == 1}
    assert sw.run(spec, tmp_path, process=(0, 3)) is None
    assert sw.run(spec, tmp_path, process=(2, 3)) is not None   # the last one merges
    assert len(list((tmp_path / "chunks").glob("g*.csv"))) == n
    with pytest.raises(sw.SweepError, match="process index 3"):
        sw.run(spec, tmp_path, process=(3, 3))
