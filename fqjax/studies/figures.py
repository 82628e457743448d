"""Figures of a sweep folder (``fqjax plot DIR``): learning curves per configuration
with 95% bands, a heatmap per 2-D grid, and the final-performance distribution.

Reads only the merged tables (``curves``, ``summary``, ``learners``); PNG files
are written atomically into ``DIR/plots``.
"""
from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np

from fqjax.plotting import pyplot as _pyplot
from fqjax.plotting import save as _save
from fqjax.studies.tables import read_results

PER_FIGURE = 8   # curves per figure; more configurations make more figures


def _blank(v):
    return v is None or (isinstance(v, (float, np.floating)) and np.isnan(v)) or (
        isinstance(v, str) and v == "")


def _labels(table, axes):
    labels = {}
    for i, cid in enumerate(table["config_id"].tolist()):
        parts = []
        for a in axes:
            v = table[a][i]
            if _blank(v):
                continue
            parts.append(f"{a}={v:g}" if isinstance(v, (float, np.floating)) else f"{a}={v}")
        labels[int(cid)] = ", ".join(parts) or "base"
    return labels


def _axes(table, fixed):
    return [k for k in table if k not in fixed]


def plot(out, fmt: str = "png"):
    """Writes the figures of sweep folder ``out``; returns their paths."""
    out = Path(out)
    plt = _pyplot()
    curves = read_results(out, "curves")
    summary = read_results(out, "summary")
    learners = read_results(out, "learners")
    axes = _axes(summary, {"config_id", "learners", "final_payoff", "final_payoff_lo",
                           "final_payoff_hi", "final_payoff_iqm", "p_success_all", "p_lo",
                           "p_hi"})
    labels = _labels(summary, axes)
    cids = sorted(labels)
    written = []
    for f, start in enumerate(range(0, len(cids), PER_FIGURE)):
        group = cids[start:start + PER_FIGURE]
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.2))
        for cid in group:
            sel = curves["config_id"] == cid
            b = curves["block"][sel]
            for ax, key in ((ax1, "payoff"), (ax2, "success")):
                line, = ax.plot(b, curves[key][sel], lw=1.3, label=labels[cid])
                ax.fill_between(b, curves[f"{key}_lo"][sel], curves[f"{key}_hi"][sel],
                                color=line.get_color(), alpha=0.2, lw=0)
        ax1.set(xlabel="block", ylabel="mean normalised payoff", ylim=(0, 1))
        ax2.set(xlabel="block", ylabel="success rate", ylim=(0, 1))
        for ax in (ax1, ax2):
            ax.grid(alpha=0.3)
            ax.xaxis.get_major_locator().set_params(integer=True)
        ax2.legend(loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize=8)
        n = int(summary["learners"].min())
        fig.suptitle(f"{out.name}: learning curves (mean, 95% CI over >= {n} learners)")
        path = out / "plots" / (f"curves_{f + 1}.{fmt}" if len(cids) > PER_FIGURE
                                else f"curves.{fmt}")
        _save(fig, path, fmt)
        plt.close(fig)
        written.append(path)
    written += _heatmaps(out, plt, summary, axes, fmt)
    written.append(_distribution(out, plt, learners, labels, fmt))
    return written


def _grids(out):
    spec = tomllib.loads((out / "sweep.toml").read_text())
    grids = spec.get("grid", [])
    return [grids] if isinstance(grids, dict) else grids


def _match(summary, axes, point):
    """Index of the summary row whose swept values are exactly ``point``."""
    for i in range(len(summary["config_id"])):
        ok = True
        for a in axes:
            v = summary[a][i]
            blank = _blank(v)
            if a not in point:
                ok &= bool(blank)
            elif isinstance(point[a], (int, float)) and not isinstance(point[a], bool):
                ok &= (not blank) and bool(np.isclose(float(v), point[a], rtol=1e-5))
            else:
                ok &= str(v) == str(point[a])
        if ok:
            return i
    return None


def _heatmaps(out, plt, summary, axes, fmt):
    written = []
    two_d = [g for g in _grids(out) if len(g) == 2 and all(len(v) >= 2 for v in g.values())]
    for grid in two_d:
        (ka, va), (kb, vb) = grid.items()
        pay = np.full((len(va), len(vb)), np.nan)
        suc = np.full_like(pay, np.nan)
        for i, a in enumerate(va):
            for j, b in enumerate(vb):
                row = _match(summary, axes, {ka: a, kb: b})
                if row is not None:
                    pay[i, j] = summary["final_payoff"][row]
                    suc[i, j] = summary["p_success_all"][row]
        fig, axs = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
        for ax, z, title in ((axs[0], pay, "final-block payoff (mean)"),
                             (axs[1], suc, "P(success from every test start)")):
            im = ax.imshow(z, origin="lower", cmap="viridis", vmin=0,
                           vmax=max(0.01, np.nanmax(z)),
                           aspect="auto")
            ax.set(xticks=range(len(vb)), yticks=range(len(va)), xlabel=kb, ylabel=ka,
                   title=title)
            ax.set_xticklabels([str(x) for x in vb])
            ax.set_yticklabels([str(x) for x in va])
            for i in range(len(va)):
                for j in range(len(vb)):
                    if np.isfinite(z[i, j]):
                        ax.text(j, i, f"{z[i, j]:.3f}", ha="center", va="center", fontsize=7,
                                color="w" if z[i, j] < 0.6 * np.nanmax(z) else "k")
            fig.colorbar(im, ax=ax)
        fig.suptitle(f"{out.name}: {ka} x {kb}")
        path = out / "plots" / f"heatmap_{ka}_{kb}.{fmt}".replace("/", "_")
        _save(fig, path, fmt)
        plt.close(fig)
        written.append(path)
    return written


def _distribution(out, plt, learners, labels, fmt):
    cids = sorted(labels)
    data = [learners["final_payoff"][learners["config_id"] == c].astype(float) for c in cids]
    rates = [float(learners["test_all"][learners["config_id"] == c].mean()) for c in cids]
    if len(cids) <= 3:        # a seed study: histograms say more than violins
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for c, d, r in zip(cids, data, rates):
            ax.hist(d, bins=50, range=(0, 1), histtype="step", lw=1.5, density=True,
                    label=f"{labels[c]} ({len(d):,} learners; all test starts {100 * r:.1f}%)")
        ax.set(xlabel="final-block payoff per learner", ylabel="density", xlim=(0, 1))
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        ax.set_title(f"{out.name}: final performance", fontsize=10)
    else:
        fig, ax = plt.subplots(figsize=(max(6, 0.7 * len(cids) + 2), 4.5))
        pos = np.arange(1, len(cids) + 1)
        if max(len(d) for d in data) >= 50 and len(cids) <= 16:
            parts = ax.violinplot(data, pos, showmedians=True, widths=0.8)
            for body in parts["bodies"]:
                body.set_alpha(0.5)
        else:
            ax.boxplot(data, positions=pos, widths=0.6)
        for p, r in zip(pos, rates):
            ax.text(p, 1.02, f"{100 * r:.1f}%", ha="center", fontsize=7)
        ax.set_xticks(pos)
        ax.set_xticklabels([labels[c] for c in cids], rotation=30, ha="right", fontsize=8)
        ax.set(ylabel="final-block payoff per learner", ylim=(0, 1.08))
        ax.grid(alpha=0.3, axis="y")
        ax.set_title(f"{out.name}: final performance (numbers: success from all test "
                     "starts)", fontsize=10)
    path = out / "plots" / f"final_distribution.{fmt}"
    _save(fig, path, fmt)
    plt.close(fig)
    return path
