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

import fqjax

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


def setup(args, variant):
    """(env, Config, base Params) of one structural variant."""
    env = fqjax.make_env(args.env or "chase_ball")
    protocol = protocol_of(args)
    if args.chase_ball_settings:
        from chase_ball_settings import settings
        config, base = settings(env, args.selection, **variant, **protocol)
    else:
        config = fqjax.default_config(env, selection=args.selection, **variant, **protocol)
        base = fqjax.default_params(config, env)
    if args.q_max is not None:
        base = base.replace(q_max=args.q_max)
    return env, config, base


def protocol_of(args):
    """The protocol's length where given (else the Config's: the paper's 30 x 10)."""
    return {k: v for k, v in (("blocks", args.blocks),
                              ("trials_per_block", args.trials_per_block)) if v is not None}


def run(args, variant, hp, seeds, seed0):
    """(success from both poses, payoff of the last block) per sample of ``hp``, each
    the mean over ``seeds`` learners, in one ``fqjax.train`` call."""
    import numpy as np
    env, config, base = setup(args, variant)
    n = len(next(iter(hp.values())))
    p = base.replace(**{k: np.repeat(v, seeds) for k, v in hp.items()})
    r = fqjax.train(seed0, config, p, n * seeds, env)
    _, suc = fqjax.evaluate(r)
    both = suc.all(axis=1).reshape(n, seeds).mean(axis=1)
    last = r.block_mean("payoff")[:, -1].reshape(n, seeds).mean(axis=1)
    return both, last


#: --tiny: the smallest run of the same stages (tests/test_sweeps.py).
TINY = dict(samples=2, seeds=2, top=1, confirm=2, final=1, final_seeds=2, variants=1,
            selection="optimistic", blocks=1, trials_per_block=2)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=128)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--top", type=int, default=4)
    ap.add_argument("--confirm", type=int, default=256)
    ap.add_argument("--final", type=int, default=6, help="configurations in the last stage")
    ap.add_argument("--final-seeds", type=int, default=1024)
    ap.add_argument("--final-only", action="store_true", help="rerun only the last stage")
    ap.add_argument("--variants", type=int, default=None,
                    help="search only the first K structural variants")
    ap.add_argument("--blocks", type=int, default=None, help="blocks (default: the paper's 30)")
    ap.add_argument("--trials-per-block", type=int, default=None, help="(default 10)")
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
    ap.add_argument("--tiny", action="store_true",
                    help="the test's run (tests/test_sweeps.py): every stage at 2 samples x 2 "
                         "learners, 1 block of 2 trials, optimistic; writes only under --out")
    args = ap.parse_args(argv)
    if args.tiny:
        ap.set_defaults(**TINY)
        args = ap.parse_args(argv)
    return args


def search_variant(args, rng, variant):
    """Stage 1 and 2 of one variant: SAMPLES random settings on SEEDS learners each,
    the best TOP re-run on CONFIRM new learners (root key 1)."""
    import numpy as np
    hp = sample(rng, args.samples, args.selection, args.q_scale)
    both, last = run(args, variant, hp, args.seeds, seed0=0)
    top = np.argsort(-(both + 0.1 * last))[:args.top]
    c_both, c_last = run(args, variant, {k: v[top] for k, v in hp.items()}, args.confirm,
                         seed0=1)
    return {"variant": variant, "search_best": float(both.max()),
            "search_mean": float(both.mean()),
            "confirmed": [{"params": {k: float(v[i]) for k, v in hp.items()},
                           "test_both": float(c_both[j]), "payoff_block30": float(c_last[j])}
                          for j, i in enumerate(top)]}


def final_stage(args, results, t0):
    """Stage 3: the FINAL best confirmed settings of all variants on FINAL_SEEDS new
    learners (root key 3), best first."""
    import numpy as np
    pool = sorted(((c["test_both"], e["variant"], c["params"]) for e in results
                   for c in e["confirmed"]), key=lambda x: -x[0])[:args.final]
    final = []
    for score, variant, params in pool:
        hp = {k: np.asarray([v], np.float32) for k, v in params.items()}
        f_both, f_last = run(args, variant, hp, args.final_seeds, seed0=3)
        final.append({"variant": variant, "params": params, "confirmed_test_both": score,
                      "final_test_both": float(f_both[0]), "final_payoff_block30": float(f_last[0]),
                      "final_seeds": args.final_seeds})
        print(f"final {variant} {params}: confirmed {score:.3f}, final {f_both[0]:.3f} "
              f"({time.time() - t0:.0f} s)", flush=True)
    return sorted(final, key=lambda e: -e["final_test_both"])


def main(argv=None):
    import json

    import numpy as np
    args = parse_args(argv)
    rng = np.random.default_rng(0)
    out = Path(args.out) / f"{args.name}.json"
    results = json.loads(out.read_text())["variants"] if args.final_only else []
    t0 = time.time()
    for variant in ([] if args.final_only else variants(args.selection)[:args.variants]):
        entry = search_variant(args, rng, variant)
        results.append(entry)
        best = max(entry["confirmed"], key=lambda c: c["test_both"])
        print(f"{variant}: search best {entry['search_best']:.3f} mean "
              f"{entry['search_mean']:.3f}; confirmed best {best['test_both']:.3f} "
              f"{best['params']} ({time.time() - t0:.0f} s)", flush=True)
        fqjax.write_json(out, {"variants": results})
    fqjax.write_json(out, {"variants": results, "final": final_stage(args, results, t0)})


if __name__ == "__main__":
    main()
