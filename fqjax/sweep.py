"""Declarative sweeps: a TOML file -> configs x seeds -> tidy, resumable results.

A sweep file::

    [sweep]
    seeds = 1000        # learners per configuration (the same seeds for every one)
    seed = 0            # root key
    chunk = 2048        # learners per chunk: the unit of work and of resume

    [config]            # base Config fields (static structure)
    selection = "paper"

    [params]            # base numeric params; [params.env] for environment numbers
    nu = 1.0

    [[grid]]            # axes (lists); the sweep is the union of the grids' products
    selection = ["paper", "xcs", "egreedy"]
    "env.camera" = [true, false]

    [[random]]          # n random configurations; numbers uniform or log-uniform
    n = 32
    nu = {low = 1.0, high = 1e4, log = true}
    gamma = {low = 0.5, high = 0.99}

Grid keys name a ``Config`` field (static: one compiled program per distinct
config), a ``Params`` field, or ``env.NAME``. Everything is checked before anything
compiles; errors name the key. ``run_sweep`` groups configurations that share
static structure, runs each group's learners (configs x seeds, params batched) in
fixed-size chunks, and writes each finished chunk atomically, so re-running on
the same folder skips finished chunks and gives identical results.
"""
from __future__ import annotations

import dataclasses
import itertools
import math
import time
import tomllib
from pathlib import Path

import numpy as np

from fqjax import io
from fqjax.config import MODES, Config, Params, default_params, validate_params

_SWEEP_KEYS = {"seeds": int, "seed": int, "chunk": int, "name": str}
_CONFIG_FIELDS = {f.name: f.type for f in dataclasses.fields(Config)}
_PARAM_FIELDS = [f.name for f in dataclasses.fields(Params) if f.name != "env"]


class SweepError(ValueError):
    """A sweep file is malformed; the message names the key."""


@dataclasses.dataclass
class Sweep:
    name: str
    seeds: int
    seed: int
    chunk: int
    configs: list      # [(config_id, {axis: value}, Config, Params)]
    source: str


def _param_names():
    from envs.chase_ball import EnvParams
    return set(_PARAM_FIELDS), {f.name for f in dataclasses.fields(EnvParams)}


def _apply(config_kw, params, key, value, where):
    learner, env = _param_names()
    if key in _CONFIG_FIELDS:
        if key == "centers" and "grid" in where:
            raise SweepError(f"{where}: centers cannot be a grid axis; set them in [config]")
        if key in MODES and not isinstance(value, str):
            raise SweepError(f"{where}: {key} must be a string, got {value!r}")
        config_kw[key] = tuple(tuple(r) for r in value) if key == "centers" else value
        return params
    if key.startswith("env.") and key[4:] in env:
        if isinstance(value, (list, dict, str)):
            raise SweepError(f"{where}: {key} must be a number or bool, got {value!r}")
        return params.replace(env=params.env.replace(**{key[4:]: value}))
    if key in learner:
        if isinstance(value, (list, dict, str, bool)):
            raise SweepError(f"{where}: {key} must be a number, got {value!r}")
        return params.replace(**{key: value})
    raise SweepError(f"{where}: unknown key {key!r} (Config fields, Params fields, "
                     f"or env.NAME)")


def parse(text: str, source: str = "<string>") -> Sweep:
    """Parses and checks a sweep file's text (no compilation)."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SweepError(f"{source}: not valid TOML: {err}") from None
    unknown = set(doc) - {"sweep", "config", "params", "grid", "random"}
    if unknown:
        raise SweepError(f"{source}: unknown table(s) {sorted(unknown)}; "
                         "use [sweep], [config], [params], [[grid]], [[random]]")
    head = doc.get("sweep", {})
    for k, v in head.items():
        if k not in _SWEEP_KEYS:
            raise SweepError(f"{source}: [sweep] unknown key {k!r}; known {sorted(_SWEEP_KEYS)}")
        if not isinstance(v, _SWEEP_KEYS[k]) or isinstance(v, bool):
            raise SweepError(f"{source}: [sweep] {k} must be {_SWEEP_KEYS[k].__name__}, got {v!r}")
    seeds, chunk = head.get("seeds", 1000), head.get("chunk", 2048)
    for k, v in (("seeds", seeds), ("chunk", chunk)):
        if v < 1:
            raise SweepError(f"{source}: [sweep] {k} must be >= 1, got {v}")
    base_kw, base_params = {}, default_params()
    for k, v in doc.get("config", {}).items():
        base_params = _apply(base_kw, base_params, k, v, f"{source}: [config]")
        if k not in _CONFIG_FIELDS:
            raise SweepError(f"{source}: [config] {k!r} is not a Config field")
    for k, v in doc.get("params", {}).items():
        if k == "env" and isinstance(v, dict):
            for ek, ev in v.items():
                base_params = _apply(base_kw, base_params, f"env.{ek}", ev,
                                     f"{source}: [params.env]")
            continue
        if k in _CONFIG_FIELDS:
            raise SweepError(f"{source}: [params] {k!r} is a Config field: put it in [config]")
        base_params = _apply(base_kw, base_params, k, v, f"{source}: [params]")
    # Without any axis the sweep is the base configuration alone.
    grids = doc.get("grid", [] if "random" in doc else [{}])
    if isinstance(grids, dict):
        grids = [grids]
    points = []
    for g, grid in enumerate(grids):
        for k, v in grid.items():
            if not isinstance(v, list) or not v:
                raise SweepError(f"{source}: [[grid]] #{g + 1} {k} must be a non-empty list, "
                                 f"got {v!r}")
        keys = list(grid)
        for values in itertools.product(*(grid[k] for k in keys)):
            point = dict(zip(keys, values))
            if point not in points:
                points.append(point)
    randoms = doc.get("random", [])
    if isinstance(randoms, dict):
        randoms = [randoms]
    rng = np.random.default_rng(head.get("seed", 0))
    for g, spec in enumerate(randoms):
        n = spec.get("n")
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise SweepError(f"{source}: [[random]] #{g + 1} needs n = a positive int, got {n!r}")
        draws = {}
        for k, v in spec.items():
            if k == "n":
                continue
            where = f"{source}: [[random]] #{g + 1} {k}"
            if not isinstance(v, dict) or set(v) - {"low", "high", "log"} \
                    or not {"low", "high"} <= set(v):
                raise SweepError(f"{where} must be {{low = ..., high = ..., log = false}}, got {v!r}")
            lo, hi, log = v["low"], v["high"], v.get("log", False)
            if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in (lo, hi)) \
                    or not lo < hi or (log and lo <= 0) or not isinstance(log, bool):
                raise SweepError(f"{where}: need numbers low < high (> 0 when log), got {v!r}")
            u = rng.random(n)
            draws[k] = (np.exp(np.log(lo) + u * (np.log(hi) - np.log(lo))) if log
                        else lo + u * (hi - lo)).tolist()
        for i in range(n):
            points.append({k: float(np.float32(d[i])) for k, d in draws.items()})
    configs = []
    for cid, point in enumerate(points):
        kw, params = dict(base_kw), base_params
        for k, v in point.items():
            params = _apply(kw, params, k, v, f"{source}: [[grid]] {k} = {v!r}")
        try:
            config = Config(**kw)
            validate_params(params)
        except (ValueError, TypeError) as err:
            raise SweepError(f"{source}: configuration {point}: {err}") from None
        configs.append((cid, point, config, params))
    return Sweep(name=head.get("name", Path(source).stem), seeds=seeds, seed=head.get("seed", 0),
                 chunk=chunk, configs=configs, source=text)


def load(path) -> Sweep:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise SweepError(f"{path}: {err.strerror}") from None
    return parse(text, str(path))


def _chunks(sweep: Sweep):
    """Work units: (group index, chunk index, [(config_id, seed)], Config)."""
    groups = {}
    for cid, point, config, params in sweep.configs:
        groups.setdefault(config, []).append(cid)
    units = []
    for g, (config, cids) in enumerate(groups.items()):
        learners = [(cid, s) for cid in cids for s in range(sweep.seeds)]
        for c in range(math.ceil(len(learners) / sweep.chunk)):
            units.append((g, c, learners[c * sweep.chunk:(c + 1) * sweep.chunk], config))
    return units


def _stack_params(sweep: Sweep, learners):
    import jax
    by_id = {cid: params for cid, _, _, params in sweep.configs}
    leaves = [by_id[cid] for cid, _ in learners]
    return jax.tree.map(lambda *xs: np.asarray(xs), *leaves)


def run_sweep(sweep: Sweep, out, progress=None):
    """Runs (or resumes) ``sweep`` into folder ``out``; returns the results table path."""
    import jax

    from fqjax.trainer import test_fcs, train
    out = Path(out)
    (out / "chunks").mkdir(parents=True, exist_ok=True)
    spec = out / "sweep.toml"
    if spec.exists() and spec.read_text() != sweep.source:
        raise SweepError(f"{out} holds a different sweep (sweep.toml differs); "
                         "use a new folder")
    if not spec.exists():
        io.write_text(spec, sweep.source)
    started = time.time()
    units = _chunks(sweep)
    axes = sorted({k for _, point, _, _ in sweep.configs for k in point})
    points = {cid: point for cid, point, _, _ in sweep.configs}
    header = ["config_id", *axes, "seed", "block", "payoff", "success"]
    for n, (g, c, learners, config) in enumerate(units):
        path = out / "chunks" / f"g{g:03d}_c{c:05d}.csv"
        if not path.exists():
            r = train(sweep.seed, config, _stack_params(sweep, learners), len(learners),
                      learner_ids=[s for _, s in learners])
            _, suc = test_fcs(r)
            pay_b, suc_b = r.block_mean("payoff"), r.block_mean("success")
            rows = []
            for i, (cid, s) in enumerate(learners):
                for b in range(config.blocks):
                    rows.append([cid, *(points[cid].get(a, "") for a in axes), s, b + 1,
                                 float(pay_b[i, b]), float(suc_b[i, b])])
                rows.append([cid, *(points[cid].get(a, "") for a in axes), s, "test_both", "",
                             int(suc[i].all())])
            io.write_csv(path, header, rows)
        if progress is not None:
            progress(n + 1, len(units), len(learners))
    # Merge: the final table is a pure function of the chunk files.
    lines = [header]
    for g, c, learners, config in units:
        body = (out / "chunks" / f"g{g:03d}_c{c:05d}.csv").read_text().splitlines()
        expected = 1 + len(learners) * (config.blocks + 1)
        if (len(body) != expected or body[0] != ",".join(header)
                or any(line.count(",") != len(header) - 1 for line in body)):
            raise SweepError(f"{out}/chunks/g{g:03d}_c{c:05d}.csv is corrupt (expected "
                             f"{expected} lines of {len(header)} fields); delete it and rerun")
        lines += [line.split(",") for line in body[1:]]
    io.write_text(out / "results.csv", "\n".join(",".join(x) for x in lines) + "\n")
    _summary(out, lines, axes)
    import jaxlib
    io.write_json(out / "manifest.json", {
        "sweep": sweep.name, "configs": len(sweep.configs), "seeds": sweep.seeds,
        "chunks": len(units), "fqjax": __import__("fqjax").__version__,
        "jax": jax.__version__, "jaxlib": jaxlib.__version__,
        "device_kind": jax.local_devices()[0].device_kind, "devices": len(jax.local_devices()),
        "started": started, "finished": time.time()})
    return out / "results.csv"


def _summary(out, lines, axes):
    from scipy.stats import trim_mean

    from fqjax.stats import bootstrap_mean_ci, wilson_ci
    header, rows = lines[0], lines[1:]
    col = {name: i for i, name in enumerate(header)}
    last_block = max(int(r[col["block"]]) for r in rows if r[col["block"]] != "test_both")
    by = {}
    for r in rows:
        cid = int(r[col["config_id"]])
        entry = by.setdefault(cid, {"values": [r[col[a]] for a in axes], "final": [], "test": []})
        if r[col["block"]] == "test_both":
            entry["test"].append(int(r[col["success"]]))
        elif int(r[col["block"]]) == last_block:
            entry["final"].append(float(r[col["payoff"]]))
    out_rows = []
    for cid in sorted(by):
        e = by[cid]
        x = np.asarray(e["final"])
        mean, lo, hi = bootstrap_mean_ci(x)
        iqm = float(trim_mean(x, 0.25))   # interquartile mean
        rate, rlo, rhi = wilson_ci(sum(e["test"]), len(e["test"]))
        out_rows.append([cid, *e["values"], len(x), float(mean), float(lo), float(hi), iqm,
                         rate, rlo, rhi])
    io.write_csv(out / "summary.csv",
                 ["config_id", *axes, "learners", "final_payoff", "final_payoff_lo",
                  "final_payoff_hi", "final_payoff_iqm", "p_success_both", "p_lo", "p_hi"],
                 out_rows)


def read_results(out):
    """The tidy results table of a sweep folder as a dict of NumPy columns."""
    lines = Path(out, "results.csv").read_text().splitlines()
    header = lines[0].split(",")
    cols = list(zip(*(line.split(",") for line in lines[1:])))
    return {h: np.asarray(c) for h, c in zip(header, cols)}
