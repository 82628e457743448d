"""Does the faithful `paper` mode learn anywhere? A random search (issue 3).

(``--selection egreedy`` or ``xcs`` runs the same search for the other modes, with
epsilon sampled too, as a yardstick of what the task allows.)

Samples learner hyperparameters log-uniformly (nu, dq0, chi, alpha, p_mut) and
uniformly (gamma, lambda, f_init / eta), for each structural variant (credit,
accuracy kind, fitness update, camera on/off), SEEDS learners per sample, all
in one batched `fqjax.train` call per variant; then re-runs the best samples
of each variant with more seeds. Writes JSON to OUT. Usage:

    python sweeps/mode_search.py --selection paper --samples 128 --seeds 8 --out runs/search

``--factorial`` replaces the four variants by every combination of accuracy x
fitness update x credit x target x Delta-q estimate (48), camera on only
unless ``--camera both``.

``fqjax tune`` (docs/tune.md) is the general form of this search (any sampler, pruning,
resume, several hosts); this script stays because the documented results and the JSON
other scripts read come from its random streams.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import fqjax

VARIANTS = [
    {"credit": "all", "accuracy": "exp", "fitness_update": "plain"},
    {"credit": "action_set", "accuracy": "exp", "fitness_update": "plain"},
    {"credit": "all", "accuracy": "power", "fitness_update": "weighted"},
    {"credit": "action_set", "accuracy": "signed", "fitness_update": "weighted"},
]


def factorial():
    import itertools
    modes = {"accuracy": ("exp", "power", "signed"), "fitness_update": ("plain", "weighted"),
             "credit": ("all", "action_set"), "target": ("sarsa", "q"),
             "dq_estimate": ("latest", "average")}
    return [dict(zip(modes, combo)) for combo in itertools.product(*modes.values())]


def sample(rng, n, epsilon=False):
    import numpy as np
    lu = lambda lo, hi: np.exp(rng.uniform(np.log(lo), np.log(hi), n)).astype(np.float32)  # noqa
    return {"nu": lu(1, 1e4), "dq0": lu(1e-6, 1e-2), "chi": lu(0.01, 1.0),
            "alpha": lu(0.01, 1.0), "p_mut": lu(0.005, 0.3),
            "gamma": rng.uniform(0.5, 0.99, n).astype(np.float32),
            "lambda_": rng.uniform(0.0, 0.95, n).astype(np.float32),
            "f_init": rng.uniform(0.0, 1.0, n).astype(np.float32),
            **({"epsilon": lu(0.005, 0.5)} if epsilon else {})}


def run(variant, camera, hp, seeds, seed0=0, selection="paper", protocol=None):
    import numpy as np

    config = fqjax.Config(selection=selection, **variant, **(protocol or {}))
    n = len(next(iter(hp.values())))
    rep = {k: np.repeat(v, seeds) for k, v in hp.items()}
    p = fqjax.default_params(config)
    p = p.replace(**rep, env=p.env.replace(camera=camera))
    r = fqjax.train(seed0, config, p, n * seeds)
    _, suc = fqjax.evaluate(r)
    both = suc.all(axis=1).reshape(n, seeds).mean(axis=1)
    last = r.block_mean("payoff")[:, -1].reshape(n, seeds).mean(axis=1)
    first = r.block_mean("payoff")[:, 0].reshape(n, seeds).mean(axis=1)
    return both, first, last


#: --tiny: the smallest run of the same code (tests/test_sweeps.py).
TINY = dict(samples=2, seeds=2, top=1, confirm_seeds=2, variants=1, camera="on", blocks=1,
            trials_per_block=2)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=128)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--top", type=int, default=4)
    ap.add_argument("--confirm-seeds", type=int, default=128)
    ap.add_argument("--out", default="runs/search")
    ap.add_argument("--selection", default="paper", choices=["paper", "xcs", "egreedy"])
    ap.add_argument("--variants", type=int, default=len(VARIANTS),
                    help="use only the first K structural variants")
    ap.add_argument("--factorial", action="store_true",
                    help="every accuracy x fitness_update x credit x target x dq_estimate")
    ap.add_argument("--ga-period", choices=["trial", "step"], default="trial",
                    help="Config.ga_period of every variant")
    ap.add_argument("--camera", choices=["both", "on", "off"], default=None,
                    help="camera model settings to run (default: both; on with --factorial)")
    ap.add_argument("--blocks", type=int, default=None, help="blocks (default: the paper's 30)")
    ap.add_argument("--trials-per-block", type=int, default=None, help="(default 10)")
    ap.add_argument("--tiny", action="store_true",
                    help="the test's run (tests/test_sweeps.py): the first variant, camera on, "
                         "2 samples x 2 learners, 1 block of 2 trials; writes only under --out")
    args = ap.parse_args(argv)
    if args.tiny:
        ap.set_defaults(**TINY)
        args = ap.parse_args(argv)
    return args


def search(args, rng, variant, camera, protocol):
    """One variant and camera setting: SAMPLES random settings on SEEDS learners each,
    the best TOP re-run on CONFIRM_SEEDS new learners (root key 1)."""
    import numpy as np
    hp = sample(rng, args.samples, epsilon=args.selection == "egreedy")
    both, first, last = run(variant, camera, hp, args.seeds, selection=args.selection,
                            protocol=protocol)
    top = np.argsort(-(last + both))[:args.top]
    conf = run(variant, camera, {k: v[top] for k, v in hp.items()}, args.confirm_seeds,
               seed0=1, selection=args.selection, protocol=protocol)
    return {"selection": args.selection, "variant": variant, "camera": camera,
            "search_best_test_both": float(both.max()),
            "search_mean_payoff_block1": float(first.mean()),
            "search_mean_payoff_block30": float(last.mean()),
            "search_max_payoff_gain": float((last - first).max()),
            "search_samples": {"test_both": both.round(4).tolist(),
                               "payoff_block1": first.round(4).tolist(),
                               "payoff_block30": last.round(4).tolist()},
            "confirmed": [{"params": {k: float(v[i]) for k, v in hp.items()},
                           "test_both": float(conf[0][j]),
                           "payoff_block1": float(conf[1][j]),
                           "payoff_block30": float(conf[2][j])}
                          for j, i in enumerate(top)]}


def main(argv=None):
    import numpy as np
    args = parse_args(argv)
    rng = np.random.default_rng(0)
    results = []
    tag = ("factorial_" if args.factorial else "") + ("step_" if args.ga_period == "step" else "")
    out = Path(args.out) / f"{args.selection}_{tag}search.json"
    variants = factorial() if args.factorial else VARIANTS[:args.variants]
    variants = [{**v, "ga_period": args.ga_period} for v in variants]
    camera_arg = args.camera or ("on" if args.factorial else "both")
    cameras = {"both": (True, False), "on": (True,), "off": (False,)}[camera_arg]
    protocol = {k: v for k, v in (("blocks", args.blocks),
                                  ("trials_per_block", args.trials_per_block)) if v is not None}
    for variant in variants:
        for camera in cameras:
            entry = search(args, rng, variant, camera, protocol)
            results.append(entry)
            best = max(entry["confirmed"], key=lambda c: c["test_both"])
            print(f"{variant} camera={camera}: search payoff b1 "
                  f"{entry['search_mean_payoff_block1']:.3f} -> b30 "
                  f"{entry['search_mean_payoff_block30']:.3f} (best gain "
                  f"{entry['search_max_payoff_gain']:+.3f}); confirmed best test-both "
                  f"{best['test_both']:.3f} (payoff {best['payoff_block1']:.3f} -> "
                  f"{best['payoff_block30']:.3f})", flush=True)
            fqjax.write_json(out, results)  # after every variant: a stopped search keeps its part


if __name__ == "__main__":
    main()
