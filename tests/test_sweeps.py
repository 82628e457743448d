"""The study scripts (sweeps/): each one's ``--help`` and its ``--tiny`` run, and the
library names they share.

Every ``sweeps/*.py`` is found by glob, so a new script without ``--help`` and
``--tiny`` fails here. All of them run in one child process (this file run as a
script: :func:`drive`), each as ``python sweeps/NAME.py ARGS`` would run it (``runpy``,
its folder first on the path), so that they share the programs they compile; the
child compiles at XLA's lowest optimisation level, on one CPU device, with a JAX
persistent compilation cache in a temporary folder (shared with the processes
``lanes_speed.py`` starts). The tiny runs check that each script's code runs end to
end and writes its files under ``--out`` and nowhere in docs/; not its numbers
(tests/test_learning.py reruns the documented ones).
"""
import importlib.util
import json
import os
import runpy
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = ROOT / "sweeps"
SCRIPTS = sorted(p.stem for p in SWEEPS.glob("*.py"))
#: Run last: its own processes then find the programs the others compiled (chase-ball's
#: tiny optimistic run, in lockstep) in the persistent compilation cache.
LAST = ("lanes_speed",)

#: Optional modules a script's tiny run needs (a skip without them; tests/_optional.py).
NEEDS = {"gymnax_study": ("gymnax", "matplotlib"),
         "peers_continuous": ("gymnax",), "peers_gymnax": ("gymnax",), "random_fcs": ("gymnax",),
         "seeds_scale": ("matplotlib",), "selection_study": ("matplotlib",),
         "success_curve": ("gymnax",),
         "success_figure": ("matplotlib",), "tile_sarsa": ("gymnax",),
         "why_paper": ("matplotlib", "scipy")}

#: XLA:CPU at its lowest optimisation (the tiny programs run microseconds; their
#: compiles are the time), one CPU device.
XLA_FLAGS = ("--xla_force_host_platform_device_count=1 --xla_backend_optimization_level=0 "
             "--xla_llvm_disable_expensive_passes=true")


def _run_script(name, argv):
    """``python sweeps/NAME.py *argv`` in this process: (exit code, output, seconds)."""
    import contextlib
    import io
    import traceback
    out = io.StringIO()
    sys.argv = [str(SWEEPS / f"{name}.py"), *argv]
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        try:
            runpy.run_path(sys.argv[0], run_name="__main__")
            code = 0
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
            print(e.code if not isinstance(e.code, int) else "")
        except BaseException:  # noqa: BLE001 - reported to the test, which fails
            code = 1
            traceback.print_exc()
    return code, out.getvalue()[-6000:], time.perf_counter() - t0


def retest_case(path):
    """For :func:`test_retest_picks_what_train_with_best_retest_picks`, run in the child
    (CartPole-v1 at gymnax_study.py's tiny settings, so its programs are compiled
    already): a run with ``best="retest"``, the same with ``best="payoff"`` and
    ``fqjax.retest`` on its last block's FCSs, written to ``path`` (npz)."""
    import fqjax
    env = fqjax.make_env("CartPole-v1")
    config = fqjax.default_config(env, selection="optimistic", blocks=1, trials_per_block=2)
    ref = fqjax.train(5, config, None, 4, env)
    seen = {}
    run = fqjax.train(5, config.replace(best="payoff"), None, 4, env,
                      callback=lambda b, out: seen.update(out=out))
    fcs, score, steps = fqjax.retest(run, seen["out"].winners)
    try:
        fqjax.retest(run, seen["out"].winners[:, 0])
        refused = ""
    except ValueError as e:
        refused = str(e)
    from fqjax.population.evaluate import first_copies
    distinct = (first_copies(seen["out"].winners) == np.arange(config.trials_per_block)).sum(1)
    np.savez(path, best=config.best, ref_fcs=ref.best_fcs, ref_score=ref.best_payoff, fcs=fcs,
             score=score, steps=steps, ref_steps=ref.retest_steps, distinct=distinct,
             runs=env.num_test_starts, max_steps=env.max_steps, refused=refused)


def drive(names, outs, report):
    """The child's work: ``--help`` of every script, then each ``--tiny --out OUTS/NAME/out``;
    the results to ``report`` (JSON), then :func:`retest_case` beside it."""
    sys.path.insert(0, str(SWEEPS))
    results = {}
    for name in names:
        results[name] = {"help": _run_script(name, ["--help"])}
    for name in names:
        out = Path(outs) / name / "out"
        results[name]["tiny"] = _run_script(name, ["--tiny", "--out", str(out)])
        print(f"{name}: {results[name]['tiny'][2]:.1f} s", file=sys.__stdout__, flush=True)
    Path(report).write_text(json.dumps(results))
    if importlib.util.find_spec("gymnax") is not None:
        retest_case(Path(report).with_name("retest.npz"))


def _require(module):
    """``_optional.require`` without importing a module that is there (the child ran
    with it; importing it here would only cost this process the time)."""
    if importlib.util.find_spec(module) is None:
        from _optional import require
        require(module)


def _snapshot(folder):
    return {str(p): (p.stat().st_mtime_ns, p.stat().st_size)
            for p in Path(folder).rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Every script's --help and --tiny, through one child; {name: {"help": ..., "tiny":
    ...}} with the docs/ folder's files before and after."""
    tmp = tmp_path_factory.mktemp("sweeps")
    env = {**os.environ, "XLA_FLAGS": XLA_FLAGS, "MPLBACKEND": "Agg",
           "JAX_COMPILATION_CACHE_DIR": str(tmp / "jax_cache"),
           "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
           "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0"}
    env.pop("JAX_NUM_CPU_DEVICES", None)
    before = _snapshot(ROOT / "docs")
    (tmp / "cwd").mkdir()
    order = [n for n in SCRIPTS if n not in LAST] + [n for n in LAST if n in SCRIPTS]
    subprocess.run([sys.executable, __file__, str(tmp / "outs"), str(tmp / "report.json"),
                    *order], env=env, cwd=tmp / "cwd", check=True, timeout=900)
    results = json.loads((tmp / "report.json").read_text())
    return {"results": results, "outs": tmp / "outs", "docs_before": before,
            "docs_after": _snapshot(ROOT / "docs")}


@pytest.mark.parametrize("name", SCRIPTS)
def test_every_script_has_help_naming_tiny_and_out(runs, name):
    code, output, _ = runs["results"][name]["help"]
    assert code == 0, output
    assert "--tiny" in output and "--out" in output, output


@pytest.mark.parametrize("name", SCRIPTS)
def test_every_script_runs_tiny_and_writes_only_under_out(runs, name):
    """``python sweeps/NAME.py --tiny --out DIR`` exits 0 and writes its files there;
    no file of docs/ changes."""
    for module in NEEDS.get(name, ()):
        _require(module)
    code, output, _ = runs["results"][name]["tiny"]
    assert code == 0, output
    written = [p for p in (runs["outs"] / name).rglob("*") if p.is_file()]
    assert written, f"{name} --tiny wrote nothing under --out:\n{output}"
    before, after = runs["docs_before"], runs["docs_after"]
    changed = sorted(p for p in set(before) | set(after) if before.get(p) != after.get(p))
    assert not changed, f"docs/ changed during the tiny runs: {changed}"


# -- what the scripts take from the library ------------------------------------------------

def test_retest_picks_what_train_with_best_retest_picks(runs):
    """``fqjax.retest`` on the last block's FCSs of a ``best="payoff"`` run gives the
    FCSs, scores and re-test steps of the same run with ``best="retest"``
    (sweeps/success_curve.py relies on it); the steps: at least one a run, at most the
    time limit, over each learner's distinct FCSs x the env's test starts; FCSs of the
    wrong shape are refused.
    (Run in the child: :func:`retest_case`.)

    Catches: the re-test on the final test's keys, another tie rule, or steps counted
    over one FCS only."""
    _require("gymnax")
    case = np.load(runs["outs"].parent / "retest.npz")
    assert str(case["best"]) == "retest"
    np.testing.assert_array_equal(case["fcs"], case["ref_fcs"])
    np.testing.assert_array_equal(case["score"], case["ref_score"])
    np.testing.assert_array_equal(case["steps"], case["ref_steps"])
    steps, runs_all = case["steps"], case["distinct"] * int(case["runs"])
    assert steps.dtype == np.int64 and ((runs_all <= steps)
                                        & (steps <= runs_all * int(case["max_steps"]))).all()
    assert "winners must have shape" in str(case["refused"])


def test_the_shared_helpers_write_what_they_say(tmp_path):
    """``fqjax.write_json`` / ``block_curves`` / ``machine_facts``: the files complete,
    the facts a timing's record names."""
    import fqjax
    fqjax.write_json(tmp_path / "a" / "x.json", {"b": 1, "a": [0.5]})
    assert json.loads((tmp_path / "a" / "x.json").read_text()) == {"a": [0.5], "b": 1}
    assert not [p for p in (tmp_path / "a").iterdir() if p.name != "x.json"]   # no temp left
    facts = fqjax.machine_facts()
    assert {"cpu", "cores", "jax", "devices", "xla_flags", "small_loop_kernels"} <= set(facts)
    _require("matplotlib")
    band = (np.linspace(0.1, 0.5, 4), np.linspace(0, 0.4, 4), np.linspace(0.2, 0.6, 4))
    fqjax.block_curves(tmp_path / "c.png", {"on": band, "camera off": band}, title="t")
    assert (tmp_path / "c.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


if __name__ == "__main__":   # the child of ``runs``: OUTS REPORT NAME...
    drive(sys.argv[3:], sys.argv[1], sys.argv[2])
