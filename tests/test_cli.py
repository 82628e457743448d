"""The command line, end to end on a small run."""
import json
import subprocess
import sys

import pytest

from fqjax.app.cli import main


def test_train_writes_results_and_plots(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--learners", "5", "--blocks", "2", "--trials-per-block", "2",
                 "--out", str(out), "--set", "nu=20"]) == 0
    text = capsys.readouterr().out
    assert "mean payoff [95% CI]" in text and "BOTH poses" in text
    for name in ("blocks.csv", "trials.csv", "summary.json", "result.npz", "test.npz",
                 "learning_curve.png", "trajectories.png", "fcs.json", "rules_population.csv",
                 "memberships.png", "policy.png"):
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["learners"] == 5 and summary["params"]["nu"] == 20.0
    assert len((out / "blocks.csv").read_text().splitlines()) == 3
    assert not list(out.glob(".*")), "no temporary files left behind"


@pytest.mark.parametrize("argv, match", [
    (["--learners", "0"], "--learners must be >= 1"),
    (["--set", "alpha=2"], "params.alpha = 2.0 is outside"),
    (["--set", "bogus=1"], "unknown parameter 'bogus'"),
    (["--set", "env.fov=abc"], "is not a number"),
    (["--sets", "four"], "--sets: 'four' is not a count"),
    (["--sets", "1"], "sets_per_input must be an int >= 2"),
    (["--sets", "4,4"], "one per input (3: "),
])
def test_train_rejects_bad_input(argv, match, capsys, tmp_path):
    assert main(["train", "--out", str(tmp_path)] + argv) == 2
    assert match in capsys.readouterr().err


def test_train_sets_choose_the_grid():
    """--sets: one count for every input, or one per input (before anything compiles)."""
    from fqjax.app import cli, train_command
    for text, counts in (("2", (2, 2, 2)), ("2,4,3", (2, 4, 3))):
        args = cli.parser().parse_args(["train", "--sets", text])
        _, config, _, _ = train_command._setup(args)
        assert tuple(len(c) for c in config.centers) == counts
    args = cli.parser().parse_args(["train"])                 # chase-ball's own partitions
    assert train_command._setup(args)[1].num_rules == 27


def test_console_script_help():
    r = subprocess.run([sys.executable, "-m", "fqjax", "train", "--help"],
                       capture_output=True, text=True, check=True)
    assert "--learners" in r.stdout


def test_metadata_requires_python_311():
    """jax 0.9 and brax 0.14 need Python >= 3.11 (and the code uses tomllib): the
    package metadata says so, so pip on 3.10 refuses with its version message."""
    import tomllib
    from pathlib import Path
    meta = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    assert meta["project"]["requires-python"] == ">=3.11"
    assert "fqjax_envs" in meta["tool"]["setuptools"]["packages"]
    assert meta["tool"]["setuptools"]["package-dir"] == {"fqjax_envs": "envs"}
