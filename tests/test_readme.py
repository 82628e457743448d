"""The README's Python examples run as written (the sweep example at a tiny size)."""
import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def _blocks():
    return re.findall(r"```python\n(.*?)```", README.read_text(), re.S)


def test_readme_python_examples(tmp_path, monkeypatch):
    blocks = [b for b in _blocks() if "sweep" not in b]
    assert len(blocks) >= 2
    monkeypatch.chdir(tmp_path)
    ns = {}
    exec(compile(blocks[0], "README example 1", "exec"), ns)
    assert ns["result"].payoff.shape == (256, 300)
    ns["i"] = 0
    exec(compile(blocks[1], "README example 2", "exec"), ns)
    assert (tmp_path / "fcs.json").exists()


def test_readme_sweep_example(tmp_path, monkeypatch):
    (block,) = [b for b in _blocks() if "fqjax.sweep(" in b]
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sweeps").mkdir()
    (tmp_path / "sweeps" / "sensitivity.toml").write_text(
        "[sweep]\nseeds = 3\n[config]\nblocks = 1\ntrials_per_block = 2\n"
        "[[grid]]\np_mut = [0.1, 0.2]\n")
    assert "seed_study(10000," in block
    block = block.replace("seed_study(10000,", "seed_study(3, set={'blocks': 1},").replace(
        'set={"nu": 50.0}, ', "")
    ns = {}
    exec(compile(block, "README sweep example", "exec"), ns)
    assert list(ns["table"]["p_mut"]) == [0.1, 0.2]
    assert (tmp_path / "runs" / "cmp" / "learners.csv").exists()
