"""Figures: the learning curve (the paper's Fig. 5) and test trajectories (Fig. 6).

Needs matplotlib (``pip install 'fqjax[plot]'``); host-side only.
"""
from __future__ import annotations

import numpy as np

from fqjax.io import atomic_path


def _pyplot():
    try:
        import matplotlib
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError("plots need matplotlib: pip install 'fqjax[plot]'") from err
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path, fmt: str = "png"):
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, bbox_inches="tight", format=fmt)


def learning_curve(path, trial_stats, block_stats, trials_per_block: int, title: str = ""):
    """Normalised payoff per trial and per block: mean with a 95% band over learners.

    ``trial_stats`` and ``block_stats`` are (mean, low, high) arrays.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    t = np.arange(1, len(trial_stats[0]) + 1)
    ax.plot(t, trial_stats[0], lw=0.8, color="tab:blue", label="per trial")
    ax.fill_between(t, trial_stats[1], trial_stats[2], color="tab:blue", alpha=0.2, lw=0)
    b = (np.arange(len(block_stats[0])) + 0.5) * trials_per_block + 0.5
    ax.errorbar(b, block_stats[0], yerr=[block_stats[0] - block_stats[1],
                                         block_stats[2] - block_stats[0]],
                fmt="o-", color="tab:red", ms=3, lw=1.2, capsize=2, label="per block")
    ax.set(xlabel="trial", ylabel="normalised payoff", ylim=(0, 1), title=title)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left")
    _save(fig, path)
    plt.close(fig)


def trajectories(path, rollouts, env_params, labels, title: str = ""):
    """Test trajectories over a drawing of the pitch, ball and goal (Fig. 6).

    ``rollouts``: a list of :class:`fqjax.Rollout` (NumPy) to draw.
    """
    plt = _pyplot()
    p = env_params
    fig, ax = plt.subplots(figsize=(7.5, 5))
    ax.add_patch(plt.Rectangle((0, 0), float(p.field_width), float(p.field_height),
                               fill=False, lw=1.5, color="green"))
    ax.plot([float(p.goal_x)] * 2, [float(p.goal_y) - 30, float(p.goal_y) + 30],
            color="gold", lw=6, solid_capstyle="butt", label="goal")
    ax.add_patch(plt.Circle((float(p.ball_x), float(p.ball_y)), 4, color="orange", zorder=3))
    ax.add_patch(plt.Circle((float(p.ball_x), float(p.ball_y)), float(p.d_near), fill=False,
                            ls=":", color="orange"))
    for r, label, color in zip(rollouts, labels, ["tab:blue", "tab:red", "tab:purple"]):
        n = int(r.steps) + 1
        xy = np.asarray(r.poses)[:n]
        ok = "behind the ball" if bool(r.success) else "failed"
        ax.plot(xy[:, 0], xy[:, 1], "-", color=color, lw=1.5,
                label=f"{label}: {ok}, {int(r.steps)} steps")
        step = max(1, n // 12)
        ax.quiver(xy[::step, 0], xy[::step, 1], np.cos(xy[::step, 2]), np.sin(xy[::step, 2]),
                  color=color, scale=30, width=0.004)
    ax.set(xlim=(-5, float(p.field_width) + 5), ylim=(-5, float(p.field_height) + 5),
           aspect="equal", xlabel="x (cm)", ylabel="y (cm)", title=title)
    ax.legend(loc="lower right", fontsize=8)
    _save(fig, path)
    plt.close(fig)


def block_curves(path, curves, title: str = "", ylabel: str = "normalised payoff"):
    """Per-block curves with 95% bands: ``curves`` maps a label to (mean, low, high)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, (mean, lo, hi) in curves.items():
        b = np.arange(1, len(mean) + 1)
        dashed = "off" in label
        line, = ax.plot(b, mean, "--" if dashed else "-", lw=1.5, label=label)
        ax.fill_between(b, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
    ax.set(xlabel="block (10 trials)", ylabel=ylabel, ylim=(0, 1), title=title)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    _save(fig, path)
    plt.close(fig)


def membership_functions(path, fcs, title: str = "fuzzy partitions"):
    """Each input's membership functions (a :class:`fqjax.deploy.FCS`)."""
    from fqjax import deploy
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(11, 3))
    for i, (ax, c) in enumerate(zip(axes, fcs.centers)):
        lo, hi = (0.0, max(200.0, 1.5 * c[-1])) if i == 0 else (-np.pi / 2, np.pi / 2)
        x = np.linspace(min(lo, c[0]), max(hi, c[-1]), 800).astype(np.float32)
        mu = deploy.memberships(x, c, fcs.membership, fcs.plateau)
        scale = 1.0 if i == 0 else 180.0 / np.pi
        for label, m in zip(deploy.set_labels(len(c), i), mu):
            ax.plot(x * scale, m, label=label)
        ax.set(xlabel=deploy.INPUTS[i] + (" (cm)" if i == 0 else " (deg)"), ylim=(-0.05, 1.05))
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    _save(fig, path)
    plt.close(fig)


def policy_map(path, fcs, goal_angles_deg=(-30.0, 0.0, 30.0), title: str = "learned policy"):
    """The FCS's command over the (distance, ball angle) plane, for a few goal angles."""
    from matplotlib.colors import ListedColormap

    from fqjax import deploy
    plt = _pyplot()
    ctrl = deploy.Controller(fcs)
    d = np.linspace(0.0, 200.0, 161)
    b = np.linspace(-90.0, 90.0, 181)
    dd, bb = np.meshgrid(d, b)
    cmap = ListedColormap(["tab:green", "tab:blue", "tab:orange", "tab:cyan", "tab:red",
                           "tab:gray"])
    fig, axes = plt.subplots(1, len(goal_angles_deg), figsize=(4 * len(goal_angles_deg), 3.6),
                             sharey=True)
    for ax, g in zip(np.atleast_1d(axes), goal_angles_deg):
        obs = np.stack([dd.ravel(), np.radians(bb.ravel()),
                        np.full(dd.size, np.radians(g))], axis=1).astype(np.float32)
        cmd = ctrl.command(obs).reshape(dd.shape)
        ax.pcolormesh(dd, bb, cmd, cmap=cmap, vmin=-0.5, vmax=5.5, shading="auto")
        ax.set(xlabel="distance to ball (cm)", title=f"goal angle {g:+.0f} deg")
    np.atleast_1d(axes)[0].set_ylabel("ball angle (deg, + = left)")
    handles = [plt.Rectangle((0, 0), 1, 1, color=cmap(k)) for k in range(6)]
    fig.legend(handles, deploy.COMMANDS, loc="lower center", ncol=6, fontsize=7)
    fig.suptitle(title)
    fig.subplots_adjust(bottom=0.25)
    _save(fig, path)
    plt.close(fig)
