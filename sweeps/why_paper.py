"""Why the faithful `paper` mode does not learn chase-ball (issue 3): a figure.

Trains N learners each (paper protocol, camera on) with the faithful `paper`
mode at the default nu = 1, with a sharp nu = 3000, with the best setting of the
GA-every-step search, and with `egreedy` as the yardstick, and reads the
learners' final state (30 blocks):

(a) how much the roulette wheel (plus mutation) favours any action at all:
    per active rule, the probability of its most likely action (1/6 = uniform);
(b) whether it favours the *good* action: per active rule, the probability of
    the action with the highest learned q_m^k (what a strength-based learner
    would pick);
(c) per active rule, the rank correlation of fitness and q over its actions
    (mean fitness and mean q per command go to the JSON);
(d) with ``--search``, the outcome of every sampled configuration of the
    paper-mode searches (``sweeps/mode_search.py`` JSON files): the fraction of
    learners behind the ball from both poses, against the 80% bar.

It also tests three FCSs of every learner greedily from both poses: its best
trial's (the protocol's), each rule's most accurate action, and each rule's
highest-valued action (the q that SARSA learned alongside the GA).

Writes ``why_paper.json`` and ``why_paper.png`` to OUT. Usage:

    python sweeps/why_paper.py --learners 1000 --out docs --search \\
        docs/paper_search.json docs/paper_factorial_search.json \\
        docs/search_wide/paper_search.json docs/search_step/paper_search.json
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import fqjax

#: The best confirmed sample of the GA-every-step search (docs/search_step/): its
#: training payoff rises (0.03 -> 0.48) although its FCSs fail the test.
STEP = ({"credit": "action_set", "accuracy": "signed", "fitness_update": "weighted",
         "ga_period": "step"},
        {"alpha": 0.20316, "chi": 0.99529, "dq0": 5e-05, "f_init": 0.91026, "gamma": 0.77908,
         "lambda_": 0.43518, "nu": 2658.14429, "p_mut": 0.02923})
RUNS = (("paper, ν = 1 (default)", "paper", {}, {}),
        ("paper, ν = 3000", "paper", {}, {"nu": 3000.0}),
        ("paper, signed, GA every step", "paper", *STEP),
        ("egreedy (yardstick)", "egreedy", {}, {}))


def wheel(fitness, p_mut):
    """Selection probabilities [N, rules, K] of the `paper` GA: roulette over the
    fitness (its weights guarded as the GA's roulette guards them:
    ``fqjax.wheel_weights``), then mutation to a uniform action with probability p_m."""
    import numpy as np
    w = np.asarray(fqjax.wheel_weights(np.moveaxis(fitness, -1, 1)), np.float64)
    w = np.moveaxis(w / w.sum(1, keepdims=True), 1, -1)
    return (1 - p_mut) * w + p_mut / w.shape[-1]


def egreedy_probs(q, eps):
    import numpy as np
    k = q.shape[-1]
    top = np.argmax(q, axis=-1)
    return (1 - eps) * (np.arange(k) == top[..., None]) + eps / k


def rank_corr(a, b):
    """Spearman's rank correlation of each row of ``a`` with the same row of ``b``
    (average ranks for ties; NaN where a row is constant)."""
    import numpy as np
    from scipy.stats import rankdata
    ra, rb = rankdata(a, axis=1), rankdata(b, axis=1)
    ra, rb = ra - ra.mean(1, keepdims=True), rb - rb.mean(1, keepdims=True)
    den = np.sqrt((ra ** 2).sum(1) * (rb ** 2).sum(1))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, (ra * rb).sum(1) / den, np.nan)


def analyse(result, selection, params):
    import numpy as np

    s = result.state
    q, f = np.asarray(s.q, np.float64), np.asarray(s.fitness, np.float64)
    active = np.asarray(s.fired) > 0                              # [N, rules]
    if selection == "egreedy":
        p = egreedy_probs(q, float(params.epsilon))
    else:
        p = wheel(f, float(params.p_mut))
    best_q = np.argmax(q, axis=-1)
    p_top = p.max(-1)[active]
    p_best_q = np.take_along_axis(p, best_q[..., None], -1)[..., 0][active]
    rho = (rank_corr(f[active], q[active]) if selection != "egreedy"
           else np.full(p_top.shape, np.nan))
    # The greedy test of three FCSs per learner: the best trial's (the protocol's),
    # each rule's most accurate action, and each rule's highest-valued action.
    tests = {}
    for name, fcs in (("best_fcs", None),
                      ("argmax_fitness", np.argmax(s.fitness, -1).astype(np.int32)),
                      ("argmax_q", np.argmax(s.q, -1).astype(np.int32))):
        _, suc = fqjax.evaluate(result, fcs)
        tests[name] = float(suc.all(axis=1).mean())
    return {"test_both": tests, "p_top": p_top, "p_best_q": p_best_q, "rho": rho,
            "fitness_by_command": (f / float(params.eta)).mean(axis=(0, 1)),
            "q_by_command": q.mean(axis=(0, 1)),
            "stop_share_best_fcs": float(np.mean(result.best_fcs == 5)),
            "payoff_block1": float(result.block_mean("payoff")[:, 0].mean()),
            "payoff_block30": float(result.block_mean("payoff")[:, -1].mean())}


def search_samples(paths):
    import numpy as np
    vals, best = [], []
    for path in paths:
        for entry in json.loads(Path(path).read_text()):
            if "search_samples" in entry:
                vals.extend(entry["search_samples"]["test_both"])
            best.extend(c["test_both"] for c in entry["confirmed"])
    return np.asarray(vals), np.asarray(best)


#: --tiny: the smallest run of the same code (tests/test_sweeps.py): the default paper
#: mode and the egreedy yardstick, panel (d) from the shipped paper-mode search.
TINY = dict(learners=4, runs=[0, len(RUNS) - 1], blocks=1, trials_per_block=2,
            search=[str(Path(__file__).resolve().parents[1] / "docs" / "paper_search.json")])


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--learners", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/why_paper")
    ap.add_argument("--search", nargs="*", default=[],
                    help="mode_search JSON files of the paper mode, for panel (d)")
    ap.add_argument("--runs", type=int, nargs="+", default=list(range(len(RUNS))),
                    help="the runs to train, by index (default: all 4)")
    ap.add_argument("--blocks", type=int, default=None, help="blocks (default: the paper's 30)")
    ap.add_argument("--trials-per-block", type=int, default=None, help="(default 10)")
    ap.add_argument("--tiny", action="store_true",
                    help="the test's run (tests/test_sweeps.py): the first and the last run, 4 "
                         "learners, 1 block of 2 trials, panel (d) from docs/paper_search.json; "
                         "writes only under --out")
    args = ap.parse_args(argv)
    if args.tiny:
        ap.set_defaults(**TINY)
        args = ap.parse_args(argv)
    return args


def summary_row(label, selection, structure, change, a, learners):
    """One run's line of the JSON: the selection's sharpness, its agreement with q,
    fitness and q per command, the tests."""
    import numpy as np

    from fqjax_envs.chase_ball import COMMANDS
    return {"run": label, "selection": selection, **structure, **change,
            "learners": learners,
            "active_rules": int(a["p_top"].size),
            "p_top_median": float(np.median(a["p_top"])),
            "p_top_quantiles_5_95": np.quantile(a["p_top"], [0.05, 0.95]).round(4).tolist(),
            "p_best_q_mean": float(a["p_best_q"].mean()),
            "rank_corr_fitness_q_mean": (None if selection == "egreedy"
                                         else float(np.nanmean(a["rho"]))),
            "fitness_by_command": dict(zip(COMMANDS, a["fitness_by_command"].round(4).tolist())),
            "q_by_command": dict(zip(COMMANDS, a["q_by_command"].round(4).tolist())),
            **{k: a[k] for k in ("stop_share_best_fcs", "payoff_block1", "payoff_block30",
                                 "test_both")}}


def train_runs(args):
    """Trains and reads every chosen run: (JSON rows, {label: analysis})."""
    protocol = {k: v for k, v in (("blocks", args.blocks),
                                  ("trials_per_block", args.trials_per_block)) if v is not None}
    summary, data = [], {}
    for i in args.runs:
        label, selection, structure, change = RUNS[i]
        config = fqjax.Config(selection=selection, **structure, **protocol)
        p = fqjax.default_params(config).replace(**change)
        r = fqjax.train(args.seed, config, p, args.learners)
        data[label] = analyse(r, selection, p)
        summary.append(summary_row(label, selection, structure, change, data[label],
                                   args.learners))
        print(json.dumps(summary[-1]), flush=True)
    return summary, data


def selection_panels(ax, data):
    """Panels (a) and (b): the selection's sharpness and its agreement with q."""
    import numpy as np
    bins = np.linspace(0, 1, 41)
    for label, a in data.items():
        ax[0].hist(a["p_top"], bins=bins, histtype="step", density=True, label=label, lw=1.5)
        ax[1].hist(a["p_best_q"], bins=bins, histtype="step", density=True, label=label, lw=1.5)
    for i in (0, 1):
        ax[i].axvline(1 / 6, color="k", ls=":", lw=1)
        ax[i].set_ylabel("density over active rules × learners")
        ax[i].set_yscale("log")
    ax[0].set_xlabel("probability of the rule's most likely action")
    ax[0].set_title("(a) how sharp is the selection? (1/6 = uniform)")
    ax[1].set_xlabel("probability of the action with the highest q")
    ax[1].set_title("(b) does it pick the best-valued action?")
    ax[0].legend(fontsize=8)


def correlation_panel(ax, data):
    """Panel (c): the rank correlation of fitness and q (the accuracy-based runs)."""
    import numpy as np
    rbins = np.linspace(-1, 1, 41)
    for label, a in data.items():
        if np.isfinite(a["rho"]).any():
            ax.hist(a["rho"][np.isfinite(a["rho"])], bins=rbins, histtype="step", density=True,
                    label=label, lw=1.5)
    ax.axvline(0, color="k", ls=":", lw=1)
    ax.set_xlabel("rank correlation of f_m^k and q_m^k over the 6 actions")
    ax.set_ylabel("density over active rules × learners")
    ax.set_title("(c) is the accurate action the valuable one?")
    ax.legend(fontsize=8)


def search_panel(ax, samples, confirmed):
    """Panel (d): every sampled paper-mode configuration against the 80% bar."""
    import numpy as np
    step = 1 / 64
    sb = np.arange(0, 1 + 2 * step, step) - step / 2
    ax.hist(samples, bins=sb, color="C0",
            label=f"{samples.size} sampled configs (4 or 8 seeds each)")
    ax.plot(confirmed, np.full(confirmed.shape, 0.7), "g|", ms=12,
            label=f"{confirmed.size} re-run on 128 seeds (best {confirmed.max():.0%})")
    ax.axvline(0.8, color="r", ls="--", lw=1, label="the 80% bar")
    ax.set_xlim(-0.02, 1.0)
    ax.set_yscale("log")
    ax.set_ylim(0.5, None)
    ax.set_xlabel("learners behind the ball from both poses")
    ax.set_ylabel("configurations")
    ax.set_title("(d) every sampled paper-mode configuration")
    ax.legend(fontsize=8)


def figure(path, data, samples, confirmed):
    """The figure: panels (a)-(c), and (d) when search files were given."""
    plt = fqjax.pyplot()
    fig, ax = plt.subplots(1, 4 if samples.size else 3, figsize=(19 if samples.size else 15, 4.2))
    selection_panels(ax, data)
    correlation_panel(ax[2], data)
    if samples.size:
        search_panel(ax[3], samples, confirmed)
    fig.tight_layout()
    fqjax.save_figure(fig, path)
    plt.close(fig)


def main(argv=None):
    args = parse_args(argv)
    summary, data = train_runs(args)
    out = Path(args.out)
    report = {"runs": summary}
    samples, confirmed = search_samples(args.search)
    if samples.size:
        report["search"] = {"files": args.search, "samples": int(samples.size),
                            "samples_at_least_0.8": int((samples >= 0.8).sum()),
                            "best_sample": float(samples.max()),
                            "best_confirmed": float(confirmed.max())}
        print(json.dumps(report["search"]), flush=True)
    fqjax.write_json(out / "why_paper.json", report)
    figure(out / "why_paper.png", data, samples, confirmed)
    print(f"wrote {out / 'why_paper.json'} and {out / 'why_paper.png'}")


if __name__ == "__main__":
    main()
