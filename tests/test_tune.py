"""fqjax tune: the file's checks, a 2-batch search, pruning, SIGKILL and resume, two
processes on one embedded storage (docs/tune.md)."""
import json
import os
import random
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _optional import require

optuna = require("optuna")

from fqjax.app import cli  # noqa: E402
from fqjax.studies import claims  # noqa: E402
from fqjax.studies import tables as results  # noqa: E402
from fqjax.studies import tune as tu  # noqa: E402

# 4 configurations x 2 seeds in 2 batches; the best 2 re-tested on 4 fresh seeds. Every
# run (search and confirm) is padded to one shape: one compiled program for the module.
TINY = """
[tune]
seeds = 2
trials = 4
batch = 2
chunk = 4
top = 2
confirm = 4
objective = {final_payoff = 1.0, test_all = 0.5}
[config]
selection = "egreedy"
blocks = 2
trials_per_block = 3
[search]
alpha = {low = 0.05, high = 0.5, log = true}
epsilon = {low = 0.01, high = 0.3}
"env.camera" = [true, false]
"""


@pytest.mark.parametrize("text, match", [
    ("[tune]\ntrails = 3\n[search]\nalpha = [0.1]\n", r"\[tune\] unknown key 'trails'"),
    ("[tune]\nbatch = 0\n[search]\nalpha = [0.1]\n", r"batch must be in \[1, 2\^31\), got 0"),
    ("[tune]\ntop = 9\ntrials = 4\n[search]\nalpha = [0.1]\n", r"top = 9 is more than trials"),
    ("[tune]\nobjective = 'speed'\n[search]\nalpha = [0.1]\n", r"objective must be one of"),
    ("[tune]\nsampler = 'grid'\n[search]\nalpha = [0.1]\n", r"sampler must be one of"),
    ("[tune]\nenv = 'Pong'\n[search]\nalpha = [0.1]\n", r"\[tune\] env: unknown env 'Pong'"),
    ("[search]\nalpah = {low = 0.1, high = 0.2}\n", r"\[search\] alpah: unknown key 'alpah'"),
    ("[search]\nalpha = {low = 0.5, high = 0.1}\n", r"\[search\] alpha: need finite numbers"),
    ("[search]\nalpha = {low = 0.0, high = 0.5, log = true}\n", r"log = true needs low > 0"),
    ("[search]\nalpha = {low = 0.1, high = 0.5, mean = 1}\n", r"\[search\] alpha must be \{low"),
    ("[search]\nalpha = {low = 0.1, high = 2.0}\n", r"'alpha': 2.0}: params.alpha = 2.0 is out"),
    ("[search]\ncredit = {low = 0, high = 1}\n", r"\[search\] credit is a Config field .*list"),
    ("[search]\ncredit = ['all', 'some']\n", r"Config.credit must be one of"),
    ("[search]\nblocks = [10, 20]\n", r"Config.blocks cannot be searched"),
    ("[search]\n'env.camera' = [1.5]\n", r"env.camera must be a bool"),
    ("[params]\nalpha = 0.1\n[search]\nalpha = [0.2]\n", r"alpha is also set in \[params\]"),
    ("[search]\nalpha = []\n", r"needs at least one"),
    ("[search]\nalpha = [0.1, 0.1]\n", r"repeats a value"),
    ("[tune]\nseeds = 2\n", r"\[search\] must name at least one key"),
    ("[sampler]\nn_startup = 3\n[search]\nalpha = [0.1]\n", r"\[sampler\] tpe: .*n_startup"),
    ("[tune]\npruner = 'threshold'\n[search]\nalpha = [0.1]\n", r"\[pruner\] threshold"),
    ("[sampler]\nseed = 3\n[search]\nalpha = [0.1]\n", r"\[sampler\] seed: the seed comes"),
    ("[bogus]\n", r"unknown table"),
    ("[tune\n", r"not valid TOML"),
])
def test_bad_tune_files_are_rejected_by_key(text, match):
    with pytest.raises(tu.TuneError, match=match):
        tu.parse(text, "t.toml")


def test_a_folder_or_study_from_another_file_is_refused(tmp_path):
    spec = tu.parse(TINY, "tiny.toml")
    (tmp_path / "tune.toml").write_text(TINY.replace("seeds = 2", "seeds = 3"))
    with pytest.raises(tu.TuneError, match="holds a different search"):
        tu.run(spec, tmp_path)
    assert (tmp_path / "tune.toml").read_text() != TINY      # left as it was
    url = f"sqlite:///{tmp_path / 'shared.db'}"
    tu.open_study(spec, tmp_path, url)
    other = tu.parse(TINY.replace("trials = 4", "trials = 6"), "elsewhere/tiny.toml")
    with pytest.raises(tu.TuneError, match="made from another tune file"):
        tu.open_study(other, tmp_path, url)
    with pytest.raises(tu.TuneError, match=r"storage nosuch://"):
        tu.open_study(spec, tmp_path, "nosuch://x")


def test_shipped_tune_file_parses():
    require("gymnax")
    spec = tu.load(Path(__file__).parents[1] / "sweeps" / "tune_cartpole_optimistic.toml")
    # best_search.py's CartPole budget: 64 x 4 searched, the best 4 on 128 + 256 seeds.
    assert spec.trials * spec.seeds + spec.top * spec.confirm == 64 * 4 + 4 * (128 + 256)
    assert spec.env_name == "CartPole-v1" and spec.blocks == 30


def test_import_fqjax_needs_no_optuna():
    code = "import sys, fqjax; fqjax.Config; assert 'optuna' not in sys.modules; print(fqjax.tune)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "function tune" in out.stdout


def test_dead_process_trials_are_queued_again_and_duplicates_fail(tmp_path):
    spec = tu.parse(TINY, "tiny.toml")
    study, embedded, _ = tu.open_study(spec, tmp_path, None)
    dists = tu.distributions(spec)
    owner = claims.Owner(tmp_path)
    try:
        dead = tmp_path / "locks" / "gone-1-00.lock"
        dead.write_text("")                             # a lock file that no one holds
        t = study.ask(dists)
        t.set_user_attr(claims.K, 1)
        t.set_user_attr(claims.OWNER, "gone-1-00")
        got = claims.claim(study, owner, dists, lambda s: tu.make_sampler(spec, s), spec.seed,
                           spec.trials, spec.batch, embedded)
        assert sorted(k for _, k in got) == [0, 1]      # the retry of 1, then 0 of its batch
        retry = next(tr for tr, k in got if k == 1)
        assert retry.params == t.params and retry.user_attrs[claims.RETRY_OF] == t.number
        assert study.trials[t.number].state == optuna.trial.TrialState.FAIL
        assert not dead.exists()
        # A second process that asked configuration 0 too (a race) must not run it.
        twin = study.ask(dists)
        twin.set_user_attr(claims.K, 0)
        assert claims._owner_below(study, twin.number, 0) is not None
        assert claims._owner_below(study, got[0][0].number, got[0][1]) is None
        # The live owner's trials are left alone.
        again = claims.claim(study, owner, dists, lambda s: tu.make_sampler(spec, s), spec.seed,
                             spec.trials, spec.batch, embedded)
        assert sorted(k for _, k in again) == [2, 3]
    finally:
        owner.close()


@pytest.mark.filterwarnings("ignore:Heartbeat of storage is supposed to be used with Study.optimize")
def test_a_host_whose_heartbeat_stopped_has_its_configurations_queued_again(tmp_path,
                                                                         monkeypatch):
    """A server storage: a trial of another host (no lock file here) is taken for gone
    once its Optuna heartbeat is older than the grace period."""
    monkeypatch.setattr(claims, "HEARTBEAT_S", 1)
    monkeypatch.setattr(claims, "GRACE_S", 1)
    spec = tu.parse(TINY, "tiny.toml")
    study, embedded, _ = tu.open_study(spec, tmp_path, f"sqlite:///{tmp_path / 'server.db'}")
    assert not embedded
    dists = tu.distributions(spec)
    t = study.ask(dists)
    t.set_user_attr(claims.K, 0)
    t.set_user_attr(claims.OWNER, "otherhost-7-aa")
    study._storage.record_heartbeat(t._trial_id)
    owner = claims.Owner(tmp_path)
    try:
        mk = lambda s: tu.make_sampler(spec, s)  # noqa: E731
        with tu.quiet():
            got = claims.claim(study, owner, dists, mk, spec.seed, spec.trials, spec.batch,
                               embedded)
            assert sorted(k for _, k in got) == [1]             # 0 is the other host's
            time.sleep(2.5)
            again = claims.claim(study, owner, dists, mk, spec.seed, spec.trials, spec.batch,
                                 embedded)
        assert [k for _, k in again] == [0] and again[0][0].params == t.params
        assert study.trials[t.number].state == optuna.trial.TrialState.FAIL
    finally:
        owner.close()


def _trials_rows(folder):
    return (Path(folder) / "trials.csv").read_text()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted 2-batch search through the command line (in-process)."""
    root = tmp_path_factory.mktemp("tune")
    (root / "tiny.toml").write_text(TINY)
    t0 = time.perf_counter()
    assert cli.main(["tune", str(root / "tiny.toml"), "--out", str(root / "ref")]) == 0
    return root, time.perf_counter() - t0


def test_two_batch_search_writes_its_outputs(reference, capsys):
    root, _ = reference
    out = root / "ref"
    for name in ("tune.toml", "study.db", "trials.csv", "best.toml", "best_set.txt",
                 "summary.json", "history.png", "importance.png", "confirm/summary.csv"):
        assert (out / name).exists(), name
    rows = [line.split(",") for line in _trials_rows(out).splitlines()]
    assert rows[0][:4] == ["k", "batch", "state", "value"] and rows[0][-3:] == [
        "alpha", "epsilon", "env.camera"]
    assert [r[:3] for r in rows[1:]] == [["0", "1", "complete"], ["1", "1", "complete"],
                                         ["2", "2", "complete"], ["3", "2", "complete"]]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] == 4 and len(summary["confirm"]) == 2
    assert summary["learners"] == {"search": 8, "confirm": 8}
    best = summary["best"]
    assert best["set"].startswith("fqjax seeds --env chase_ball --learners 4 --seed 1")
    # best.toml is a sweep file that gives the confirm stage's numbers again, bit for bit.
    assert cli.main(["sweep", str(out / "best.toml"), "--out", str(root / "again")]) == 0
    again = results.read_results(root / "again", "learners")
    conf = results.read_results(out / "confirm", "learners")
    sel = conf["config_id"] == best["rank"] - 1
    assert list(again["final_payoff"]) == list(conf["final_payoff"][sel])
    assert list(again["test_all"]) == list(conf["test_all"][sel])
    # The study in the storage: each configuration once, told, with its result.
    study = optuna.load_study(study_name="tiny", storage=f"sqlite:///{out / 'study.db'}")
    assert sorted(t.user_attrs[claims.K] for t in study.trials) == [0, 1, 2, 3]
    assert all(t.value == t.user_attrs[tu.RESULT]["value"] for t in study.trials)
    # fqjax report DIR shows the search (the page's data; no re-training here).
    from fqjax.app.report import write_report
    page = write_report(out, retrain=False).read_text()
    assert '"search":{"rows":[{"k":0' in page and "fqjax tune: tiny" in page
    # Running it again changes nothing and trains nothing.
    before = _trials_rows(out)
    capsys.readouterr()
    assert cli.main(["tune", str(root / "tiny.toml"), "--out", str(out)]) == 0
    assert "batch 1/" not in capsys.readouterr().out and _trials_rows(out) == before


def test_pruning_stops_a_run_whose_configurations_are_all_pruned(reference, tmp_path):
    """batch = 1 (one configuration per run, the same configurations as the
    reference's: the sampler is seeded per configuration) and a threshold between the
    block-1 values: the configurations below it are told PRUNED after block 1, and
    their runs stop there."""
    root, _ = reference
    import csv
    import json
    with open(root / "ref" / "trials.csv") as f:
        ref = list(csv.DictReader(f))
    study = optuna.load_study(study_name="tiny", storage=f"sqlite:///{root / 'ref' / 'study.db'}")
    curve = {t.user_attrs[claims.K]: t.user_attrs[tu.RESULT]["curve"] for t in study.trials}
    order = sorted(curve, key=lambda k: curve[k][0])
    # Below the threshold after block 1: the two lowest; above it throughout: the others.
    lower = (curve[order[1]][0] + min(min(curve[k]) for k in order[2:])) / 2
    assert curve[order[1]][0] < lower < min(min(curve[k]) for k in order[2:])
    text = (TINY.replace("batch = 2", "batch = 1")
            .replace("[config]", f"[pruner]\nlower = {lower!r}\n[config]")
            .replace("top = 2", 'top = 2\npruner = "threshold"'))
    import fqjax
    summary = fqjax.tune(fqjax.parse_tune(text, "pruned.toml"), tmp_path / "p")
    with open(tmp_path / "p" / "trials.csv") as f:
        rows = list(csv.DictReader(f))
    for r, r0 in zip(rows, ref):
        assert (r["k"], r["alpha"], r["epsilon"]) == (r0["k"], r0["alpha"], r0["epsilon"])
        if int(r["k"]) in order[:2]:      # pruned after block 1: its run stopped there
            assert (r["state"], r["pruned_at"], r["blocks_run"]) == ("pruned", "1", "1")
        else:
            assert (r["state"], r["value"], r["blocks_run"]) == ("complete", r0["value"], "2")
    assert summary["pruned"] == 2
    assert summary["learner_blocks"] == {"run": 2 * (1 + 1 + 2 + 2), "without_pruning": 16}
    assert json.loads((tmp_path / "p" / "summary.json").read_text())["pruned"] == summary["pruned"]


def _start(root, out):
    """A ``fqjax tune`` process that these tests may SIGKILL: it keeps out of the suite's
    compilation cache (JAX writes an entry in place, so a kill could leave half of one)."""
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    return subprocess.Popen([sys.executable, "-m", "fqjax", "tune", str(root / "tiny.toml"),
                             "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env)


def _states(out):
    """{state: count} of the trials in out/study.db (read while another process writes)."""
    db = Path(out) / "study.db"
    if not db.exists():
        return {}
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30) as c:
            return dict(c.execute("select state, count(*) from trials group by state").fetchall())
    except sqlite3.OperationalError:     # the tables are not there yet
        return {}


def _wait_for(proc, out, pred, limit=240):
    deadline = time.time() + limit
    while time.time() < deadline and proc.poll() is None and not pred(_states(out)):
        time.sleep(0.02)


def test_sigkill_in_a_batch_then_resume_gives_the_same_trials(reference):
    """Killed at a random moment of its first batch (asked, not told: the trials are
    RUNNING), a resumed search queues them again and ends with the uninterrupted
    search's trials and confirm tables."""
    root, _ = reference
    out = root / "killed"
    proc = _start(root, out)
    _wait_for(proc, out, lambda s: s.get("RUNNING", 0) >= 2)
    time.sleep(random.Random(os.getpid()).uniform(0.0, 2.0))
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    left = _states(out)
    assert left.get("RUNNING", 0) >= 1 and left.get("COMPLETE", 0) < 4, left
    assert cli.main(["tune", str(root / "tiny.toml"), "--out", str(out)]) == 0
    assert _trials_rows(out) == _trials_rows(root / "ref")
    for table in ("summary.csv", "learners.csv"):
        ref = (root / "ref" / "confirm" / table).read_text()
        assert (out / "confirm" / table).read_text() == ref
    study = optuna.load_study(study_name="tiny", storage=f"sqlite:///{out / 'study.db'}")
    told = [t for t in study.trials if t.state.is_finished() and t.state.name != "FAIL"]
    assert sorted(t.user_attrs[claims.K] for t in told) == [0, 1, 2, 3]
    failed = [t for t in study.trials if t.state.name == "FAIL"]
    assert failed and all(t.user_attrs[claims.NOTE] == "its process was gone" for t in failed)
    assert not [p for p in out.rglob(".*") if p.is_file()]      # no temp file left


def test_two_processes_on_one_embedded_storage_evaluate_each_configuration_once(reference):
    """A command-line process claims the first batch; this process joins the study
    while it runs. Together they evaluate every configuration exactly once, and the
    trials are the single-process search's (the sampler is seeded per configuration)."""
    root, _ = reference
    out = root / "shared"
    spec = tu.load(root / "tiny.toml")
    proc = _start(root, out)
    _wait_for(proc, out, lambda s: s.get("RUNNING", 0) >= 2)
    assert proc.poll() is None
    mine = tu.tune(spec, out)
    log = proc.communicate(timeout=600)[0]
    assert proc.returncode == 0, log
    theirs = "search: 4 complete" in log
    assert theirs != (mine is not None)          # exactly one of the two wrote the outputs
    assert "batch 1/2" in log
    study = optuna.load_study(study_name="tiny", storage=f"sqlite:///{out / 'study.db'}")
    assert len(study.trials) == 4
    owners = {t.user_attrs[claims.K]: t.user_attrs[claims.OWNER] for t in study.trials}
    assert sorted(owners) == [0, 1, 2, 3] and len(set(owners.values())) == 2
    assert owners[0] == owners[1] != owners[2] == owners[3]
    assert _trials_rows(out) == _trials_rows(root / "ref")


@pytest.mark.slow
def test_random_sigkills_of_two_processes_then_resume(reference):
    """Two command-line processes on one storage, each killed at a random moment, then
    a third resumes: the same trials and confirm tables as the uninterrupted search."""
    root, ref_s = reference
    rng = random.Random(2026)
    for attempt in range(3):
        out = root / f"random{attempt}"
        procs = [_start(root, out), _start(root, out)]
        for proc in procs:
            time.sleep(rng.uniform(0, 2 * ref_s))
            proc.send_signal(signal.SIGKILL)
            proc.wait()
        resume = _start(root, out)
        log = resume.communicate(timeout=600)[0]
        assert resume.returncode == 0, log
        assert _trials_rows(out) == _trials_rows(root / "ref"), log
        assert (out / "confirm" / "summary.csv").read_text() == (
            root / "ref" / "confirm" / "summary.csv").read_text()
