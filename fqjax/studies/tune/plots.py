"""A search's figures: Optuna's optimization history and parameter importances,
drawn with matplotlib through :mod:`fqjax.plotting` (headless, saved atomically)."""
from __future__ import annotations

import warnings
from pathlib import Path

from fqjax.plotting import pyplot, save


def write_plots(out: Path, study) -> dict:
    """Optuna's history and importance plots as files (``out/history.png``,
    ``out/importance.png``); returns {file: "written" or "skipped: why"}."""
    done = {}
    try:
        plt = pyplot()
        from optuna.visualization import matplotlib as ovm
    except ImportError as err:
        return {"history.png": f"skipped: {err}", "importance.png": f"skipped: {err}"}
    for name, draw in (("history.png", ovm.plot_optimization_history),
                       ("importance.png", ovm.plot_param_importances)):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ax = draw(study)
            fig = ax.figure if hasattr(ax, "figure") else ax.flat[0].figure
            fig.set_size_inches(8, 5)
            fig.tight_layout()
            save(fig, out / name, dpi=110, bbox_inches=None)
            plt.close(fig)
            done[name] = "written"
        except Exception as err:  # noqa: BLE001  (too few trials, one value: no plot)
            done[name] = f"skipped: {type(err).__name__}: {err}"
    return done
