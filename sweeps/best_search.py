"""The strongest fuzzy learner of this shape on chase-ball (issue 14): a random search.

The shape is fixed: the 27-rule FCS, one winner per rule among its 6 candidate
actions, the paper's protocol (30 blocks x 10 trials, the poses alternating, the
best FCS of the last block, a greedy noisy test from both poses). Searched:
structural variants (credit x target x exploration schedule x best-FCS rule, the
selection being strength-based, ``egreedy``) and, per variant, SAMPLES random
learner hyperparameters (alpha, gamma, lambda, epsilon, optimistic q_init,
explore_final), SEEDS learners each, in one batched ``fqjax.train`` call; the best
TOP samples of each variant are re-run on CONFIRM new seeds (root key 1), and the
FINAL best confirmed configurations of all variants once more on 1024 seeds (root
key 3), which picks the winner. The score is the fraction of learners whose best
FCS passes the greedy test from both poses. Writes JSON to OUT:

    python sweeps/best_search.py --samples 128 --seeds 8 --top 4 --confirm 256 --out docs/best
    python sweeps/best_search.py --final-only --out docs/best     # the last stage again

``fqjax tune`` (docs/tune.md) is the general form of this search (any sampler, pruning,
resume, several hosts); this script stays because the documented results and the JSON
other scripts read come from its random streams (``sweeps/tune_cartpole_optimistic.toml``
is its CartPole search with TPE).
"""
from __future__ import annotations

import argparse
import itertools
import time
from pathlib import Path

import fqjax  # noqa: F401  (gives JAX one CPU device per core before it starts)

STRUCTURE = {"credit": ("all", "action_set"), "target": ("sarsa", "q"),
             "explore": ("linear", "cosine"), "best": ("payoff", "retest")}


def variants(selection="egreedy"):
    """The structures searched: all 16 for the strength-based search on chase-ball;
    for another selection (or ``--default-structure``), the selection's own."""
    if selection != "egreedy":
        return [{}]
    return [dict(zip(STRUCTURE, combo)) for combo in itertools.product(*STRUCTURE.values())]


def sample(rng, n, selection="egreedy", q_scale=1.0):
    """Random learner hyperparameters: strength-based ones (optimistic q_init up to
    ``q_scale``: chase-ball's q are payoff-sized, a gymnax task's return-sized), or
    the accuracy-based modes' own knobs."""
    import numpy as np
    lu = lambda lo, hi: np.exp(rng.uniform(np.log(lo), np.log(hi), n)).astype(np.float32)  # noqa
    u = lambda lo, hi: rng.uniform(lo, hi, n).astype(np.float32)  # noqa
    common = {"alpha": lu(0.02, 1.0), "gamma": u(0.5, 0.99), "lambda_": u(0.0, 0.95)}
    if selection in ("egreedy", "optimistic"):
        return {**common, "epsilon": lu(0.02, 0.8), "q_init": u(0.0, q_scale),
                "explore_final": u(0.0, 0.3)}
    return {**common, "nu": lu(1, 1e4), "dq0": lu(1e-6, 1e-2), "chi": lu(0.01, 1.0),
            "p_mut": lu(0.005, 0.3), "f_init": u(0.0, 1.0)}


ENV = None          # set by --env
SELECTION = "egreedy"
Q_MAX = None        # set by --q-max (return-sized q for gymnax tasks)
CHASE_BALL = False  # set by --chase-ball-settings


def run(variant, hp, seeds, seed0):
    import numpy as np
    env = fqjax.make_env(ENV or "chase_ball")
    if CHASE_BALL:
        from chase_ball_settings import settings
        config, base = settings(env, SELECTION, **variant)
    else:
        config = fqjax.default_config(env, selection=SELECTION, **variant)
        base = fqjax.default_params(config, env)
    n = len(next(iter(hp.values())))
    p = base.replace(**{k: np.repeat(v, seeds)
                                                     for k, v in hp.items()})
    if Q_MAX is not None:
        p = p.replace(q_max=Q_MAX)
    r = fqjax.train(seed0, config, p, n * seeds, env)
    _, suc = fqjax.evaluate(r)
    both = suc.all(axis=1).reshape(n, seeds).mean(axis=1)
    last = r.block_mean("payoff")[:, -1].reshape(n, seeds).mean(axis=1)
    return both, last


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=128)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--top", type=int, default=4)
    ap.add_argument("--confirm", type=int, default=256)
    ap.add_argument("--final", type=int, default=6, help="configurations in the last stage")
    ap.add_argument("--final-seeds", type=int, default=1024)
    ap.add_argument("--final-only", action="store_true", help="rerun only the last stage")
    ap.add_argument("--out", default="runs/best")
    ap.add_argument("--env", default=None, help="another task (e.g. CartPole-v1)")
    ap.add_argument("--selection", default="egreedy",
                    choices=["egreedy", "optimistic", "paper", "xcs"])
    ap.add_argument("--q-scale", type=float, default=1.0, help="q_init samples in [0, Q]")
    ap.add_argument("--q-max", type=float, default=None, help="the q guard (default 100)")
    ap.add_argument("--name", default="best_search", help="output file name")
    ap.add_argument("--chase-ball-settings", action="store_true",
                    help="the base as the defaults were before they were derived per task "
                         "(3 sets per input, chase-ball's numbers; sweeps/chase_ball_settings.py):"
                         " the searches of docs/gymnax.md ran so")
    args = ap.parse_args()
    global ENV, SELECTION, Q_MAX, CHASE_BALL
    ENV, SELECTION, Q_MAX = args.env, args.selection, args.q_max
    CHASE_BALL = args.chase_ball_settings
    import json

    import numpy as np

    from fqjax import files
    rng = np.random.default_rng(0)
    out = Path(args.out) / f"{args.name}.json"
    results = json.loads(out.read_text())["variants"] if args.final_only else []
    t0 = time.time()
    for variant in ([] if args.final_only else variants(args.selection)):
        hp = sample(rng, args.samples, args.selection, args.q_scale)
        both, last = run(variant, hp, args.seeds, seed0=0)
        top = np.argsort(-(both + 0.1 * last))[:args.top]
        c_both, c_last = run(variant, {k: v[top] for k, v in hp.items()}, args.confirm, seed0=1)
        entry = {"variant": variant, "search_best": float(both.max()),
                 "search_mean": float(both.mean()),
                 "confirmed": [{"params": {k: float(v[i]) for k, v in hp.items()},
                                "test_both": float(c_both[j]), "payoff_block30": float(c_last[j])}
                               for j, i in enumerate(top)]}
        results.append(entry)
        best = max(entry["confirmed"], key=lambda c: c["test_both"])
        print(f"{variant}: search best {both.max():.3f} mean {both.mean():.3f}; confirmed best "
              f"{best['test_both']:.3f} {best['params']} ({time.time() - t0:.0f} s)", flush=True)
        files.write_json(out, {"variants": results})
    pool = sorted(((c["test_both"], e["variant"], c["params"]) for e in results
                   for c in e["confirmed"]), key=lambda x: -x[0])[:args.final]
    final = []
    for score, variant, params in pool:
        hp = {k: np.asarray([v], np.float32) for k, v in params.items()}
        f_both, f_last = run(variant, hp, args.final_seeds, seed0=3)
        final.append({"variant": variant, "params": params, "confirmed_test_both": score,
                      "final_test_both": float(f_both[0]), "final_payoff_block30": float(f_last[0]),
                      "final_seeds": args.final_seeds})
        print(f"final {variant} {params}: confirmed {score:.3f}, final {f_both[0]:.3f} "
              f"({time.time() - t0:.0f} s)", flush=True)
    final.sort(key=lambda e: -e["final_test_both"])
    files.write_json(out, {"variants": results, "final": final})


if __name__ == "__main__":
    main()
