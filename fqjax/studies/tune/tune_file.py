"""Reading a tune file (:func:`parse`, :func:`load`): every key, type, range and
searched value checked, the base and each searched value's extremes checked as a
sweep's configurations are, and the sampler and the pruner built once (no compilation).
"""
from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from pathlib import Path

from fqjax.env.registry import make_env
from fqjax.studies import sweeps
from fqjax.studies.sweeps import CONFIG_FIELDS, PARAM_FIELDS, SweepError
from fqjax.studies.tune.optuna_parts import make_pruner, make_sampler
from fqjax.studies.tune.spec import OBJECTIVES, PRUNERS, SAMPLERS, Tune, TuneError, sweep_text

_TUNE_KEYS = {"env": str, "name": str, "seeds": int, "seed": int, "trials": int, "batch": int,
              "chunk": int, "objective": (str, dict), "sampler": str, "pruner": str,
              "top": int, "confirm": int, "confirm_seed": int}
#: Config fields a search may not vary: the protocol's length (the objective and the
#: pruning steps compare blocks), the env's commands, the partitions.
_FIXED = ("blocks", "trials_per_block", "num_actions", "centers")


def _number(x):
    """Whether ``x`` is an int or a float (a bool is not)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _search_key(key, v, where, env_fields, base_keys):
    """Checks that ``key`` may be searched: a Config field (not a fixed one, and as a
    list), a Params field or ``env.NAME``, not also set in the base."""
    if key in CONFIG_FIELDS:
        if key in _FIXED:
            raise TuneError(f"{where}: Config.{key} cannot be searched (set it in [config])")
        if not isinstance(v, list):
            raise TuneError(f"{where} is a Config field (static structure): give a list "
                            f"of values, got {v!r}")
    elif key not in PARAM_FIELDS and not (key.startswith("env.") and key[4:] in env_fields):
        raise TuneError(f"{where}: unknown key {key!r} (Config fields, Params fields, "
                        f"or env.NAME with NAME one of {sorted(env_fields)})")
    if key in base_keys:
        raise TuneError(f"{where} is also set in {base_keys[key]}; set it in one place")


def _choices(v, where):
    """A searched list of values: ``{"choices": [...]}``, at least one, none repeated."""
    if not v or not all(isinstance(x, (str, int, float, bool)) for x in v):
        raise TuneError(f"{where}: a list of values needs at least one number, "
                        f"string or bool, got {v!r}")
    if len({json.dumps(x) for x in v}) < len(v):
        raise TuneError(f"{where}: the list {v!r} repeats a value")
    return {"choices": list(v)}


def _range(v, where):
    """A searched range: ``{"low", "high", "log", "step"}`` with finite low < high, a
    positive low on a log scale, a positive step without log."""
    if not isinstance(v, dict) or set(v) - {"low", "high", "log", "step"} \
            or not {"low", "high"} <= set(v):
        raise TuneError(f"{where} must be {{low = ..., high = ..., log = false, step = ...}} "
                        f"or a list of values, got {v!r}")
    lo, hi, log, step = v["low"], v["high"], v.get("log", False), v.get("step")
    if not (_number(lo) and _number(hi) and math.isfinite(lo) and math.isfinite(hi)
            and lo < hi and isinstance(log, bool)):
        raise TuneError(f"{where}: need finite numbers low < high and log = true/false, "
                        f"got {v!r}")
    if log and lo <= 0:
        raise TuneError(f"{where}: log = true needs low > 0, got low = {lo!r}")
    if step is not None and (not _number(step) or not step > 0 or log):
        raise TuneError(f"{where}: step must be a positive number, without log, got {v!r}")
    return {"low": float(lo), "high": float(hi), "log": log,
            "step": None if step is None else float(step)}


def _parse_search(search, source, env_fields, base_keys):
    """The ``[search]`` table as {key: choices or range}, every key and value checked."""
    if not isinstance(search, dict) or not search:
        raise TuneError(f"{source}: [search] must name at least one key to search")
    out = {}
    for key, v in search.items():
        where = f"{source}: [search] {key}"
        _search_key(key, v, where, env_fields, base_keys)
        out[key] = _choices(v, where) if isinstance(v, list) else _range(v, where)
    return out


def _parse_objective(v, source):
    """``[tune] objective`` (a term's name, or {term: weight}) as {term: float weight}."""
    where = f"{source}: [tune] objective"
    if isinstance(v, str):
        v = {v: 1.0}
    if not v or not all(k in OBJECTIVES for k in v):
        raise TuneError(f"{where} must be one of {OBJECTIVES} or a table of weights over "
                        f"them, got {v!r}")
    if not all(_number(w) and math.isfinite(w) for w in v.values()) or not any(v.values()):
        raise TuneError(f"{where}: weights must be finite numbers, not all 0, got {v!r}")
    return {k: float(w) for k, w in v.items()}


def _kwargs(doc, table, source):
    """The keyword arguments of ``[sampler]`` or ``[pruner]`` (no seed: [tune] has it)."""
    kw = doc.get(table, {})
    if not isinstance(kw, dict):
        raise TuneError(f"{source}: [{table}] must be a table of keyword arguments")
    for k, v in kw.items():
        if not isinstance(v, (str, int, float, bool, list)):
            raise TuneError(f"{source}: [{table}] {k} = {v!r}: only numbers, strings, bools "
                            "and lists")
    if "seed" in kw:
        raise TuneError(f"{source}: [{table}] seed: the seed comes from [tune] seed")
    return dict(kw)


def _document(text: str, source: str) -> dict:
    """The TOML document of ``text``, its tables checked by name."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise TuneError(f"{source}: not valid TOML: {err}") from None
    unknown = set(doc) - {"tune", "config", "params", "search", "sampler", "pruner"}
    if unknown:
        raise TuneError(f"{source}: unknown table(s) {sorted(unknown)}; use [tune], [config], "
                        "[params], [search], [sampler], [pruner]")
    return doc


def _head(doc: dict, source: str) -> dict:
    """The [tune] table: every key's type and range checked."""
    head = doc.get("tune", {})
    for k, v in head.items():
        if k not in _TUNE_KEYS:
            raise TuneError(f"{source}: [tune] unknown key {k!r}; known {sorted(_TUNE_KEYS)}")
        want = _TUNE_KEYS[k]
        if not isinstance(v, want) or isinstance(v, bool):
            raise TuneError(f"{source}: [tune] {k} must be "
                            f"{'a string or a table' if k == 'objective' else want.__name__}, "
                            f"got {v!r}")
    get = lambda k, d: head.get(k, d)  # noqa: E731
    for k, d, lo in (("seeds", 8, 1), ("trials", 64, 1), ("batch", 16, 1), ("chunk", 2048, 1),
                     ("top", 4, 1), ("confirm", 256, 1)):
        if not lo <= get(k, d) < 2 ** 31:
            raise TuneError(f"{source}: [tune] {k} must be in [{lo}, 2^31), got {get(k, d)}")
    seed = get("seed", 0)
    for k, v in (("seed", seed), ("confirm_seed", get("confirm_seed", (seed + 1) % 2 ** 32))):
        if not 0 <= v < 2 ** 32:
            raise TuneError(f"{source}: [tune] {k} must be in [0, 2^32), got {v}")
    if get("top", 4) > get("trials", 64):
        raise TuneError(f"{source}: [tune] top = {get('top', 4)} is more than trials = "
                        f"{get('trials', 64)}")
    if get("sampler", "tpe") not in SAMPLERS:
        raise TuneError(f"{source}: [tune] sampler must be one of {sorted(SAMPLERS)}, "
                        f"got {get('sampler', 'tpe')!r}")
    if get("pruner", "none") not in PRUNERS:
        raise TuneError(f"{source}: [tune] pruner must be one of {sorted(PRUNERS)}, "
                        f"got {get('pruner', 'none')!r}")
    return head


def _spec(doc: dict, head: dict, text: str, source: str) -> Tune:
    """The Tune of a checked head (its search still empty)."""
    get = lambda k, d: head.get(k, d)  # noqa: E731
    env_name, seed = get("env", "chase_ball"), get("seed", 0)
    try:
        env = make_env(env_name)
    except (ValueError, TypeError) as err:
        raise TuneError(f"{source}: [tune] env: {err}") from None
    config, params = doc.get("config", {}), doc.get("params", {})
    if not isinstance(config, dict) or not isinstance(params, dict):
        raise TuneError(f"{source}: [config] and [params] must be tables")
    return Tune(name=get("name", Path(source).stem), source=text, path=source,
                env_name=env_name, env=env, seed=seed, seeds=get("seeds", 8),
                trials=get("trials", 64), batch=get("batch", 16), chunk=get("chunk", 2048),
                objective=_parse_objective(get("objective", "test_all"), source),
                sampler=get("sampler", "tpe"), sampler_kw=_kwargs(doc, "sampler", source),
                pruner=get("pruner", "none"), pruner_kw=_kwargs(doc, "pruner", source),
                top=get("top", 4), confirm=get("confirm", 256),
                confirm_seed=get("confirm_seed", (seed + 1) % 2 ** 32),
                search={}, config=config, params=params, blocks=0)


def _base_keys(config: dict, params: dict) -> dict:
    """{key: the table that sets it} of the base: ``[config]``, ``[params]``,
    ``[params.env]`` (as ``env.NAME``)."""
    return {**{k: "[config]" for k in config}, **{k: "[params]" for k in params if k != "env"},
            **{f"env.{k}": "[params.env]" for k in (params.get("env") or {})
               if isinstance(params.get("env"), dict)}}


def parse(text: str, source: str = "<string>") -> Tune:
    """Parses and checks a tune file's text: every key, type, range and searched
    value, the sampler and the pruner (no compilation)."""
    doc = _document(text, source)
    spec = _spec(doc, _head(doc, source), text, source)
    config, params = spec.config, spec.params
    try:
        base = sweeps.parse(sweep_text(spec, spec.name, 1, spec.seed), source, pilot=False)
    except SweepError as err:
        raise TuneError(str(err)) from None
    _, _, base_config, base_params = base.configs[0]
    spec.blocks = base_config.blocks
    env_fields = {f.name for f in dataclasses.fields(base_params.env)} if \
        dataclasses.is_dataclass(base_params.env) else set()
    spec.search = _parse_search(doc.get("search"), source, env_fields,
                                _base_keys(config, params))
    # Every searched value at its extremes (the others at the base), checked as a sweep is.
    probes = []
    for key, d in spec.search.items():
        probes += [{key: v} for v in d.get("choices", [d.get("low"), d.get("high")])]
    try:
        sweeps.parse(sweep_text(spec, spec.name, 1, spec.seed, probes), f"{source}: [search]",
                     pilot=False)
    except SweepError as err:
        raise TuneError(str(err)) from None
    make_sampler(spec, 0)
    make_pruner(spec)
    return spec


def load(path) -> Tune:
    """Reads and parses the tune file at ``path`` (:func:`parse`); a TuneError if it
    cannot be read."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise TuneError(f"{path}: {err.strerror}") from None
    return parse(text, str(path))
