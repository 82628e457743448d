"""The tile-coded Sarsa baseline (sweeps/tile_sarsa.py) against a public reproduction
of Sutton & Barto's Fig. 10.2 (issue 23, docs/gymnax.md): one-step semi-gradient Sarsa
on Mountain Car, 8 tilings, alpha = 0.5 / 8, zero weights, greedy, no time limit.

The book's own curve is not at hand here; the reproduction is the code of Shangtong
Zhang's ``reinforcement-learning-an-introduction`` (``chapter10/mountain_car.py``, the
book's tiles3 hashing, pure Python and NumPy). This script runs that code unchanged
(``--repro DIR``: the folder holding its ``mountain_car.py``; not shipped here) for
``--runs`` runs, and with ``--ours`` (a ``tile_sarsa.py --lam 0 --alpha 0.5 --max-steps
5000 --trials 500`` JSON) prints both steps-per-episode curves side by side and draws
them to ``--out``'s PNG:

    python sweeps/tile_sarsa.py --task MountainCar-v0 --lam 0 --alpha 0.5 --max-steps 5000 \\
        --trials 500 --seeds 128 --seed 2034 --out docs/tile_sarsa/MountainCar-v0_fig10_2.json
    python sweeps/fig10_2_reference.py --repro PATH/chapter10 --runs 100 \\
        --ours docs/tile_sarsa/MountainCar-v0_fig10_2.json --out docs/tile_sarsa/fig10_2_reference.json
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

#: Episodes the comparison prints (1-based).
SHOWN = (1, 2, 5, 10, 20, 50, 100, 200, 300, 400, 500)


def run_reference(repro: Path, alpha: float, runs: int, episodes: int, seed: int) -> dict:
    """The reproduction's one-step Sarsa, ``runs`` runs: mean steps per episode."""
    sys.path.insert(0, str(repro))
    import mountain_car as mc                      # the reproduction's module, unchanged
    np.random.seed(seed)
    t0 = time.perf_counter()
    steps = np.zeros((runs, episodes))
    for r in range(runs):
        vf = mc.ValueFunction(alpha, 8)
        for e in range(episodes):
            steps[r, e] = mc.semi_gradient_n_step_sarsa(vf)
    return {"source": "ShangtongZhang/reinforcement-learning-an-introduction chapter10/mountain_car.py",
            "alpha": f"{alpha}/8", "runs": runs, "episodes": episodes, "seed": seed,
            "seconds": time.perf_counter() - t0,
            "steps_per_episode_mean": steps.mean(0).tolist(),
            "steps_per_episode_se": (steps.std(0, ddof=1) / np.sqrt(runs)).tolist()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repro", required=True, help="the folder with the reproduction's mountain_car.py")
    ap.add_argument("--alpha", type=float, default=0.5)
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--episodes", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ours", default=None, help="a tile_sarsa.py JSON at the same settings")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    ref = run_reference(Path(a.repro), a.alpha, a.runs, a.episodes, a.seed)
    doc = {"reference": ref}
    if a.ours:
        ours = json.loads(Path(a.ours).read_text())
        doc["ours"] = {k: ours[k] for k in ("seeds", "seed", "lambda", "alpha", "max_steps",
                                            "trials_at_time_limit", "steps_per_trial_mean")}
        r, o = ref["steps_per_episode_mean"], ours["steps_per_trial_mean"]
        print("episode  reproduction  tile_sarsa.py")
        for e in SHOWN:
            if e <= min(len(r), len(o)):
                print(f"{e:7d}  {r[e - 1]:12.0f}  {o[e - 1]:13.0f}")
        n = min(len(r), len(o))
        ratio = np.asarray(o[:n]) / np.asarray(r[:n])
        doc["ratio_ours_over_reference"] = {"episodes_1_10": float(ratio[:10].mean()),
                                            "episodes_11_100": float(ratio[10:100].mean()),
                                            "episodes_101_500": float(ratio[100:].mean())}
        print(json.dumps(doc["ratio_ours_over_reference"]))
        _plot(r, o, ref, ours, Path(a.out).with_suffix(".png"))
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(doc, indent=1) + "\n")


def _plot(r, o, ref, ours, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.plot(np.arange(1, len(r) + 1), r, label=f"reproduction of Fig. 10.2, {ref['runs']} runs")
    ax.plot(np.arange(1, len(o) + 1), o, label=f"sweeps/tile_sarsa.py, {ours['seeds']} seeds", alpha=0.8)
    ax.set_yscale("log")
    ax.set_xlabel("episode")
    ax.set_ylabel("steps per episode (mean)")
    ax.set_title("Mountain Car, one-step Sarsa, 8 tilings, alpha = 0.5/8")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
