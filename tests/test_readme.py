"""The README's examples run as written (at smaller sizes), and no page links to a
file that is not in the repository."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def _blocks():
    return re.findall(r"```python\n(.*?)```", README.read_text(), re.S)


def test_readme_is_for_users():
    assert len(README.read_text().splitlines()) <= 150
    assert "SPEC" not in README.read_text()


def test_readme_python_examples(tmp_path, monkeypatch):
    blocks = _blocks()
    assert len(blocks) == 2
    monkeypatch.chdir(tmp_path)
    ns = {}
    exec(compile(blocks[0].replace("num_learners=1000", "num_learners=48"), "README 1", "exec"), ns)
    assert ns["success"].shape == (48, 2) and (tmp_path / "run.npz").exists()
    assert (tmp_path / "fcs.json").exists()
    ns = {}
    exec(compile(blocks[1], "README 2", "exec"), ns)
    assert ns["result"].payoff.shape == (256, 300) and ns["out"].payoff.shape == (8, 300)
    assert int(ns["roll"].steps) >= 1


def test_docs_python_examples(tmp_path, monkeypatch):
    """The Python blocks of docs/sweeps.md and docs/rules.md (sizes made small)."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sweeps").mkdir()
    (tmp_path / "sweeps" / "sensitivity.toml").write_text(
        "[sweep]\nseeds = 3\n[config]\nblocks = 1\ntrials_per_block = 2\n"
        "[[grid]]\np_mut = [0.1, 0.2]\n")
    (block,) = re.findall(r"```python\n(.*?)```", (ROOT / "docs" / "sweeps.md").read_text(), re.S)
    assert "seed_study(10000," in block
    block = block.replace("seed_study(10000,", "seed_study(3, set={'blocks': 1},").replace(
        'set={"nu": 50.0}, ', "")
    ns = {}
    exec(compile(block, "docs/sweeps.md", "exec"), ns)
    assert list(ns["table"]["p_mut"]) == [0.1, 0.2]
    import fqjax
    result = fqjax.train(0, fqjax.Config(blocks=1, trials_per_block=2), None, 2)
    (block,) = re.findall(r"```python\n(.*?)```", (ROOT / "docs" / "rules.md").read_text(), re.S)
    ns = {"result": result, "i": 1}
    exec(compile(block, "docs/rules.md", "exec"), ns)
    assert 0 <= ns["ctrl"].command([40.0, 0.1, -0.2]) < 6


def test_every_linked_file_exists():
    pages = [README, *sorted((ROOT / "docs").rglob("*.md"))]
    missing = []
    for page in pages:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if re.match(r"[a-z]+://", target):
                continue
            if not (page.parent / target).exists():
                missing.append(f"{page.relative_to(ROOT)} -> {target}")
    assert not missing, missing
