"""Figures of one run: the learning curve (the paper's Fig. 5), test trajectories
(Fig. 6), partitions, the policy map and observation traces.

Needs matplotlib (``pip install 'fqjax[plot]'``); host-side only.
"""
from __future__ import annotations

import numpy as np

from fqjax.plotting import input_span, pyplot, save


def learning_curve(path, trial_stats, block_stats, trials_per_block: int, title: str = ""):
    """Normalised payoff per trial and per block: mean with a 95% band over learners.

    ``trial_stats`` and ``block_stats`` are (mean, low, high) arrays.
    """
    plt = pyplot()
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
    save(fig, path)
    plt.close(fig)


def trajectories(path, rollouts, env_params, labels, title: str = ""):
    """Test trajectories over a drawing of the pitch, ball and goal (Fig. 6).

    ``rollouts``: a list of :class:`fqjax.Rollout` (NumPy) to draw.
    """
    plt = pyplot()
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
    save(fig, path)
    plt.close(fig)


def membership_functions(path, fcs, title: str = "fuzzy partitions"):
    """Each input's membership functions (a :class:`fqjax.deploy.FCS`)."""
    from fqjax.portable import deploy
    plt = pyplot()
    n = len(fcs.centers)
    fig, axes = plt.subplots(1, n, figsize=(3.7 * n, 3), squeeze=False)
    for i, (ax, c) in enumerate(zip(axes[0], fcs.centers)):
        angle = fcs.inputs[i].endswith("angle")
        if fcs.inputs[i] == "distance":   # chase-ball's shoulders, drawn to 200 cm
            lo, hi = 0.0, max(200.0, 1.5 * c[-1])
        else:
            pad = 0.25 * (c[-1] - c[0])
            lo, hi = (-np.pi / 2, np.pi / 2) if angle else (c[0] - pad, c[-1] + pad)
        x = np.linspace(min(lo, c[0]), max(hi, c[-1]), 800).astype(np.float32)
        mu = deploy.memberships(x, c, fcs.membership, fcs.plateau)
        scale = 180.0 / np.pi if angle else 1.0
        for label, m in zip(fcs.labels[i], mu):
            ax.plot(x * scale, m, label=label)
        unit = " (deg)" if angle else (" (cm)" if fcs.inputs[i] == "distance" else "")
        ax.set(xlabel=fcs.inputs[i] + unit, ylim=(-0.05, 1.05))
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    save(fig, path)
    plt.close(fig)


def policy_map(path, fcs, title: str = "learned policy", panels: int = 3):
    """The FCS's command over the plane of its first two inputs, for ``panels``
    values of the third (its outer and middle centres; the rest at their middle
    centre). Chase-ball: the distance x ball-angle plane for goal angles -20, 0, 20 deg.
    """
    from matplotlib.colors import ListedColormap

    from fqjax.portable import deploy
    plt = pyplot()
    ctrl = deploy.Controller(fcs)
    c = [np.asarray(x, np.float64) for x in fcs.centers]
    mid = [x[len(x) // 2] for x in c]
    angle = [name.endswith("angle") for name in fcs.inputs]
    span = lambda i: input_span(fcs, i)  # noqa: E731

    if fcs.inference == "blend" and fcs.actions is not None:
        _blend_map(path, fcs, ctrl, title)
        return
    if len(c) == 1:
        xs = np.linspace(*span(0), 400)
        cmd = ctrl.command(xs[:, None].astype(np.float32))
        fig, ax = plt.subplots(figsize=(7, 2))
        ax.pcolormesh(xs, [0, 1], np.vstack([cmd, cmd]), cmap="tab10", vmin=-0.5, vmax=9.5,
                      shading="nearest")      # (a band: C, X and Y the same shape)
        ax.set(xlabel=fcs.inputs[0], yticks=[], title=title)
        save(fig, path)
        plt.close(fig)
        return
    gx = np.linspace(*span(0), 161)
    gy = np.linspace(*span(1), 181)
    xx, yy = np.meshgrid(gx, gy)
    third = [None] if len(c) < 3 else [c[2][0], c[2][len(c[2]) // 2], c[2][-1]][:panels]
    k = fcs.num_actions
    colors = ["tab:green", "tab:blue", "tab:orange", "tab:cyan", "tab:red", "tab:gray",
              "tab:purple", "tab:brown", "tab:pink", "tab:olive"]
    cmap = ListedColormap((colors * (k // len(colors) + 1))[:k])
    fig, axes = plt.subplots(1, len(third), figsize=(4 * len(third), 3.6), sharey=True,
                             squeeze=False)
    scale = [180.0 / np.pi if a else 1.0 for a in angle]
    for ax, g in zip(axes[0], third):
        cols = [xx.ravel(), yy.ravel()] + [np.full(xx.size, v) for v in mid[2:]]
        if g is not None:
            cols[2] = np.full(xx.size, g)
        cmd = ctrl.command(np.stack(cols, axis=1).astype(np.float32)).reshape(xx.shape)
        ax.pcolormesh(xx * scale[0], yy * scale[1], cmd, cmap=cmap, vmin=-0.5, vmax=k - 0.5,
                      shading="auto")
        ax.set(xlabel=fcs.inputs[0] + (" (deg)" if angle[0] else ""))
        if g is not None:
            ax.set_title(f"{fcs.inputs[2]} {g * scale[2]:+.3g}{' deg' if angle[2] else ''}")
    axes[0][0].set_ylabel(fcs.inputs[1] + (" (deg)" if angle[1] else ""))
    handles = [plt.Rectangle((0, 0), 1, 1, color=cmap(j)) for j in range(k)]
    fig.legend(handles, fcs.commands, loc="lower center", ncol=min(k, 6), fontsize=7)
    fig.suptitle(title)
    fig.subplots_adjust(bottom=0.25)
    save(fig, path)
    plt.close(fig)


def _blend_map(path, fcs, ctrl, title):
    """A blended FCS over continuous actions: its first action over the plane of its
    first two inputs (the rest at their middle centre), or along its one input."""
    plt = pyplot()
    c = [np.asarray(x, np.float64) for x in fcs.centers]
    name = (fcs.action_names or ["action"])[0]
    pts = fcs.actions[:, 0]
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    if len(c) == 1:
        xs = np.linspace(*input_span(fcs, 0), 400)
        ax.plot(xs, ctrl.action(xs[:, None].astype(np.float32))[:, 0])
        ax.set(xlabel=fcs.inputs[0], ylabel=name, title=title)
    else:
        xx, yy = np.meshgrid(np.linspace(*input_span(fcs, 0), 161),
                             np.linspace(*input_span(fcs, 1), 181))
        cols = [xx.ravel(), yy.ravel()] + [np.full(xx.size, x[len(x) // 2]) for x in c[2:]]
        u = ctrl.action(np.stack(cols, axis=1).astype(np.float32))[:, 0].reshape(xx.shape)
        mesh = ax.pcolormesh(xx, yy, u, cmap="coolwarm", vmin=pts.min(), vmax=pts.max(),
                             shading="auto")
        fig.colorbar(mesh, ax=ax, label=name)
        ax.set(xlabel=fcs.inputs[0], ylabel=fcs.inputs[1], title=title)
    save(fig, path)
    plt.close(fig)


def observation_traces(path, rollouts, names, labels, title: str = ""):
    """Each input of the learner over the test runs' steps (for envs without a drawing)."""
    plt = pyplot()
    n = len(names)
    fig, axes = plt.subplots(n, 1, figsize=(7, 1.6 * n + 0.6), sharex=True, squeeze=False)
    for r, label in zip(rollouts, labels):
        steps = int(r.steps) + 1
        obs = np.asarray(r.obs)[:steps]
        ok = "success" if bool(r.success) else "failed"
        for i in range(n):
            axes[i][0].plot(obs[:, i], lw=1, label=f"{label}: {ok}, {int(r.steps)} steps")
    for i, name in enumerate(names):
        axes[i][0].set_ylabel(name, fontsize=8)
        axes[i][0].grid(alpha=0.3)
    axes[-1][0].set_xlabel("step")
    axes[0][0].legend(fontsize=7, loc="upper right")
    fig.suptitle(title)
    save(fig, path)
    plt.close(fig)
