"""Matplotlib, headless, and figures saved atomically; the span a policy map draws.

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


def save(fig, path, fmt: str = "png"):
    """Writes ``fig`` to ``path`` atomically (complete or absent)."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, bbox_inches="tight", format=fmt)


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
