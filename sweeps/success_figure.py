"""Success from all test starts against environment steps, per task (issue 23, item 5):
the fuzzy learner at its defaults, tile-coded Sarsa(λ) and rejax's PPO and DQN, from
the JSONs the other scripts wrote; prints each method's steps and seconds to 90%.

    python sweeps/success_figure.py --task CartPole-v1

Reads (under ``--docs``, default docs/, in the folder ``--dir``, default
``gymnax_defaults``; ``continuous`` for the continuous-action tasks)
``DIR/TASK_curve.json`` (``sweeps/success_curve.py``), ``tile_sarsa/TASK.json``
(``sweeps/tile_sarsa.py --test-every``) and ``DIR/peers_TASK*.json``
(``sweeps/peers_gymnax.py``, ``sweeps/peers_continuous.py``: each peer's point is its
own training to that budget); draws ``DIR/TASK_vs_steps.png`` there (or at ``--out``).
"To 90%": the first stop (fuzzy, tile) or the smallest budget (peers) whose success is
at least 0.9, with its steps per learner (seed) and the wall seconds of the run that
reached it; the fuzzy learner's steps both without and with its re-test's.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import fqjax

DOCS = Path(__file__).resolve().parent.parent / "docs"


def series(task, docs=DOCS, folder="gymnax_defaults"):
    """{label: [(steps per learner, success, (lo, hi), seconds of the run, count)]}."""
    out = {}
    docs = Path(docs)
    d = docs / folder
    curve = d / f"{task}_curve.json"
    if curve.exists():
        c = json.loads(curve.read_text())
        n = c["learners"]
        out[f"fqjax optimistic, {n} learners (training steps)"] = [
            (r["train_steps_per_learner"], r["test_all"], r["test_all_ci95"], r["train_wall_s"], n)
            for r in c["curve"]]
        if c["best"] == "retest":
            out[f"fqjax optimistic, {n} learners (training + re-test steps)"] = [
                (r["steps_per_learner"], r["test_all"], r["test_all_ci95"], r["train_wall_s"], n)
                for r in c["curve"]]
    tile = docs / "tile_sarsa" / f"{task}.json"
    if tile.exists():
        t = json.loads(tile.read_text())
        if "curve" in t:
            out[f"tile-coded Sarsa(λ), {t['seeds']} seeds"] = [
                (r["steps_per_learner"], r["test_all"], r["test_all_ci95"], None, t["seeds"])
                for r in t["curve"]]
    peers = {}
    for f in sorted(d.glob(f"peers_{task}_*.json")):
        for r in json.loads(f.read_text()):
            if r["algo"] == "fixed":
                continue
            peers.setdefault(r["algo"], {})[r["steps_per_seed"]] = r
    for algo, rows in sorted(peers.items()):
        pts = [(float(s), r["test_all"], r["test_all_ci95"], r["train_s"], r["seeds"])
               for s, r in sorted(rows.items())]
        counts = " or ".join(str(c) for c in sorted({p[4] for p in pts}, reverse=True))
        out[f"rejax {algo.upper()}, {counts} seeds"] = pts
    return out


def to_target(points, target=0.9):
    """(steps, seconds) of the first point at or above ``target``, or None."""
    for steps, rate, _, sec, _ in points:
        if rate >= target:
            return steps, sec
    return None


def table(task, s, target):
    """The Markdown table: per method its largest budget's success and the steps (and
    seconds) to ``target``."""
    lines = [f"| {task}: method | most steps tried | success there | steps to {target:.0%} "
             "| wall s of that run |", "|---|---:|---|---:|---:|"]
    for label, pts in s.items():
        hit = to_target(pts, target)
        last = pts[-1]
        where = ("not reached" if hit is None else f"{hit[0]:,.0f}")
        sec = "" if hit is None or hit[1] is None else f"{hit[1]:.0f}"
        lines.append(f"| {label} | {last[0]:,.0f} | {last[1]:.3f} [{last[2][0]:.3f}, "
                     f"{last[2][1]:.3f}] | {where} | {sec} |")
    return "\n".join(lines)


def figure(task, s, target, path):
    """Success against steps per learner, every method, 95% CIs shaded."""
    plt = fqjax.pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    for label, pts in s.items():
        x = [p[0] for p in pts]
        y = [p[1] for p in pts]
        lo = [p[2][0] for p in pts]
        hi = [p[2][1] for p in pts]
        style = "o-" if len(pts) > 3 else "s--"
        line, = ax.plot(x, y, style, ms=3.5, label=label)
        ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.12, lw=0)
    ax.axhline(target, color="grey", lw=0.8, ls=":")
    ax.set_xscale("log")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("environment steps per learner (seed)")
    ax.set_ylabel("succeeds from all 10 test starts")
    ax.set_title(f"{task}: success against environment steps (95% CIs shaded)", fontsize=9)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2)
    fig.tight_layout()
    fqjax.save_figure(fig, path, dpi=110, bbox_inches=None)
    plt.close(fig)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default=None, help="a gymnax task (required)")
    ap.add_argument("--target", type=float, default=0.9)
    ap.add_argument("--docs", default=str(DOCS), help="the folder the JSONs are read from")
    ap.add_argument("--out", default=None,
                    help="the figure (a .png path, or a folder for TASK_vs_steps.png; default "
                         "DOCS/DIR/)")
    ap.add_argument("--dir", default="gymnax_defaults",
                    help="the folder under --docs holding the task's JSONs (continuous: the "
                         "continuous-action tasks)")
    ap.add_argument("--tiny", action="store_true",
                    help="the test's run (tests/test_sweeps.py): CartPole-v1 from docs/ (read "
                         "only); writes only under --out")
    a = ap.parse_args(argv)
    if a.tiny:
        if a.out is None:
            ap.error("--tiny writes its figure to --out only: give --out")
        ap.set_defaults(task="CartPole-v1")
        a = ap.parse_args(argv)
    if a.task is None:
        ap.error("--task is required")
    return a


def main(argv=None):
    a = parse_args(argv)
    s = series(a.task, a.docs, a.dir)
    if not s:
        raise SystemExit(f"no results for {a.task} under {a.docs}")
    print(table(a.task, s, a.target))
    path = Path(a.docs) / a.dir if a.out is None else Path(a.out)
    if path.suffix != ".png":
        path = path / f"{a.task}_vs_steps.png"
    figure(a.task, s, a.target, path)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
