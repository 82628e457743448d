"""Declarative sweeps: a TOML file -> configs x seeds -> tidy, resumable results.

A sweep file::

    [sweep]
    env = "chase_ball"  # the task (fqjax.make_env: chase_ball or a gymnax id)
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
config), a ``Params`` field, or ``env.NAME`` (a number of the env's params). The
base config is ``fqjax.default_config(env)`` (partitions from the env's inputs)
changed by ``[config]``; each configuration's partitions and default params are those
``default_config(env, **its Config fields)`` / ``default_params`` give (an optimistic
configuration gets that mode's derived ones) unless ``[config]`` sets ``centers``. Everything is checked before anything
compiles; errors name the key. ``run_sweep`` groups configurations that share
static structure, runs each group's learners (configs x seeds, params batched) in
fixed-size chunks, and writes each finished chunk atomically, so re-running on
the same folder skips finished chunks and gives identical results.
"""
from __future__ import annotations

import dataclasses
import itertools
import json
import math
import time
import tomllib
from pathlib import Path

import numpy as np

from fqjax import files
from fqjax.config import MODES, Config, Params
from fqjax.defaults import default_params
from fqjax.studies.resolution import default_config
from fqjax.env.registry import make_env
from fqjax.env.registry import spec as env_spec
from fqjax.env.validate import validate_params
from fqjax.population.evaluate import evaluate
from fqjax.population.layout import CHUNK_PER_DEVICE
from fqjax.population.train import train
from fqjax.studies import tables
from fqjax.version import __version__

_SWEEP_KEYS = {"seeds": int, "seed": int, "chunk": int, "name": str, "env": str}
CONFIG_FIELDS = {f.name: f.type for f in dataclasses.fields(Config)}
PARAM_FIELDS = [f.name for f in dataclasses.fields(Params) if f.name != "env"]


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
    env: object = None   # the environment (an fqjax env object)


def _apply(config_kw, params, key, value, where):
    learner = set(PARAM_FIELDS)
    env = {f.name for f in dataclasses.fields(params.env)} if dataclasses.is_dataclass(
        params.env) else set()
    if key in CONFIG_FIELDS:
        if key == "centers" and "grid" in where:
            raise SweepError(f"{where}: centers cannot be a grid axis; set them in [config]")
        if key in MODES and not isinstance(value, str):
            raise SweepError(f"{where}: {key} must be a string, got {value!r}")
        if key == "centers":
            if not (isinstance(value, list) and value and all(
                    isinstance(r, list) and r and all(isinstance(x, (int, float))
                                                      and not isinstance(x, bool) for x in r)
                    for r in value)):
                raise SweepError(f"{where}: centers must be a list of lists of numbers, "
                                 f"got {value!r}")
            value = tuple(tuple(float(x) for x in r) for r in value)
        config_kw[key] = value
        return params
    if key.startswith("env.") and key[4:] in env:
        if isinstance(value, (list, dict, str)):
            raise SweepError(f"{where}: {key} must be a number or bool, got {value!r}")
        want_bool = np.asarray(getattr(params.env, key[4:])).dtype == bool
        if isinstance(value, bool) != want_bool:
            raise SweepError(f"{where}: {key} must be a {'bool' if want_bool else 'number'}, "
                             f"got {value!r}")
        return params.replace(env=params.env.replace(**{key[4:]: value}))
    if key in learner:
        if isinstance(value, (list, dict, str, bool)):
            raise SweepError(f"{where}: {key} must be a number, got {value!r}")
        return params.replace(**{key: value})
    raise SweepError(f"{where}: unknown key {key!r} (Config fields, Params fields, "
                     f"or env.NAME)")


def _document(text: str, source: str) -> dict:
    """The file's TOML, its tables checked."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SweepError(f"{source}: not valid TOML: {err}") from None
    unknown = set(doc) - {"sweep", "config", "params", "grid", "random"}
    if unknown:
        raise SweepError(f"{source}: unknown table(s) {sorted(unknown)}; "
                         "use [sweep], [config], [params], [[grid]], [[random]]")
    return doc


def _head(doc: dict, source: str):
    """The [sweep] table checked: (head, seeds, chunk, env)."""
    head = doc.get("sweep", {})
    for k, v in head.items():
        if k not in _SWEEP_KEYS:
            raise SweepError(f"{source}: [sweep] unknown key {k!r}; known {sorted(_SWEEP_KEYS)}")
        if not isinstance(v, _SWEEP_KEYS[k]) or isinstance(v, bool):
            raise SweepError(f"{source}: [sweep] {k} must be {_SWEEP_KEYS[k].__name__}, got {v!r}")
    seeds, chunk = head.get("seeds", 1000), head.get("chunk", 2048)
    for k, v in (("seeds", seeds), ("chunk", chunk)):
        if not 1 <= v < 2 ** 31:
            raise SweepError(f"{source}: [sweep] {k} must be in [1, 2^31), got {v}")
    if not 0 <= head.get("seed", 0) < 2 ** 32:
        raise SweepError(f"{source}: [sweep] seed must be in [0, 2^32), got {head['seed']}")
    try:
        env = make_env(head.get("env", "chase_ball"))
    except (ValueError, TypeError) as err:
        raise SweepError(f"{source}: [sweep] env: {err}") from None
    return head, seeds, chunk, env


def _base(doc: dict, source: str, env):
    """[config] and [params]: (base Config, its changed fields, base params, the
    [params] entries to apply to each configuration's own defaults)."""
    base_config = default_config(env)
    base_kw, base_params = {}, default_params(base_config, env)
    overrides = []
    for k, v in doc.get("config", {}).items():
        base_params = _apply(base_kw, base_params, k, v, f"{source}: [config]")
        if k not in CONFIG_FIELDS:
            raise SweepError(f"{source}: [config] {k!r} is not a Config field")
    for k, v in doc.get("params", {}).items():
        if k == "env" and isinstance(v, dict):
            for ek, ev in v.items():
                where = f"{source}: [params.env]"
                base_params = _apply(base_kw, base_params, f"env.{ek}", ev, where)
                overrides.append((f"env.{ek}", ev, where))
            continue
        if k in CONFIG_FIELDS:
            raise SweepError(f"{source}: [params] {k!r} is a Config field: put it in [config]")
        base_params = _apply(base_kw, base_params, k, v, f"{source}: [params]")
        overrides.append((k, v, f"{source}: [params]"))
    return base_config, base_kw, base_params, overrides


def _grid_points(doc: dict, source: str) -> list:
    """The union of the [[grid]]s' products (the base alone if there is no axis)."""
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
    return points


def _random_points(doc: dict, source: str, seed: int) -> list:
    """Each [[random]]'s n configurations: numbers uniform or log-uniform, drawn with
    NumPy from the sweep's seed."""
    randoms = doc.get("random", [])
    if isinstance(randoms, dict):
        randoms = [randoms]
    rng = np.random.default_rng(seed)
    points = []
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
    return points


def _configuration(point: dict, source: str, env, base, pilot=False):
    """A point's (Config, Params): the configuration first; then its own default
    params (a selection mode may have defaults of its own), the file's [params], and
    the point's numbers; all checked. ``pilot``: an ``optimistic`` configuration's
    grid by the resolution pilot (:mod:`fqjax.studies.resolution`), as
    ``fqjax.default_config`` gives it."""
    base_config, base_kw, base_params, overrides = base
    kw = dict(base_kw)
    for k, v in point.items():
        if k in CONFIG_FIELDS:
            _apply(kw, base_params, k, v, f"{source}: [[grid]] {k} = {v!r}")
    try:            # the configuration's own default partitions (they follow its selection)
        config = (base_config.replace(**kw) if "centers" in kw
                  else default_config(env, pilot=pilot, **kw))
    except (ValueError, TypeError) as err:
        raise SweepError(f"{source}: configuration {point}: {err}") from None
    params = default_params(config, env)
    for k, v, where in overrides:
        params = _apply({}, params, k, v, where)
    for k, v in point.items():
        if k not in CONFIG_FIELDS:
            params = _apply({}, params, k, v, f"{source}: [[grid]] {k} = {v!r}")
    try:
        validate_params(params, env=env)
    except (ValueError, TypeError) as err:
        raise SweepError(f"{source}: configuration {point}: {err}") from None
    return config, params


def parse(text: str, source: str = "<string>", pilot: bool = True) -> Sweep:
    """Parses and checks a sweep file's text; then an ``optimistic`` configuration at
    its default partitions gets its grid from the resolution pilot (a small training
    run per such configuration, memoized; the only compilation here, and only after
    every configuration is checked). ``pilot=False``: the budget rule's grid, nothing
    trained (a check of the file alone)."""
    doc = _document(text, source)
    head, seeds, chunk, env = _head(doc, source)
    base = _base(doc, source, env)
    points = _grid_points(doc, source) + _random_points(doc, source, head.get("seed", 0))
    configs = [(cid, point, *_configuration(point, source, env, base))   # all checked first
               for cid, point in enumerate(points)]
    if pilot:       # (only an optimistic configuration's grid can change)
        configs = [(cid, point, *_configuration(point, source, env, base, pilot=True))
                   if config.selection == "optimistic" else (cid, point, config, params)
                   for cid, point, config, params in configs]
    return Sweep(name=head.get("name", Path(source).stem), seeds=seeds, seed=head.get("seed", 0),
                 chunk=chunk, configs=configs, source=text, env=env)


def load(path) -> Sweep:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise SweepError(f"{path}: {err.strerror}") from None
    return parse(text, str(path))


def units(sweep: Sweep):
    """Work units: (group index, chunk index, [(config_id, seed)], Config)."""
    groups = {}
    for cid, _, config, _ in sweep.configs:
        groups.setdefault(config, []).append(cid)
    out = []
    for g, (config, cids) in enumerate(groups.items()):
        learners = [(cid, s) for cid in cids for s in range(sweep.seeds)]
        for c in range(math.ceil(len(learners) / sweep.chunk)):
            out.append((g, c, learners[c * sweep.chunk:(c + 1) * sweep.chunk], config))
    return out


def axes(sweep: Sweep):
    """The swept keys, sorted: one results column each."""
    return sorted({k for _, point, _, _ in sweep.configs for k in point})


def stack_params(sweep: Sweep, learners):
    """The params of ``learners`` ([(config_id, seed)]), stacked along a leading axis."""
    import jax
    by_id = {cid: params for cid, _, _, params in sweep.configs}
    leaves = [by_id[cid] for cid, _ in learners]
    return jax.tree.map(lambda *xs: np.asarray(xs), *leaves)


def _process():
    """(index, count) of this process in a multi-host run (jax.distributed)."""
    import jax
    return jax.process_index(), jax.process_count()


#: Each configuration's partitions, as the folder's first run built them
#: (``grids.json``): a resume must train on the same grids (the resolution pilot
#: chooses an optimistic configuration's grid, and could choose another on other code).
GRIDS = "grids.json"


def _grids(sweep: Sweep) -> dict:
    return {str(cid): [list(c) for c in config.centers] for cid, _, config, _ in sweep.configs}


def recorded(folder, sweep_text: str, source: str) -> Sweep:
    """A results folder's sweep as it ran, without training a resolution pilot: the
    file parsed with the budget grids, then each configuration's partitions from
    ``grids.json`` (a folder without one predates the pilot: the budget grids are
    what it ran)."""
    sweep = parse(sweep_text, source, pilot=False)
    path = Path(folder) / GRIDS
    if path.exists():
        grids = json.loads(path.read_text())
        sweep.configs = [(cid, point, config.replace(centers=tuple(
            tuple(float(x) for x in c) for c in grids[str(cid)])), params)
            for cid, point, config, params in sweep.configs]
    return sweep


def _open_folder(out: Path, sweep: Sweep, count: int):
    """The results folder, holding this sweep's file and grids (a different one is
    refused); a single process clears temp files of a killed run (never a live
    process's)."""
    (out / "chunks").mkdir(parents=True, exist_ok=True)
    spec = out / "sweep.toml"
    if spec.exists() and spec.read_text() != sweep.source:
        raise SweepError(f"{out} holds a different sweep (sweep.toml differs); "
                         "use a new folder")
    grids, path = _grids(sweep), out / GRIDS
    if path.exists() and json.loads(path.read_text()) != grids:
        raise SweepError(f"{out} was started on other partitions ({GRIDS} differs: the "
                         "resolution pilot chose another grid for an optimistic "
                         "configuration); use a new folder")
    if not path.exists():
        started = any((out / "chunks").glob("*.csv"))
        if started and _grids(parse(sweep.source, "sweep.toml", pilot=False)) != grids:
            raise SweepError(f"{out} was started before the resolution pilot, on the budget "
                             "grids; this code trains an optimistic configuration on "
                             "another grid: use a new folder")
        files.write_json(path, grids)
    if not spec.exists():
        files.write_text(spec, sweep.source)
    if count == 1:
        for stale in [*out.glob(".*.*"), *(out / "chunks").glob(".*.*")]:
            if stale.is_file():
                stale.unlink()


def _run_chunk(path, sweep: Sweep, learners, config, cols, points, trainer_chunk):
    """Trains and tests one chunk of learners, writes its file; returns (its steps, its
    learners' block means of payoff and success and their test outcomes).
    Every chunk is padded to one shape: one compiled program per group."""
    r = train(sweep.seed, config, stack_params(sweep, learners), len(learners),
              env=sweep.env, learner_ids=[s for _, s in learners],
              chunk_size=trainer_chunk, pad_to=trainer_chunk)
    _, suc = evaluate(r, chunk_size=trainer_chunk)
    pay, succ, both = r.block_mean("payoff"), r.block_mean("success"), suc.all(axis=1)
    tables.write_chunk(path, cols, points, learners, pay, succ, both)
    return int(r.steps.sum()), (pay, succ, both)


def _manifest(sweep: Sweep, work, count: int, started: float) -> dict:
    import jax
    import jaxlib
    return {
        "sweep": sweep.name, "env": env_spec(sweep.env),
        "configs": len(sweep.configs), "seeds": sweep.seeds,
        "chunks": len(work), "chunk": sweep.chunk, "fqjax": __version__,
        "jax": jax.__version__, "jaxlib": jaxlib.__version__,
        "device_kind": jax.local_devices()[0].device_kind,
        "devices": len(jax.local_devices()), "processes": count,
        "started": started}


def run(sweep: Sweep, out, progress=None, process=None, on_chunk=None):
    """Runs (or resumes) ``sweep`` into folder ``out``; returns the results table path.

    Finished chunks (files in ``out/chunks``) are checked and reused, never
    recomputed. With several processes (``jax.distributed.initialize`` first, or
    ``process=(index, count)``), process i runs the chunks n with n % count == i
    into the shared folder; whichever process finds every chunk done merges the
    tables (the merge is a pure function of the chunk files), the others return
    None. ``progress(units_done, units, learners, live_steps)`` is called after
    each chunk (``live_steps`` 0 for a reused chunk); ``on_chunk(units_done,
    config_index, block_payoff [n, blocks], block_success [n, blocks], test_success
    [n])`` after each chunk trained here (the trackers' per-chunk metrics).
    """
    import jax
    index, count = _process() if process is None else process
    if not 0 <= index < count:
        raise SweepError(f"process index {index} is outside 0..{count - 1}")
    out = Path(out)
    _open_folder(out, sweep, count)
    started = time.time()
    work = units(sweep)
    trainer_chunk = min(sweep.chunk, CHUNK_PER_DEVICE * len(jax.local_devices()))
    cols = axes(sweep)
    points = {cid: point for cid, point, _, _ in sweep.configs}
    for n, (g, c, learners, config) in enumerate(work):
        if n % count != index:
            continue
        path = tables.chunk_path(out, g, c)
        steps, got = (0, None) if path.exists() else _run_chunk(
            path, sweep, learners, config, cols, points, trainer_chunk)
        if on_chunk is not None and got is not None:
            on_chunk(n + 1, g, *got)
        if progress is not None:
            progress(n + 1, len(work), len(learners), steps)
    if any(not tables.chunk_path(out, g, c).exists() for g, c, _, _ in work):
        return None          # other processes still run those chunks
    return tables.merge(out, sweep, work, cols, _manifest(sweep, work, count, started))


def sweep(file, out, progress=None):
    """Runs (or resumes) a sweep file (a path, or a parsed :class:`Sweep`) into
    ``out``; returns the path of ``out/results.csv``. See :func:`run`."""
    return run(file if isinstance(file, Sweep) else load(file), out, progress)
