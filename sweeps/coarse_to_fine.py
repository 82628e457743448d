"""A grid refined during training (issue 23, docs/defaults_study/README.md,
"Resolution"): ``optimistic`` at its shipped defaults trains ``--k`` blocks on a coarse
grid (``--coarse`` sets per input), each learner's state is carried to the fine grid
(``--fine`` sets) by the coarse grid's own fuzzy interpolation, and the remaining
blocks train on the fine grid; then the greedy test from every test start, as
``fqjax train`` does (best FCS by re-test).

    python sweeps/coarse_to_fine.py --task MountainCar-v0 --seed 0 --coarse 4 --fine 6 --k 10
    python sweeps/coarse_to_fine.py --task swing --seed 0

The carry: the fine rule whose centres are the point p gets q, Delta q and fitness
``sum_c phi_c(p) x_c`` over the coarse rules c (phi: the coarse grid's normalised
firing strengths at p, Eq. 3), its fire count likewise (rounded), and as its command
the argmax of its carried q. The run continues through ``fqjax.train(init=...)`` with
the fine config in place of the coarse one (a study-only use: ``init`` expects the
same grid). ``park``, ``reach`` and ``swing`` are sweeps/defaults_study.py's user
envs. One JSON line per seed is appended to ``--out``.
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import fqjax
from fqjax.core import fuzzy

sys.path.insert(0, str(Path(__file__).resolve().parent))
from unbounded_ranges import _env  # noqa: E402  (a script beside this one)


def carry(state, coarse, fine):
    """``state`` (learner-first leaves) of the coarse grid as a state of the fine one."""
    points = jnp.asarray(list(itertools.product(*fine.centers)), jnp.float32)  # row-major
    w = np.asarray(jax.vmap(lambda p: fuzzy.firing_strengths(p, coarse))(points))
    lerp = lambda x: np.einsum("fc,nc...->nf...", w, np.asarray(x, np.float64))  # noqa: E731
    q = lerp(state.q).astype(np.float32)
    fired = np.asarray(state.fired)
    return state.replace(q=q, dq=lerp(state.dq).astype(np.float32),
                         fitness=lerp(state.fitness).astype(np.float32),
                         winners=q.argmax(-1).astype(np.asarray(state.winners).dtype),
                         fired=np.rint(lerp(fired)).astype(fired.dtype))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="MountainCar-v0")
    ap.add_argument("--learners", type=int, default=256)
    ap.add_argument("--seed", type=int, nargs="+", default=[0])
    ap.add_argument("--coarse", type=int, default=4)
    ap.add_argument("--fine", type=int, default=6)
    ap.add_argument("--k", type=int, default=10, help="blocks on the coarse grid")
    ap.add_argument("--out", default="runs/coarse_to_fine.jsonl")
    a = ap.parse_args()
    env = _env(a.task, {}, [])
    coarse = fqjax.default_config(env, sets_per_input=a.coarse, selection="optimistic")
    fine = fqjax.default_config(env, sets_per_input=a.fine, selection="optimistic")
    if not 0 < a.k < fine.blocks:
        ap.error(f"--k must be in (0, {fine.blocks}), got {a.k}")
    params = fqjax.default_params(fine, env)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    for seed in a.seed:
        t0 = time.perf_counter()
        first = fqjax.train(seed, coarse.replace(blocks=a.k), params, a.learners, env,
                            stepping="lockstep")
        init = dataclasses.replace(first, state=carry(first.state, coarse, fine),
                                   config=fine.replace(blocks=a.k))
        r = fqjax.train(None, fine.replace(blocks=fine.blocks - a.k), init=init)
        _, suc = fqjax.evaluate(r)
        every = suc.all(axis=1)
        rate, lo, hi = fqjax.wilson_ci(int(every.sum()), every.size)
        row = dict(task=a.task, seed=seed, learners=a.learners, coarse=a.coarse, fine=a.fine,
                   k=a.k, test_all=rate, test_all_ci95=[lo, hi],
                   test_success_per_run=float(suc.mean()),
                   payoff_last_block=float(r.block_mean("payoff").mean(0)[-1]),
                   steps_per_learner=float(r.steps.sum(1).mean()),
                   wall_s=time.perf_counter() - t0)
        print(json.dumps(row), flush=True)
        with open(a.out, "a") as f:
            f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
