"""The README's Python examples run as written."""
import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_examples(tmp_path, monkeypatch):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    assert len(blocks) >= 2
    monkeypatch.chdir(tmp_path)
    ns = {}
    exec(compile(blocks[0], "README example 1", "exec"), ns)
    assert ns["result"].payoff.shape == (256, 300)
    ns["i"] = 0
    exec(compile(blocks[1], "README example 2", "exec"), ns)
    assert (tmp_path / "fcs.json").exists()
