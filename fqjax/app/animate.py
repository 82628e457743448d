"""``fqjax animate FCS_FILE --out run.gif``: the greedy test runs of a saved FCS as an
animated GIF (or MP4 with ffmpeg), for slides and papers.

The FCS file (version 2) carries the env it was trained on (its ``make_env`` spec and
numbers), the config and the learner's params, so the runs are the ones
``fqjax.evaluate`` scored: the same test starts, the same keys (from the file's root
key and learner id).
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from fqjax import keys
from fqjax.config import Config, Params
from fqjax.env.registry import resolve
from fqjax.files import atomic_path
from fqjax.learner.rollout import jit_test_run
from fqjax.plotting import pyplot
from fqjax.portable import deploy


def fcs_runs(path, runs: int | None = None):
    """(FCS, env, Params, [Rollout]) of a saved FCS: its greedy test runs, as evaluated."""
    fcs = deploy.load(path)
    env = resolve(dict(fcs.env.get("spec", {"name": "chase_ball"})))
    known = {f.name for f in dataclasses.fields(Config)}
    cfg = {k: v for k, v in fcs.config.items() if k in known}
    cfg["centers"] = tuple(tuple(c) for c in fcs.centers)
    config = Config(**cfg)
    env_params = env.params
    numbers = fcs.env.get("params", {})
    if numbers:
        env_params = env.params.replace(**{k: (np.asarray(v, np.float32) if not isinstance(v, bool)
                                               else v) for k, v in numbers.items()})
    params = Params(**fcs.params, env=env_params)
    key = jnp.asarray(np.asarray(fcs.meta.get("key", [0, 0]), np.uint32))
    lkey = jax.random.fold_in(key, int(fcs.meta.get("learner_id", 0)))
    n = env.num_test_starts if runs is None else runs
    rolls = [jax.device_get(jit_test_run(keys.test_key(lkey, j), jnp.asarray(fcs.winners),
                                         jnp.int32(j % env.num_test_starts), params, config,
                                         env)) for j in range(n)]
    return fcs, env, params, rolls


def _pitch_frames(plt, fcs, params, rolls):
    """Chase-ball: the pitch per test run, robot, path and field of view per frame;
    returns (figure, frame function)."""
    e = params.env
    fig, axes = plt.subplots(1, len(rolls), figsize=(4.2 * len(rolls), 3.2), squeeze=False)
    arts = []
    for ax, r in zip(axes[0], rolls):
        ax.add_patch(plt.Rectangle((0, 0), float(e.field_width), float(e.field_height),
                                   color="#3a7d3a"))
        ax.plot([float(e.goal_x)] * 2, [float(e.goal_y) - 30, float(e.goal_y) + 30],
                color="gold", lw=5)
        ax.add_patch(plt.Circle((float(e.ball_x), float(e.ball_y)), 4, color="orange"))
        ax.set(xlim=(-5, float(e.field_width) + 5), ylim=(-5, float(e.field_height) + 5),
               aspect="equal", xticks=[], yticks=[])
        line, = ax.plot([], [], color="white", lw=1.5)
        robot, = ax.plot([], [], marker=(3, 0, 0), ms=10, color="#1f77b4")
        fov, = ax.plot([], [], color="white", lw=0.8, alpha=0.7)
        title = ax.set_title("", fontsize=8)
        arts.append((r, line, robot, fov, title))

    def frame(t):
        out = []
        for r, line, robot, fov, title in arts:
            k = min(t, int(r.steps))
            xy = np.asarray(r.states.pose)[:k + 1]
            x, y, h = xy[-1]
            line.set_data(xy[:, 0], xy[:, 1])
            robot.set_data([x], [y])
            robot.set_marker((3, 0, math.degrees(h) - 90))
            a1, a2, rr = h - float(e.fov), h + float(e.fov), 50
            fov.set_data([x + rr * math.cos(a1), x, x + rr * math.cos(a2)],
                         [y + rr * math.sin(a1), y, y + rr * math.sin(a2)])
            cmd = fcs.commands[int(np.asarray(r.commands)[k])] if k < int(r.steps) else (
                "success" if bool(r.success) else "failed")
            title.set_text(f"step {k}: {cmd}")
            out += [line, robot, fov, title]
        return out
    return fig, frame


def _trace_frames(plt, fcs, rolls, n):
    """Any other env: each input's trace over the steps; returns (figure, frame
    function)."""
    names = fcs.inputs
    fig, axes = plt.subplots(len(names), 1, figsize=(6, 1.3 * len(names) + 0.5), squeeze=False,
                             sharex=True)
    lines = []
    for i, ax in enumerate(axes[:, 0]):
        ax.set_ylabel(names[i], fontsize=7)
        ax.set_xlim(0, n)
        vals = np.concatenate([np.asarray(r.obs)[:int(r.steps) + 1, i] for r in rolls])
        pad = 0.05 * (np.ptp(vals) or 1)
        ax.set_ylim(vals.min() - pad, vals.max() + pad)
        lines.append([ax.plot([], [], lw=1)[0] for _ in rolls])

    def frame(t):
        out = []
        for i, row in enumerate(lines):
            for r, line in zip(rolls, row):
                k = min(t, int(r.steps))
                line.set_data(np.arange(k + 1), np.asarray(r.obs)[:k + 1, i])
                out.append(line)
        return out
    return fig, frame


def animate(path, out, runs: int | None = None, fps: int = 12) -> Path:
    """Writes the animation of ``path``'s test runs to ``out`` (.gif, or .mp4 with ffmpeg)."""
    from matplotlib import animation
    plt = pyplot()
    fcs, _, params, rolls = fcs_runs(path, runs)
    rolls = rolls[:3]
    n = max(int(r.steps) for r in rolls) + 1
    if hasattr(rolls[0].states, "pose"):
        fig, frame = _pitch_frames(plt, fcs, params, rolls)
    else:
        fig, frame = _trace_frames(plt, fcs, rolls, n)
    anim = animation.FuncAnimation(fig, frame, frames=n, interval=1000 / fps, blit=False)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp:
        writer = animation.PillowWriter(fps=fps) if out.suffix.lower() == ".gif" else \
            animation.FFMpegWriter(fps=fps)
        anim.save(str(tmp), writer=writer, dpi=80)
    plt.close(fig)
    return out
