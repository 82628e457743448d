"""``fqjax report DIR``: one self-contained ``report.html`` of a run or a study.

The page needs nothing from the network (inline SVG, JS and CSS; the data as one
JSON block) and summarises rather than embeds: curves per block, test rates, the
representative learner's FCS (its rules, policy map and greedy test runs, animated),
and for sweeps and seed studies the summary table and curves of every configuration,
each with its representative FCS one click away. So a 100,000-learner study gives a
page the size of a 1000-learner one.

The representative learner of a run is the one ``fqjax train`` chose (it succeeds
from every test start with the median test payoff). For a sweep, it is chosen per
configuration the same way from ``learners.csv``, and re-trained alone: a learner's
results depend only on its id and params, so the single run gives the sweep's own
FCS bit for bit.
"""
from __future__ import annotations

import html
import json
import math
import time
from pathlib import Path

import numpy as np

# The CSV reader the studies share (tests/test_report.py imports it by this name).
from fqjax.studies.tables import read_rows as _read_csv

#: Test runs shown (animated) per FCS.
MAX_RUNS = 3


def _num(x):
    try:
        v = float(x)
    except (TypeError, ValueError):
        return x
    return None if not math.isfinite(v) else v


def _fcs_view(result, i: int) -> dict:
    """Learner ``i``'s best FCS: its rules, policy grid and greedy test runs."""
    import jax

    from fqjax.env.registry import resolve, spec
    from fqjax.portable import deploy, rules
    from fqjax.results.fcs import fcs_dict
    from fqjax.results.rollout import rollout
    env = resolve(result.env)
    fcs = deploy.from_dict(fcs_dict(result, i))
    ctrl = deploy.Controller(fcs)
    p_i = jax.tree.map(lambda x: np.asarray(x)[i], result.params)
    runs = []
    for j in range(min(env.num_test_starts, MAX_RUNS)):
        r = jax.device_get(rollout(result, i, index=j))
        n = int(r.steps)
        obs = np.asarray(r.obs)[:n + 1]
        phi = ctrl.firing_strengths(obs)                       # [rules, steps + 1]
        top = np.argsort(-phi, axis=0)[:3].T
        run = {"steps": n, "success": bool(r.success), "payoff": float(r.payoff),
               "commands": [int(c) for c in np.asarray(r.commands)[:n]],
               "fired": [[[int(m), round(float(phi[m, t]), 3)] for m in top[t] if phi[m, t] > 0]
                         for t in range(n)],
               "obs": np.round(obs, 4).tolist()}
        if hasattr(r.states, "pose"):
            run["poses"] = np.round(np.asarray(r.states.pose)[:n + 1], 3).tolist()
        runs.append(run)
    view = {"learner": int(result.learner_ids[i]), "inputs": fcs.inputs, "commands": fcs.commands,
            "rules": rules.rule_table(fcs), "runs": runs, "policy": _policy_grid(fcs, ctrl),
            "env": spec(env)}
    if hasattr(env, "test_poses"):
        e = p_i.env
        view["pitch"] = {k: float(getattr(e, k)) for k in (
            "field_width", "field_height", "ball_x", "ball_y", "goal_x", "goal_y", "fov",
            "d_near")}
    return view


def _commands(fcs, ctrl, obs):
    """The command per observation; for a blended FCS over continuous actions, the
    command whose point is nearest to the blended action."""
    if fcs.inference == "blend" and fcs.actions is not None:
        u = ctrl.action(obs)
        return np.argmin(((u[:, None, :] - fcs.actions[None]) ** 2).sum(axis=2), axis=1)
    return ctrl.command(obs)


def _policy_grid(fcs, ctrl, nx=48, ny=36):
    """The command over the plane of the first two inputs (the rest at their middle
    centre; chase-ball: distance 0-200 cm x ball angle -90..90 deg; a blended
    continuous FCS: the command nearest to its action)."""
    c = [np.asarray(x, np.float64) for x in fcs.centers]

    from fqjax.plotting import input_span
    span = lambda k: input_span(fcs, k)  # noqa: E731
    if len(c) < 2:
        xs = np.linspace(*span(0), nx)
        return {"x": fcs.inputs[0], "y": "", "xr": list(span(0)), "yr": [0, 1],
                "cells": [_commands(fcs, ctrl, xs[:, None].astype(np.float32)).tolist()]}
    xs, ys = np.linspace(*span(0), nx), np.linspace(*span(1), ny)
    xx, yy = np.meshgrid(xs, ys)
    cols = [xx.ravel(), yy.ravel()] + [np.full(xx.size, x[len(x) // 2]) for x in c[2:]]
    cmd = _commands(fcs, ctrl, np.stack(cols, axis=1).astype(np.float32)).reshape(ny, nx)
    return {"x": fcs.inputs[0], "y": fcs.inputs[1], "xr": list(span(0)), "yr": list(span(1)),
            "cells": cmd.tolist()}


def _train_data(folder: Path) -> dict:
    from fqjax.results.result import load_result
    summary = json.loads((folder / "summary.json").read_text())
    result = load_result(folder / "result.npz")
    rep = summary.get("representative")
    if rep is None:
        with np.load(folder / "test.npz") as t:
            from fqjax.results.representative import representative as _representative
            rep = _representative(t["test_payoff"], t["test_success"])
    blocks = _read_csv(folder / "blocks.csv")
    trials = _read_csv(folder / "trials.csv")
    return {"kind": "train", "title": f"fqjax train: {summary['env']['name']}, "
            f"{summary['config']['selection']}, {summary['learners']:,} learners",
            "meta": {"command": summary.get("command", ""), "versions": summary.get("versions", {}),
                     "seed": summary["seed"], "learners": summary["learners"],
                     "env": summary["env"], "selection": summary["config"]["selection"],
                     "wall_s": summary.get("wall_s")},
            "curves": [{"label": summary["config"]["selection"],
                        "blocks": [{k: _num(v) for k, v in b.items()} for b in blocks],
                        "trials": [{k: _num(v) for k, v in t.items()} for t in trials]}],
            "tests": {"all": summary["test_success_all"],
                      "per_start": summary.get("test_success_per_start", [])},
            "fcs": [{"label": f"learner {int(result.learner_ids[rep])} (representative)",
                     **_fcs_view(result, rep)}]}


def _sweep_data(folder: Path, retrain: bool = True) -> dict:
    from fqjax.studies import sweeps
    spec = sweeps.recorded(folder, (folder / "sweep.toml").read_text(),   # trains no pilot
                           str(folder / "sweep.toml"))
    manifest = json.loads((folder / "manifest.json").read_text())
    summary = _read_csv(folder / "summary.csv")
    curves = _read_csv(folder / "curves.csv")
    axes = sweeps.axes(spec)
    configs = {cid: (point, config, params) for cid, point, config, params in spec.configs}
    label = lambda cid: ", ".join(f"{k}={configs[cid][0][k]}" for k in axes  # noqa: E731
                                  if k in configs[cid][0]) or "base"
    by_cfg = {}
    for row in curves:
        by_cfg.setdefault(int(row["config_id"]), []).append({k: _num(v) for k, v in row.items()})
    fcs = []
    if retrain:
        from fqjax.population.train import train
        learners = _read_csv(folder / "learners.csv")
        for cid, (point, config, params) in configs.items():
            rows = [r for r in learners if int(r["config_id"]) == cid]
            ok = [r for r in rows if int(r["test_all"]) == 1] or rows
            ok.sort(key=lambda r: float(r["final_payoff"]))
            seed = int(ok[len(ok) // 2]["seed"])
            r = train(spec.seed, config, params, 1, spec.env, learner_ids=[seed])
            fcs.append({"label": f"{label(cid)}: learner {seed}", **_fcs_view(r, 0)})
    return {"kind": "sweep", "title": f"fqjax {'seeds' if spec.name == 'seeds' else 'sweep'}: "
            f"{spec.name}, {len(spec.configs)} configuration(s) x {spec.seeds:,} seeds",
            "meta": {"command": f"fqjax sweep {folder}/sweep.toml", "versions": {
                k: manifest.get(k) for k in ("fqjax", "jax", "jaxlib")},
                "seed": spec.seed, "learners": len(spec.configs) * spec.seeds,
                "env": manifest.get("env"), "sweep": (folder / "sweep.toml").read_text()},
            "summary": [{k: _num(v) for k, v in row.items()} | {"label": label(int(row["config_id"]))}
                        for row in summary],
            "curves": [{"label": label(cid), "blocks": rows} for cid, rows in by_cfg.items()],
            "fcs": fcs}


def _tune_data(folder: Path, retrain: bool = True) -> dict:
    """The data of ``fqjax report DIR`` for a finished search (``fqjax tune``): the
    confirm stage's page (curves, table, representative FCSs) with the search's table
    on top."""
    folder = Path(folder)
    data = _sweep_data(folder / "confirm", retrain)
    s = json.loads((folder / "summary.json").read_text())
    data["kind"] = "tune"
    data["title"] = (f"fqjax tune: {s['name']}, {s['trials']} configurations searched "
                     f"({s['sampler']}, pruner {s['pruner']}), the best "
                     f"{len(s['confirm'])} re-tested")
    data["meta"]["command"] = f"fqjax tune {folder}/tune.toml --out {folder}"
    data["meta"]["sweep"] = (folder / "tune.toml").read_text()
    rows = [{k: _num(v) for k, v in r.items()} for r in _read_csv(folder / "trials.csv")]
    data["search"] = {"rows": rows, "cols": list(rows[0]) if rows else [],
                      "best": (s.get("best") or {}).get("k")}
    return data


def write_report(folder, retrain: bool = True) -> Path:
    """Writes ``folder/report.html`` for a ``fqjax train`` folder or a sweep / seed-study
    folder; returns its path."""
    from fqjax import files
    folder = Path(folder)
    t0 = time.perf_counter()
    if (folder / "summary.json").exists() and (folder / "result.npz").exists():
        data = _train_data(folder)
    elif (folder / "tune.toml").exists() and (folder / "summary.json").exists():
        data = _tune_data(folder, retrain)
    elif (folder / "sweep.toml").exists() and (folder / "summary.csv").exists():
        data = _sweep_data(folder, retrain)
    else:
        raise ValueError(f"{folder} is neither a fqjax train folder (summary.json, result.npz), "
                         "a finished search (tune.toml, summary.json) nor a finished sweep "
                         "(sweep.toml, summary.csv)")
    data["written_s"] = round(time.perf_counter() - t0, 2)
    path = folder / "report.html"
    files.write_text(path, _page(data))
    return path


def _page(data: dict) -> str:
    blob = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    return (_HTML.replace("%TITLE%", html.escape(data["title"]))
            .replace("%CSS%", _CSS).replace("%JS%", _JS).replace("%DATA%", blob))


_HTML = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>%TITLE%</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>%CSS%</style>
<script>window.__errors=[];function __err(m){window.__errors.push(String(m));
document.documentElement.setAttribute('data-errors',String(window.__errors.length));}
window.onerror=function(m){__err(m);};var __ce=console.error;
console.error=function(){__err(Array.prototype.join.call(arguments,' '));__ce.apply(console,arguments);};
document.documentElement.setAttribute('data-errors','0');</script>
</head><body>
<header><h1 id="title"></h1><div id="meta"></div></header>
<main>
<section id="search-sec"><h2>Search <small>(every configuration; click a column to sort)</small></h2>
<div id="search"></div></section>
<section id="curves-sec"><h2>Learning curve</h2><div id="curves"></div></section>
<section id="summary-sec"><h2>Configurations</h2><div id="summary"></div></section>
<section id="fcs-sec"><h2>The representative best FCS</h2>
<div class="row"><label>FCS <select id="fcs-pick"></select></label>
<label>test run <select id="run-pick"></select></label></div>
<div class="row wrap"><div id="stage"></div>
<div id="side"><div class="row"><button id="play">play</button>
<input id="slider" type="range" min="0" max="0" value="0"><span id="stepno"></span></div>
<div id="now"></div><div id="policy"></div></div></div>
<h3>Rules <small>(click a column to sort)</small></h3><div id="rules"></div></section>
</main>
<script type="application/json" id="data">%DATA%</script>
<script>%JS%</script>
</body></html>
"""

_CSS = """
body{font:14px/1.4 system-ui,sans-serif;margin:0;color:#222;background:#fafafa}
header{background:#24394d;color:#fff;padding:12px 20px}h1{font-size:20px;margin:0 0 4px}
#meta{font:12px monospace;white-space:pre-wrap;opacity:.9}main{padding:8px 20px}
section{background:#fff;border:1px solid #ddd;border-radius:6px;margin:12px 0;padding:10px 14px}
h2{font-size:16px;margin:4px 0 8px}h3{font-size:14px}.row{display:flex;gap:12px;align-items:center;margin:6px 0}
.wrap{flex-wrap:wrap;align-items:flex-start}#side{min-width:320px;flex:1}
table{border-collapse:collapse;font-size:12px}td,th{border:1px solid #ddd;padding:2px 6px;text-align:right}
th{background:#eef;cursor:pointer}td.l,th.l{text-align:left}#now{font:12px monospace;white-space:pre-wrap;overflow-wrap:anywhere;min-height:7em}
.ok{color:#17803d}.bad{color:#b3261e}svg text{font:11px system-ui,sans-serif}button{padding:3px 12px}
"""

_JS = r"""
const D = JSON.parse(document.getElementById('data').textContent);
const COLORS = ['#1f77b4','#d62728','#2ca02c','#9467bd','#ff7f0e','#8c564b','#e377c2','#7f7f7f','#bcbd22','#17becf'];
const NS = 'http://www.w3.org/2000/svg';
function el(tag, attrs, parent, text) {
  const e = document.createElementNS(NS, tag);
  for (const k in attrs) e.setAttribute(k, attrs[k]);
  if (text !== undefined) e.textContent = text;
  if (parent) parent.appendChild(e);
  return e;
}
function fmt(v, d) {
  if (v === null || v === undefined) return '';
  if (typeof v !== 'number') return String(v);
  if (Number.isInteger(v) && d === undefined) return String(v);
  const s = v.toFixed(d === undefined ? 3 : d);
  return /^-0\.0*$/.test(s) ? s.slice(1) : s;   // no "-0.0000" for a tiny negative
}

document.getElementById('title').textContent = D.title;
const m = D.meta;
document.getElementById('meta').textContent =
  'command  ' + m.command + '\nversions ' + Object.entries(m.versions || {}).map(([k, v]) => k + ' ' + v).join(', ') +
  '\nseed     ' + m.seed + ' (root key), ' + m.learners + ' learners; env ' + JSON.stringify(m.env) +
  (D.tests ? '\ngreedy test: success from every test start ' + fmt(D.tests.all.rate) + ' [' + fmt(D.tests.all.ci95[0]) + ', ' + fmt(D.tests.all.ci95[1]) + ']' : '') +
  '\nreport written in ' + D.written_s + ' s';

// Learning curves: mean per block with the 95% band; per trial too for a single run.
function curves() {
  const W = 720, H = 300, L = 46, R = 10, T = 10, B = 36;
  const svg = el('svg', {width: W, height: H, viewBox: `0 0 ${W} ${H}`, id: 'curve-svg'}, document.getElementById('curves'));
  const nb = Math.max(...D.curves.map(c => c.blocks.length));
  const X = b => L + (W - L - R) * (b - 0.5) / nb, Y = v => T + (H - T - B) * (1 - v);
  for (let v = 0; v <= 1.0001; v += 0.25) {
    el('line', {x1: L, x2: W - R, y1: Y(v), y2: Y(v), stroke: '#eee'}, svg);
    el('text', {x: L - 6, y: Y(v) + 4, 'text-anchor': 'end'}, svg, v.toFixed(2));
  }
  el('text', {x: (L + W) / 2, y: H - 6, 'text-anchor': 'middle'}, svg, 'block');
  el('text', {x: 12, y: H / 2, transform: `rotate(-90 12 ${H / 2})`, 'text-anchor': 'middle'}, svg, 'normalised payoff');
  D.curves.forEach((c, k) => {
    const col = COLORS[k % COLORS.length];
    const bl = c.blocks;
    if (c.trials) {
      const nt = c.trials.length, per = nt / bl.length;
      const Xt = t => L + (W - L - R) * (t - 0.5) / nt;
      el('polyline', {points: c.trials.map((t, i) => `${Xt(i + 1)},${Y(t.payoff)}`).join(' '), class: 'curve-trials', fill: 'none', stroke: col, 'stroke-opacity': 0.35}, svg);
    }
    const band = bl.map((b, i) => `${X(i + 1)},${Y(b.payoff_hi)}`).concat(bl.slice().reverse().map((b, i) => `${X(bl.length - i)},${Y(b.payoff_lo)}`));
    el('polygon', {points: band.join(' '), class: 'curve-band', fill: col, 'fill-opacity': 0.18, stroke: 'none'}, svg);
    el('polyline', {points: bl.map((b, i) => `${X(i + 1)},${Y(b.payoff)}`).join(' '), class: 'curve-mean', fill: 'none', stroke: col, 'stroke-width': 2}, svg);
    el('text', {x: L + 8, y: T + 14 + 14 * k, fill: col}, svg, c.label);
  });
  const step = nb <= 10 ? 1 : nb <= 50 ? 5 : Math.ceil(nb / 10 / 5) * 5;
  for (let b = step; b <= nb; b += step) el('text', {x: X(b), y: H - B + 14, 'text-anchor': 'middle'}, svg, b);
}

function summaryTable() {
  const sec = document.getElementById('summary-sec');
  if (!D.summary) { sec.style.display = 'none'; return; }
  const cols = [['label', 'configuration', 'l'], ['learners', 'learners'], ['final_payoff', 'final payoff'],
                ['final_payoff_lo', 'lo'], ['final_payoff_hi', 'hi'], ['final_payoff_iqm', 'IQM'],
                ['p_success_all', 'P(success, all test starts)'], ['p_lo', 'lo'], ['p_hi', 'hi']];
  sortable(document.getElementById('summary'), D.summary, cols, 'summary-table');
}

const COUNTS = new Set(['rule', 'fired', 'learners', 'k', 'batch', 'pruned_at', 'blocks_run']);   // shown as integers, the rest to 4 places
function sortable(host, rows, cols, id) {
  const table = document.createElement('table'); table.id = id;
  const head = table.insertRow();
  let key = null, desc = false;
  cols.forEach(([k, name, cls]) => {
    const th = document.createElement('th'); th.textContent = name; if (cls) th.className = cls;
    th.onclick = () => { desc = key === k ? !desc : true; key = k; draw(); };
    head.appendChild(th);
  });
  const body = document.createElement('tbody'); table.appendChild(body);
  function draw() {
    const r = rows.slice();
    if (key) r.sort((a, b) => (a[key] > b[key] ? 1 : a[key] < b[key] ? -1 : 0) * (desc ? -1 : 1));
    body.innerHTML = '';
    r.forEach(row => {
      const tr = body.insertRow();
      cols.forEach(([k, , cls]) => { const td = tr.insertCell(); td.textContent = fmt(row[k], COUNTS.has(k) ? undefined : 4); if (cls) td.className = cls; });
    });
  }
  draw(); host.innerHTML = ''; host.appendChild(table);
}

// The animated test runs.
let fcs = null, run = null, step = 0, timer = null;
const stage = document.getElementById('stage'), slider = document.getElementById('slider');
function pickFcs(k) {
  fcs = D.fcs[k];
  const rp = document.getElementById('run-pick'); rp.innerHTML = '';
  fcs.runs.forEach((r, j) => { const o = document.createElement('option'); o.value = j;
    o.textContent = `test start ${j + 1}: ${r.success ? 'success' : 'failed'}, ${r.steps} steps`; rp.appendChild(o); });
  sortable(document.getElementById('rules'), fcs.rules.map(r => Object.assign({}, r)),
           [['rule', 'rule'], ['if', 'IF', 'l'], ['then', 'THEN', 'l'], ['q', 'q'], ['dq', 'Δq'], ['fitness', 'fitness'], ['fired', 'fired'], ['runner_up', 'runner-up', 'l']], 'rule-table');
  policy();
  pickRun(0);
}
function pickRun(j) { run = fcs.runs[j]; step = 0; slider.max = run.steps; slider.value = 0; drawStage(); }

let robot, path, wedge, traces;
function drawStage() {
  stage.innerHTML = '';
  if (fcs.pitch) {
    const p = fcs.pitch, S = 2.2, W = p.field_width * S, H = p.field_height * S;
    const svg = el('svg', {width: W + 20, height: H + 20, viewBox: `-10 -10 ${W + 20} ${H + 20}`, id: 'pitch'}, stage);
    const sx = x => x * S, sy = y => (p.field_height - y) * S;
    el('rect', {x: 0, y: 0, width: W, height: H, fill: '#3a7d3a', stroke: '#fff', 'stroke-width': 2}, svg);
    el('line', {x1: sx(p.goal_x), x2: sx(p.goal_x), y1: sy(p.goal_y - 30), y2: sy(p.goal_y + 30), stroke: 'gold', 'stroke-width': 8}, svg);
    el('circle', {cx: sx(p.ball_x), cy: sy(p.ball_y), r: p.d_near * S, fill: 'none', stroke: '#ffd27f', 'stroke-dasharray': '4 3'}, svg);
    el('circle', {cx: sx(p.ball_x), cy: sy(p.ball_y), r: 4 * S, fill: 'orange', id: 'ball'}, svg);
    path = el('polyline', {fill: 'none', stroke: '#fff', 'stroke-width': 2, id: 'path'}, svg);
    wedge = el('path', {fill: '#fff', 'fill-opacity': 0.18, stroke: 'none', id: 'fov'}, svg);
    robot = el('polygon', {fill: '#1f77b4', stroke: '#fff', id: 'robot'}, svg);
    stage.dataset.scale = S;
  } else {
    const W = 560, rowH = 70, n = fcs.inputs.length;
    const svg = el('svg', {width: W, height: rowH * n + 20, id: 'traces'}, stage);
    traces = [];
    fcs.inputs.forEach((name, i) => {
      const vals = run.obs.map(o => o[i]); const lo = Math.min(...vals), hi = Math.max(...vals) || 1;
      const y0 = 10 + rowH * i, Y = v => y0 + rowH - 12 - (rowH - 20) * (v - lo) / ((hi - lo) || 1);
      el('text', {x: 4, y: y0 + 12}, svg, name);
      el('polyline', {points: vals.map((v, t) => `${60 + (W - 70) * t / Math.max(1, run.steps)},${Y(v)}`).join(' '), fill: 'none', stroke: '#ccc'}, svg);
      traces.push({y: Y, vals: vals, dot: el('circle', {r: 3, fill: COLORS[i % 10]}, svg), line: el('polyline', {fill: 'none', stroke: COLORS[i % 10], 'stroke-width': 2}, svg)});
    });
  }
  show();
}

function show() {
  document.getElementById('stepno').textContent = ` step ${step} / ${run.steps}`;
  slider.value = step;
  if (fcs.pitch) {
    const p = fcs.pitch, S = +stage.dataset.scale, sx = x => x * S, sy = y => (p.field_height - y) * S;
    const [x, y, h] = run.poses[step];
    path.setAttribute('points', run.poses.slice(0, step + 1).map(q => `${sx(q[0])},${sy(q[1])}`).join(' '));
    const pts = [[10, 0], [-6, 6], [-6, -6]].map(([a, b]) => [x + a * Math.cos(h) - b * Math.sin(h), y + a * Math.sin(h) + b * Math.cos(h)]);
    robot.setAttribute('points', pts.map(q => `${sx(q[0])},${sy(q[1])}`).join(' '));
    const r = 60, a1 = h - p.fov, a2 = h + p.fov;
    wedge.setAttribute('d', `M${sx(x)},${sy(y)} L${sx(x + r * Math.cos(a1))},${sy(y + r * Math.sin(a1))} A${r * S},${r * S} 0 0 0 ${sx(x + r * Math.cos(a2))},${sy(y + r * Math.sin(a2))} Z`);
    const d = Math.hypot(x - p.ball_x, y - p.ball_y);
    Object.assign(document.body.dataset, {robotX: x.toFixed(2), robotY: y.toFixed(2), ballDistance: d.toFixed(2)});
  } else {
    const W = 560;
    traces.forEach(tr => {
      const X = t => 60 + (W - 70) * t / Math.max(1, run.steps);
      tr.line.setAttribute('points', tr.vals.slice(0, step + 1).map((v, t) => `${X(t)},${tr.y(v)}`).join(' '));
      tr.dot.setAttribute('cx', X(step)); tr.dot.setAttribute('cy', tr.y(tr.vals[step]));
    });
  }
  const cmd = step < run.steps ? fcs.commands[run.commands[step]] : (run.success ? 'done: success' : 'done: failed');
  const fired = step < run.steps ? run.fired[step].map(([mm, phi]) => `  rule ${mm} (φ ${phi.toFixed(2)}): IF ${fcs.rules[mm].if} THEN ${fcs.rules[mm].then}`).join('\n') : '';
  document.getElementById('now').innerHTML = '';
  const now = document.getElementById('now');
  now.textContent = `inputs  ${run.obs[step].map((v, i) => fcs.inputs[i] + ' ' + v.toFixed(3)).join(', ')}\ncommand ${cmd}` +
    (step < run.steps ? `\nrules that fired most:\n${fired}` : '') +
    (step === run.steps ? `\npayoff ${run.payoff.toFixed(3)}` : '');
  now.className = step === run.steps ? (run.success ? 'ok' : 'bad') : '';
  document.body.dataset.step = step;
  document.body.dataset.command = cmd;
  if (step === run.steps) document.body.dataset.finished = run.success ? 'success' : 'failed';
}

function policy() {
  const g = fcs.policy, host = document.getElementById('policy'); host.innerHTML = '<h3>Policy map</h3>';
  const ny = g.cells.length, nx = g.cells[0].length, cw = 6, ch = 5;
  const svg = el('svg', {width: nx * cw + 140, height: ny * ch + 40, id: 'policy-svg'}, host);
  g.cells.forEach((row, j) => row.forEach((c, i) => el('rect', {x: i * cw, y: (ny - 1 - j) * ch, width: cw, height: ch, fill: COLORS[c % 10]}, svg)));
  el('text', {x: 0, y: ny * ch + 14}, svg, `${g.x} ${fmt(g.xr[0], 2)} .. ${fmt(g.xr[1], 2)} →`);
  el('text', {x: 0, y: ny * ch + 28}, svg, `↑ ${g.y} ${fmt(g.yr[0], 2)} .. ${fmt(g.yr[1], 2)}`);
  fcs.commands.forEach((c, k) => { el('rect', {x: nx * cw + 8, y: 12 * k, width: 10, height: 10, fill: COLORS[k % 10]}, svg);
    el('text', {x: nx * cw + 22, y: 12 * k + 9}, svg, c); });
}

function play() {
  if (timer) { clearInterval(timer); timer = null; document.getElementById('play').textContent = 'play'; return; }
  if (step >= run.steps) step = 0;
  document.getElementById('play').textContent = 'pause';
  timer = setInterval(() => { if (step < run.steps) { step++; show(); } else { play(); } }, 80);
}
document.getElementById('play').onclick = play;
slider.oninput = () => { step = +slider.value; show(); };
document.getElementById('run-pick').onchange = e => pickRun(+e.target.value);
const fp = document.getElementById('fcs-pick');
D.fcs.forEach((f, k) => { const o = document.createElement('option'); o.value = k; o.textContent = f.label; fp.appendChild(o); });
fp.onchange = e => pickFcs(+e.target.value);

function searchTable() {   // fqjax tune: the search's configurations
  const sec = document.getElementById('search-sec');
  if (!D.search) { sec.style.display = 'none'; return; }
  sortable(document.getElementById('search'), D.search.rows,
           D.search.cols.map(c => [c, c, c === 'state' ? 'l' : undefined]), 'search-table');
}

curves();
searchTable();
summaryTable();
if (D.fcs.length) pickFcs(0); else document.getElementById('fcs-sec').style.display = 'none';
// #autoplay plays test run 0; #run=J&step=K shows run J at step K (a link to a frame).
const HASH = new URLSearchParams(location.hash.slice(1));
const hashRun = HASH.has('run') ? Math.floor(+HASH.get('run')) : 0;
if (D.fcs.length && hashRun > 0 && fcs.runs[hashRun]) { document.getElementById('run-pick').value = hashRun; pickRun(hashRun); }
if (D.fcs.length && HASH.has('step')) { step = Math.max(0, Math.min(run.steps, Math.floor(+HASH.get('step')) || 0)); show(); }
if (D.fcs.length && HASH.has('autoplay')) play();
document.body.dataset.ready = '1';
"""


def report_if_asked(args, out) -> None:
    """With ``--report`` (``args.report``): writes OUT/report.html and says so."""
    if getattr(args, "report", False):
        t0 = time.perf_counter()
        path = write_report(out)
        print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB, "
              f"{time.perf_counter() - t0:.1f} s)")
