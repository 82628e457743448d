"""Matplotlib, headless, and figures saved atomically; the span a policy map draws;
per-block curves with their bands.

(Base layer: imports nothing of fqjax above :mod:`fqjax.files`; the figures of
runs and of studies both build on it.)
"""
from __future__ import annotations

import numpy as np

from fqjax.files import atomic_path


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (no screen needed)."""
    try:
        import matplotlib
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError("plots need matplotlib: pip install 'fqjax[plot]'") from err
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def save(fig, path, fmt: str = "png", *, dpi: int = 120, bbox_inches="tight"):
    """Writes ``fig`` to ``path`` atomically (complete or absent); ``dpi`` and
    ``bbox_inches`` as matplotlib's ``savefig`` (``None``: the figure's own size)."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches=bbox_inches, format=fmt)


def input_span(fcs, i):
    """The range an input is drawn over in a policy map: chase-ball's distance 0-200
    cm, any angle -90..90 deg, otherwise the outer centres widened by a quarter."""
    if fcs.inputs[i] == "distance":
        return 0.0, 200.0
    if fcs.inputs[i].endswith("angle"):
        return -np.pi / 2, np.pi / 2
    c = np.asarray(fcs.centers[i], np.float64)
    pad = 0.25 * (c[-1] - c[0])
    return c[0] - pad, c[-1] + pad


def block_curves(path, curves, title: str = "", ylabel: str = "normalised payoff",
                 xlabel: str = "block (10 trials)"):
    """Per-block curves with 95% bands, drawn to ``path``: ``curves`` maps a label to
    (mean, low, high) arrays over blocks (e.g. ``fqjax.bootstrap_mean_ci`` of
    ``Result.block_mean("payoff")``); a label containing "off" is dashed."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, (mean, lo, hi) in curves.items():
        b = np.arange(1, len(mean) + 1)
        dashed = "off" in label
        line, = ax.plot(b, mean, "--" if dashed else "-", lw=1.5, label=label)
        ax.fill_between(b, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
    ax.set(xlabel=xlabel, ylabel=ylabel, ylim=(0, 1), title=title)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    save(fig, path)
    plt.close(fig)
