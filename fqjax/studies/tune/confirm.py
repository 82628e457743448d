"""A finished search's outputs (:func:`write_outputs`): ``trials.csv``; the best
``top`` configurations re-tested on ``confirm`` fresh seeds (a sweep in
``DIR/confirm``); the confirmed best as ``best.toml`` and ``best_set.txt``; the plots;
``summary.json`` and its printed form (:func:`format_summary`)."""
from __future__ import annotations

from pathlib import Path

from fqjax import files
from fqjax.studies import claims, sweeps, tables
from fqjax.studies.tune.plots import write_plots
from fqjax.studies.tune.spec import OBJECTIVES, RESULT, Tune, objective_value, point_of, sweep_text


def _cell(v):
    """A value as ``trials.csv``, ``--set`` and the summary write it."""
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v) if isinstance(v, float) else str(v)


def trials_table(spec: Tune, done):
    """(header, rows) of ``trials.csv``: one row per told configuration ``k`` (its
    batch, state, value, pruning, objective terms and searched values)."""
    keys = list(spec.search)
    header = ["k", "batch", "state", "value", "pruned_at", "blocks_run", *OBJECTIVES, *keys]
    rows = []
    for k in sorted(done):
        t = done[k]
        res = t.user_attrs.get(RESULT, {})
        point = point_of(spec, t.params)
        told = t.state.name == "COMPLETE" and t.value is not None
        rows.append([k, k // spec.batch + 1, t.state.name.lower(),
                     float(t.value) if told else "", res.get("pruned_at", ""),
                     res.get("blocks_run", ""), *(res.get(o, "") for o in OBJECTIVES),
                     *(_cell(point[key]) for key in keys)])
    return header, rows


def set_args(spec: Tune, point: dict) -> str:
    """The ``fqjax seeds`` command that re-runs ``point`` as the confirm stage did."""
    kv = {**spec.config, **{k: v for k, v in spec.params.items() if k != "env"},
          **{f"env.{k}": v for k, v in (spec.params.get("env") or {}).items()}, **point}
    if any(isinstance(v, list) for v in kv.values()):
        return "# (a list value, e.g. centers, has no --set form: use best.toml)"
    args = " ".join(f"--set {k}={_cell(v)}" for k, v in kv.items())
    return (f"fqjax seeds --env {spec.env_name} --learners {spec.confirm} --seed "
            f"{spec.confirm_seed} --chunk {spec.chunk} {args}")


def _ranked(spec: Tune, done):
    """(the complete trials best first, the top: [(k, point, search value)] of at
    most ``spec.top`` distinct configurations)."""
    from optuna.trial import TrialState
    complete = sorted((t for t in done.values() if t.state == TrialState.COMPLETE),
                      key=lambda t: (-t.value, t.user_attrs[claims.K]))
    top = []
    for t in complete:
        p = point_of(spec, t.params)
        if all(p != q for _, q, _ in top):
            top.append((t.user_attrs[claims.K], p, float(t.value)))
        if len(top) == spec.top:
            break
    return complete, top


def _summary(spec: Tune, where, done, complete, top) -> dict:
    """``summary.json`` before the confirm stage: the search's counts and budget."""
    return {
        "name": spec.name, "env": spec.env_name, "storage": where, "objective": spec.objective,
        "sampler": spec.sampler, "pruner": spec.pruner, "trials": spec.trials,
        "complete": len(complete), "pruned": len(done) - len(complete),
        "seeds": spec.seeds, "learners": {"search": spec.trials * spec.seeds,
                                          "confirm": len(top) * spec.confirm},
        "learner_blocks": {"run": int(sum(t.user_attrs.get(RESULT, {}).get("blocks_run", 0)
                                          for t in done.values()) * spec.seeds),
                           "without_pruning": spec.trials * spec.seeds * spec.blocks},
        "confirm": [], "best": None, "plots": {}}


def _confirm(spec: Tune, out: Path, top, log) -> list:
    """Re-tests the ``top`` configurations on ``spec.confirm`` fresh seeds (a sweep
    in ``out/confirm``); returns each one's entry of ``summary.json``'s ``confirm``."""
    text = sweep_text(spec, f"{spec.name}-confirm", spec.confirm, spec.confirm_seed,
                      [p for _, p, _ in top])
    cspec = sweeps.parse(text, str(out / "confirm" / "sweep.toml"))
    log(f"confirm: the best {len(top)} on {spec.confirm} fresh seeds (root key "
        f"{spec.confirm_seed}) -> {out / 'confirm'}/")
    sweeps.run(cspec, out / "confirm", process=(0, 1))
    learners = tables.read_results(out / "confirm", "learners")
    table = {int(r["config_id"]): r for r in tables.read_rows(out / "confirm" / "summary.csv")}
    confirmed = []
    for cid, (k, p, v) in enumerate(top):
        sel = learners["config_id"] == cid
        terms = {"test_all": float(learners["test_all"][sel].mean()),
                 "final_payoff": float(learners["final_payoff"][sel].mean()),
                 "final_success": float(learners["final_success"][sel].mean())}
        row = table[cid]
        confirmed.append({
            "k": k, "rank": cid + 1, "point": p, "search_value": v,
            "confirm_value": objective_value(spec, terms), **terms,
            "test_all_ci95": [float(row["p_lo"]), float(row["p_hi"])],
            "final_payoff_ci95": [float(row["final_payoff_lo"]),
                                  float(row["final_payoff_hi"])]})
    return confirmed


def _write_best(spec: Tune, out: Path, confirmed) -> dict:
    """Writes the confirmed best as ``best.toml`` (a sweep file) and ``best_set.txt``
    (its ``fqjax seeds`` command); returns ``summary.json``'s ``best``."""
    best = max(confirmed, key=lambda c: (c["confirm_value"], -c["rank"]))
    files.write_text(out / "best.toml", sweep_text(spec, f"{spec.name}-best", spec.confirm,
                                                spec.confirm_seed, merge=best["point"]))
    files.write_text(out / "best_set.txt", set_args(spec, best["point"]) + "\n")
    return {**best, "set": set_args(spec, best["point"]), "files": ["best.toml", "best_set.txt"]}


def write_outputs(spec: Tune, out: Path, study, done, where, log):
    """Writes a finished search's outputs into ``out`` (``trials.csv``, the confirm
    stage, ``best.toml``, ``best_set.txt``, the plots, ``summary.json``), logs the
    summary and returns it. ``done``: {k: told trial}; ``where``: the storage, redacted."""
    header, rows = trials_table(spec, done)
    files.write_csv(out / "trials.csv", header, rows)
    complete, top = _ranked(spec, done)
    summary = _summary(spec, where, done, complete, top)
    if top:
        summary["confirm"] = _confirm(spec, out, top, log)
        summary["best"] = _write_best(spec, out, summary["confirm"])
    summary["plots"] = write_plots(out, study)
    files.write_json(out / "summary.json", summary)
    log(format_summary(summary))
    return summary


def format_summary(s: dict) -> str:
    """The printed form of ``summary.json``: the search's counts, each confirmed
    configuration's search and confirmed values, and the best one's command."""
    lines = [f"search: {s['complete']} complete, {s['pruned']} pruned of {s['trials']} "
             f"configurations x {s['seeds']} seeds; learner-blocks run "
             f"{s['learner_blocks']['run']:,} of {s['learner_blocks']['without_pruning']:,}"]
    if s["confirm"]:
        lines.append(f"confirm ({s['learners']['confirm'] // max(1, len(s['confirm'])):,} fresh "
                     "seeds each): rank, configuration, search value -> confirmed value, "
                     "P(success from all test starts) [95% CI]")
        for c in s["confirm"]:
            label = ", ".join(f"{k}={_cell(v)}" for k, v in c["point"].items())
            lines.append(f"  {c['rank']}. k={c['k']} ({label}): {c['search_value']:.4f} -> "
                         f"{c['confirm_value']:.4f}, {c['test_all']:.3f} "
                         f"[{c['test_all_ci95'][0]:.3f}, {c['test_all_ci95'][1]:.3f}]")
        lines.append(f"best: k={s['best']['k']}: {s['best']['set']}")
    return "\n".join(lines)
