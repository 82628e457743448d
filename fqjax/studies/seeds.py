"""Seed studies: N learners of one configuration (or of two, compared) under the
paper protocol, as a resumable sweep, and their report.

The two configurations of a comparison run the same learner seeds (common random
numbers), so their difference is estimated on pairs.
"""
from __future__ import annotations

import dataclasses
import json

import numpy as np

from fqjax.config import Config
from fqjax.defaults import default_params
from fqjax.studies import stats
from fqjax.studies.sweeps import SweepError, parse
from fqjax.studies.tables import read_results

QUANTILES = (0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0)


def parse_assignments(items, what="--set"):
    """``["selection=egreedy", "nu=50", "env.camera=false"]`` -> a dict of typed values."""
    out = {}
    for item in items or []:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise SweepError(f"{what} takes KEY=VALUE, got {item!r}")
        low = text.strip().lower()
        if low in ("true", "false"):
            value = low == "true"
        else:
            try:
                value = int(text) if text.strip().lstrip("+-").isdigit() else float(text)
            except ValueError:
                value = text
        out[key] = value
    return out


def _toml(value):
    return json.dumps(value) if not isinstance(value, bool) else str(value).lower()


def _base_value(key, set_kw, env="chase_ball"):
    """The base configuration's value of ``key`` (``set_kw``'s, or the default)."""
    if key in set_kw:
        return set_kw[key]
    from fqjax.defaults import derived_config      # the budget grid: no value read here
    from fqjax.env.registry import make_env         # follows the resolution pilot's
    env_obj = make_env(env)
    fields = {f.name for f in dataclasses.fields(Config)}
    try:
        config = derived_config(env_obj, **{k: v for k, v in set_kw.items() if k in fields})
    except (TypeError, ValueError) as err:
        raise SweepError(f"--set: {err}") from None
    if key in fields:
        return getattr(config, key)
    params = default_params(config, env_obj)
    target, name = (params.env, key[4:]) if key.startswith("env.") else (params, key)
    if not hasattr(target, name) or name == "env":
        raise SweepError(f"--vs: unknown key {key!r} (Config fields, Params fields, "
                         "or env.NAME)")
    value = np.asarray(getattr(target, name))
    return bool(value) if value.dtype == bool else value.item()


def study_toml(learners: int, seed: int = 0, chunk: int = 2048, set=None, vs=None,
               env_name: str = "chase_ball") -> str:
    """The sweep file of a seed study of ``env``: ``set`` (a dict) changes the base
    config, ``vs`` (a dict) names the second configuration by what differs."""
    set_kw, vs_kw = dict(set or {}), dict(vs or {})
    cfg_fields = {f.name for f in dataclasses.fields(Config)}
    lines = ["# a seed study (fqjax seeds)", "[sweep]", 'name = "seeds"',
             f"env = {_toml(env_name)}",
             f"seeds = {learners}", f"seed = {seed}", f"chunk = {chunk}"]
    config = {k: v for k, v in set_kw.items() if k in cfg_fields}
    params = {k: v for k, v in set_kw.items() if k not in cfg_fields and not k.startswith("env.")}
    env = {k[4:]: v for k, v in set_kw.items() if k.startswith("env.")}
    for table, kw in (("config", config), ("params", params), ("params.env", env)):
        if kw:
            lines += [f"[{table}]", *(f"{k} = {_toml(v)}" for k, v in kw.items())]
    if vs_kw:
        lines += ["[[grid]]", *(f'"{k}" = [{_toml(_base_value(k, set_kw, env_name))}]'
                                for k in vs_kw)]
        lines += ["[[grid]]", *(f'"{k}" = [{_toml(v)}]' for k, v in vs_kw.items())]
    return "\n".join(lines) + "\n"


def study(learners: int, seed: int = 0, chunk: int = 2048, set=None, vs=None,
          env: str = "chase_ball"):
    """Parses (and so checks) a seed study of ``env`` (a name for ``fqjax.make_env``);
    returns the :class:`fqjax.studies.sweeps.Sweep`. ``vs`` must change something:
    a comparison of the base with itself is refused."""
    if not isinstance(learners, int) or isinstance(learners, bool) or learners < 2:
        raise SweepError(f"learners must be an int >= 2, got {learners!r}")
    if not isinstance(env, str):
        raise SweepError(f"env must be a name (fqjax.make_env), got {env!r}")
    spec = parse(study_toml(learners, seed, chunk, set, vs, env), "seeds")
    if vs and len(spec.configs) < 2:
        base = {k: _base_value(k, dict(set or {}), env) for k in vs}
        raise SweepError(f"--vs {dict(vs)} changes nothing: the base configuration already "
                         f"has {base}")
    return spec


def report(out) -> dict:
    """Distribution and success of each configuration of a finished seed study
    (or any sweep folder), and, for exactly two, their comparison (B - A)."""
    t = read_results(out, "learners")
    cids = sorted(set(t["config_id"].tolist()))
    axes = [k for k in t if k not in ("config_id", "seed", "final_payoff", "final_success",
                                      "test_all")]
    rep = {"configs": []}
    by = {}
    for cid in cids:
        sel = t["config_id"] == cid
        order = np.argsort(t["seed"][sel], kind="stable")
        x = t["final_payoff"][sel][order].astype(np.float64)
        both = t["test_all"][sel][order].astype(np.int64)
        by[cid] = (t["seed"][sel][order], x, both)
        mean, lo, hi = stats.bootstrap_mean_ci(x)
        rate, rlo, rhi = stats.wilson_ci(int(both.sum()), both.size)
        counts, edges = np.histogram(x, bins=10, range=(0.0, 1.0))
        rep["configs"].append({
            "config_id": int(cid), "learners": int(x.size),
            "values": {a: _plain(t[a][sel][0]) for a in axes},
            "final_payoff": {"mean": float(mean), "ci95": [float(lo), float(hi)],
                             "quantiles": dict(zip(map(str, QUANTILES),
                                                   np.quantile(x, QUANTILES).tolist()))},
            "histogram": {"edges": edges.tolist(), "counts": counts.tolist()},
            "p_success_all": {"rate": rate, "ci95": [rlo, rhi]}})
    if len(cids) == 2:
        (sa, xa, ba), (sb, xb, bb) = by[cids[0]], by[cids[1]]
        paired = sa.shape == sb.shape and bool((sa == sb).all())
        if paired:
            d_pay = stats.paired_difference_ci(xa, xb)
            d_suc = stats.paired_difference_ci(ba, bb)
        else:       # no common seeds: independent-sample intervals
            d_pay = _independent_difference(xa, xb)
            d_suc = _independent_difference(ba, bb)
        rep["comparison"] = {
            "a": int(cids[0]), "b": int(cids[1]), "paired": paired,
            "final_payoff_difference": {"mean": d_pay[0], "ci95": list(d_pay[1:])},
            "p_success_all_difference": {"mean": d_suc[0], "ci95": list(d_suc[1:])},
            "probability_of_improvement": dict(zip(
                ("p", "ci95_low", "ci95_high"), stats.probability_of_improvement(xa, xb)))}
    return rep


def _independent_difference(a, b):
    ma, la, ha = stats.bootstrap_mean_ci(a)
    mb, lb, hb = stats.bootstrap_mean_ci(b)
    half = np.hypot((ha - la) / 2, (hb - lb) / 2)
    return float(mb - ma), float(mb - ma - half), float(mb - ma + half)


def _plain(v):
    v = np.asarray(v).item()
    return "" if isinstance(v, float) and np.isnan(v) else v


def format_report(rep: dict) -> str:
    lines = []
    for c in rep["configs"]:
        label = ", ".join(f"{k}={v}" for k, v in c["values"].items()) or "base"
        fp, ps = c["final_payoff"], c["p_success_all"]
        q = fp["quantiles"]
        lines += [f"config {c['config_id']} ({label}): {c['learners']} learners",
                  f"  final-block payoff  mean {fp['mean']:.4f} [{fp['ci95'][0]:.4f}, "
                  f"{fp['ci95'][1]:.4f}]",
                  "  quantiles           " + "  ".join(
                      f"{float(k) * 100:g}%: {v:.3f}" for k, v in q.items()),
                  f"  success from all test starts (chase-ball: both poses): {ps['rate']:.4f} "
                  f"[{ps['ci95'][0]:.4f}, {ps['ci95'][1]:.4f}]",
                  "  histogram of final payoff (0-1, 10 bins):"]
        top = max(c["histogram"]["counts"]) or 1
        for lo, n in zip(c["histogram"]["edges"], c["histogram"]["counts"]):
            lines.append(f"    {lo:.1f}-{lo + 0.1:.1f} {'#' * round(40 * n / top):<40} {n}")
    cmp = rep.get("comparison")
    if cmp:
        d, s, p = (cmp["final_payoff_difference"], cmp["p_success_all_difference"],
                   cmp["probability_of_improvement"])
        lines += [f"config {cmp['b']} - config {cmp['a']} "
                  f"({'paired: same seeds' if cmp['paired'] else 'independent'}):",
                  f"  final payoff difference      {d['mean']:+.4f} [{d['ci95'][0]:+.4f}, "
                  f"{d['ci95'][1]:+.4f}]",
                  f"  P(success all) difference    {s['mean']:+.4f} [{s['ci95'][0]:+.4f}, "
                  f"{s['ci95'][1]:+.4f}]",
                  f"  probability of improvement   {p['p']:.4f} [{p['ci95_low']:.4f}, "
                  f"{p['ci95_high']:.4f}]  (P(a learner of {cmp['b']} ends above one of "
                  f"{cmp['a']}))"]
    return "\n".join(lines) + "\n"
