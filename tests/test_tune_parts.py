"""fqjax.studies.tune split by job: the package keeps the old module's names, every
part stays small, the CSV reader is the one the report uses, and the plots go through
fqjax.plotting at the size the search has always written (no training here)."""
import ast
from pathlib import Path

import pytest
from _optional import require

PACKAGE = Path(__file__).resolve().parents[1] / "fqjax" / "studies" / "tune"

#: The public names of the old single module fqjax/studies/tune.py.
OLD_NAMES = ("OBJECTIVES", "PRUNERS", "RESULT", "SAMPLERS", "SOURCE", "Tune", "TuneError",
             "distributions", "evaluate_batch", "format_summary", "load", "make_pruner",
             "make_sampler", "open_study", "parse", "point_of", "run", "set_args",
             "sweep_text", "tune")


def test_the_package_keeps_the_old_modules_names():
    from fqjax.studies import tune as tu
    missing = [n for n in OLD_NAMES if not hasattr(tu, n)]
    assert not missing, missing
    import fqjax
    assert fqjax.tune is tu.tune and fqjax.load_tune is tu.load
    assert fqjax.parse_tune is tu.parse and fqjax.TuneError is tu.TuneError


@pytest.mark.parametrize("path", sorted(PACKAGE.glob("*.py")), ids=lambda p: p.name)
def test_each_part_is_small_and_documented(path):
    """Catches the package growing back into one 800-line module, or a function
    without a docstring."""
    text = path.read_text()
    assert len(text.splitlines()) <= 400, f"{path.name}: {len(text.splitlines())} lines"
    tree = ast.parse(text)
    assert ast.get_docstring(tree), f"{path.name} needs a module docstring"
    bare = [n.name for n in ast.walk(tree)
            if isinstance(n, (ast.FunctionDef, ast.ClassDef)) and not ast.get_docstring(n)]
    assert not bare, f"{path.name}: no docstring on {bare}"


def test_the_report_and_the_search_read_csv_with_one_reader(tmp_path):
    from fqjax.app import report
    from fqjax.studies import tables
    assert report._read_csv is tables.read_rows
    (tmp_path / "t.csv").write_text("config_id,p_lo\n0,0.25\n1,\n")
    assert tables.read_rows(tmp_path / "t.csv") == [{"config_id": "0", "p_lo": "0.25"},
                                                    {"config_id": "1", "p_lo": ""}]


def test_the_search_plots_keep_their_size(tmp_path):
    """fqjax.plotting.save with the search's dpi and no tight box writes the figure at
    its own size: 8 x 5 inches at 110 dpi, 880 x 550 pixels (docs/tune/history.png's)."""
    require("matplotlib")
    import struct

    from fqjax.plotting import pyplot, save
    plt = pyplot()
    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    fig.set_size_inches(8, 5)
    save(fig, tmp_path / "h.png", dpi=110, bbox_inches=None)
    plt.close(fig)
    head = (tmp_path / "h.png").read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and struct.unpack(">II", head[16:24]) == (880, 550)
    shipped = Path(__file__).resolve().parents[1] / "docs" / "tune" / "history.png"
    assert struct.unpack(">II", shipped.read_bytes()[16:24]) == (880, 550)


def test_set_args_and_best_toml_name_the_same_configuration():
    """The two forms of the best configuration agree: best.toml's sweep (the base
    with the point merged) and best_set.txt's --set list."""
    require("optuna")
    from fqjax.studies import sweeps
    from fqjax.studies import tune as tu
    spec = tu.parse("[tune]\nseeds = 2\n[config]\nblocks = 2\n[params]\nq_init = 1.5\n"
                    "[search]\nalpha = {low = 0.05, high = 0.5}\ncredit = ['all', 'action_set']\n",
                    "t.toml")
    point = {"alpha": 0.25, "credit": "action_set"}
    (_, _, config, params), = sweeps.parse(tu.sweep_text(spec, "b", 2, 1, merge=point),
                                           "b.toml", pilot=False).configs
    assert config.credit == "action_set" and config.blocks == 2
    assert float(params.alpha) == 0.25 and float(params.q_init) == 1.5
    assert tu.set_args(spec, point).endswith(
        "--set blocks=2 --set q_init=1.5 --set alpha=0.25 --set credit=action_set")
