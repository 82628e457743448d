"""``fqjax tune``: a hyperparameter search on Optuna, one population run per batch.

A tune file::

    [tune]
    env = "CartPole-v1"     # the task (fqjax.make_env)
    name = "cartpole"       # the study's name in the storage (default: the file's stem)
    seeds = 4               # learners per configuration (the same seeds for every one)
    seed = 0                # learners' root key; configuration k's sampler seed is (seed, k)
    trials = 64             # configurations in all
    batch = 16              # configurations per batch: one population run
    chunk = 2048            # learners per compiled run
    objective = "test_all"  # or "final_payoff", "final_success", or weights:
                            # {test_all = 1.0, final_payoff = 0.1}
    sampler = "tpe"         # tpe, random, qmc, cmaes
    pruner = "none"         # none, median, percentile, successive_halving, hyperband, threshold
    top = 4                 # the best configurations re-tested ...
    confirm = 256           # ... on this many fresh seeds each
    confirm_seed = 1        # their root key (default seed + 1)

    [sampler]               # the sampler's keyword arguments (optional)
    n_startup_trials = 16
    [pruner]                # the pruner's (optional)
    n_warmup_steps = 5

    [config]                # the base, as in a sweep file
    selection = "optimistic"
    [params]
    q_max = 1000.0

    [search]                # distributions: numbers over a range, or a list of values
    alpha = {low = 0.02, high = 1.0, log = true}
    q_init = {low = 0.0, high = 20.0, step = 0.5}
    credit = ["all", "action_set"]      # a Config field: a list (static structure)
    "env.camera" = [true, false]

Each batch asks Optuna for ``batch`` configurations, builds them as a sweep does
(:mod:`fqjax.studies.sweeps`: the same checks; configurations that share static
structure run in one compiled program), trains their ``seeds`` learners each in one
``fqjax.train`` per ``chunk`` learners, and tells Optuna the objective. With a pruner,
each configuration reports its per-block value after every block; a pruned
configuration is told PRUNED, and a run whose configurations are all pruned stops
there (the trainer steps its learners together, so a pruned configuration's learners
cannot leave a run that others still need). The processes sharing a study, and a
resumed one, get each configuration exactly once (:mod:`fqjax.studies.claims`). When
every configuration is told, the best ``top`` are re-tested on ``confirm`` fresh
seeds (a sweep in ``DIR/confirm``), and the outputs are written (:func:`run`).
"""
from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import json
import math
import tomllib
import warnings
from pathlib import Path

import numpy as np

from fqjax import files
from fqjax.env.registry import make_env
from fqjax.population.evaluate import evaluate
from fqjax.population.layout import CHUNK_PER_DEVICE
from fqjax.population.train import train
from fqjax.studies import claims, sweeps, tables
from fqjax.studies.sweeps import CONFIG_FIELDS, PARAM_FIELDS, SweepError

_TUNE_KEYS = {"env": str, "name": str, "seeds": int, "seed": int, "trials": int, "batch": int,
              "chunk": int, "objective": (str, dict), "sampler": str, "pruner": str,
              "top": int, "confirm": int, "confirm_seed": int}
OBJECTIVES = ("test_all", "final_payoff", "final_success")
#: The per-block value each objective term reports for pruning.
_BLOCK_TERM = {"test_all": "success", "final_payoff": "payoff", "final_success": "success"}
SAMPLERS = {"tpe": "TPESampler", "random": "RandomSampler", "qmc": "QMCSampler",
            "cmaes": "CmaEsSampler"}
PRUNERS = {"none": "NopPruner", "median": "MedianPruner", "percentile": "PercentilePruner",
           "successive_halving": "SuccessiveHalvingPruner", "hyperband": "HyperbandPruner",
           "threshold": "ThresholdPruner"}
#: Config fields a search may not vary: the protocol's length (the objective and the
#: pruning steps compare blocks), the env's commands, the partitions.
_FIXED = ("blocks", "trials_per_block", "num_actions", "centers")
RESULT = "fqjax.result"
SOURCE = "fqjax.tune_sha256"


class TuneError(SweepError):
    """A tune file, its folder or its storage is unusable; the message names the key."""


@dataclasses.dataclass
class Tune:
    name: str
    source: str          # the file's text
    path: str            # where it came from (for messages)
    env_name: str
    env: object
    seed: int
    seeds: int
    trials: int
    batch: int
    chunk: int
    objective: dict      # {term: weight}
    sampler: str
    sampler_kw: dict
    pruner: str
    pruner_kw: dict
    top: int
    confirm: int
    confirm_seed: int
    search: dict         # {key: {"choices": [...]} or {"low", "high", "log", "step"}}
    config: dict         # the file's [config]
    params: dict         # the file's [params] ([params.env] as params["env"])
    blocks: int


def _optuna():
    try:
        import optuna
    except ImportError:
        raise TuneError("fqjax tune needs optuna: pip install 'fqjax[tune]'") from None
    return optuna


def _number(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _toml(v, where):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")) if not \
            math.isfinite(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x, where) for x in v) + "]"
    raise TuneError(f"{where}: {v!r} is not a number, string, bool or list")


def sweep_text(spec: Tune, name: str, seeds: int, seed: int, points=(), merge=None) -> str:
    """A sweep file of ``spec``'s base: one ``[[grid]]`` per point (``points``), or
    the base with ``merge``'s values set (a single configuration)."""
    config, params = dict(spec.config), dict(spec.params)
    env = dict(params.pop("env", {}) if isinstance(params.get("env"), dict) else {})
    for k, v in (merge or {}).items():
        if k in CONFIG_FIELDS:
            config[k] = v
        elif k.startswith("env."):
            env[k[4:]] = v
        else:
            params[k] = v
    lines = [f"# written by fqjax tune from {spec.path}", "[sweep]", f"name = {json.dumps(name)}",
             f"env = {json.dumps(spec.env_name)}", f"seeds = {seeds}", f"seed = {seed}",
             f"chunk = {spec.chunk}"]
    for table, kw in (("config", config), ("params", params), ("params.env", env)):
        if kw:
            lines += [f"[{table}]", *(f"{json.dumps(k)} = {_toml(v, f'{spec.path}: [{table}] {k}')}"
                                      for k, v in kw.items())]
    for point in points:
        lines += ["[[grid]]", *(f"{json.dumps(k)} = [{_toml(v, k)}]" for k, v in point.items())]
    return "\n".join(lines) + "\n"


def _parse_search(search, source, env_fields, base_keys):
    if not isinstance(search, dict) or not search:
        raise TuneError(f"{source}: [search] must name at least one key to search")
    out = {}
    for key, v in search.items():
        where = f"{source}: [search] {key}"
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
        if isinstance(v, list):
            if not v or not all(isinstance(x, (str, int, float, bool)) for x in v):
                raise TuneError(f"{where}: a list of values needs at least one number, "
                                f"string or bool, got {v!r}")
            if len({json.dumps(x) for x in v}) < len(v):
                raise TuneError(f"{where}: the list {v!r} repeats a value")
            out[key] = {"choices": list(v)}
            continue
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
        out[key] = {"low": float(lo), "high": float(hi), "log": log,
                    "step": None if step is None else float(step)}
    return out


def _parse_objective(v, source):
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
    base_keys = {**{k: "[config]" for k in config}, **{k: "[params]" for k in params if k != "env"},
                 **{f"env.{k}": "[params.env]" for k in (params.get("env") or {})
                    if isinstance(params.get("env"), dict)}}
    spec.search = _parse_search(doc.get("search"), source, env_fields, base_keys)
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
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise TuneError(f"{path}: {err.strerror}") from None
    return parse(text, str(path))


def distributions(spec: Tune) -> dict:
    """The Optuna distributions of ``[search]``."""
    optuna = _optuna()
    out = {}
    for key, d in spec.search.items():
        if "choices" in d:
            out[key] = optuna.distributions.CategoricalDistribution(d["choices"])
        else:
            out[key] = optuna.distributions.FloatDistribution(d["low"], d["high"], log=d["log"],
                                                              step=d["step"])
    return out


def make_sampler(spec: Tune, seed: int):
    optuna = _optuna()
    cls = getattr(optuna.samplers, SAMPLERS[spec.sampler])
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return cls(seed=seed, **spec.sampler_kw)
    except (TypeError, ValueError, ImportError) as err:
        raise TuneError(f"{spec.path}: [sampler] {spec.sampler}: {err}") from None


def make_pruner(spec: Tune):
    optuna = _optuna()
    cls = getattr(optuna.pruners, PRUNERS[spec.pruner])
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return cls(**spec.pruner_kw)
    except (TypeError, ValueError) as err:
        raise TuneError(f"{spec.path}: [pruner] {spec.pruner}: {err}") from None


def _f32(x) -> float:
    """``x`` as the float32 the learners use, written in its shortest form."""
    v = float(str(np.float32(x)))
    return v if np.float32(v) == np.float32(x) else float(np.float32(x))


def point_of(spec: Tune, params: dict) -> dict:
    """The configuration of a trial's params: ranges rounded to float32."""
    return {k: (params[k] if "choices" in d else _f32(params[k])) for k, d in spec.search.items()}


def _value(spec: Tune, terms: dict) -> float:
    return float(sum(w * terms[k] for k, w in spec.objective.items()))


class _AllPruned(Exception):
    def __init__(self, block):
        self.block = block


def _reporter(spec: Tune, config, run, rows, trials_of, pruning: bool):
    """(callback for train, curves, pruned): after each block, every configuration of
    the run reports its per-block value to its Optuna trials; a configuration the
    pruner stops is marked, and once every one is, the run stops (``_AllPruned``)."""
    curve, pruned = {cid: [] for cid in run}, {}

    def block_done(block, bo):
        for cid in run:
            if cid in pruned:
                continue
            terms = {"payoff": float(bo.payoff[rows[cid]].mean()),
                     "success": float(bo.success[rows[cid]].mean())}
            v = float(sum(w * terms[_BLOCK_TERM[k]] for k, w in spec.objective.items()))
            curve[cid].append(v)
            if pruning:
                for trial in trials_of[cid]:
                    trial.report(v, block)
                if any(trial.should_prune() for trial in trials_of[cid]):
                    pruned[cid] = block
        if len(pruned) == len(run) and block < config.blocks - 1:
            raise _AllPruned(block)
    return block_done, curve, pruned


def _run(spec: Tune, sw, config, run, trials_of, pruning: bool, trainer_chunk, pad) -> dict:
    """One population run of the configurations ``run`` (config ids of ``sw``) x the
    seeds; returns {config id: result}."""
    learners = [(cid, s) for cid in run for s in range(spec.seeds)]
    rows = {cid: slice(j * spec.seeds, (j + 1) * spec.seeds) for j, cid in enumerate(run)}
    block_done, curve, pruned = _reporter(spec, config, run, rows, trials_of, pruning)
    try:
        r = train(spec.seed, config, sweeps.stack_params(sw, learners), len(learners),
                  env=sw.env, learner_ids=[s for _, s in learners],
                  chunk_size=trainer_chunk, pad_to=pad, callback=block_done)
    except _AllPruned as stop:
        r, blocks_run = None, stop.block + 1
    else:
        blocks_run = config.blocks
        _, suc = evaluate(r, chunk_size=trainer_chunk)
        both = suc.all(axis=1)
        pay, sr = r.block_mean("payoff")[:, -1], r.block_mean("success")[:, -1]
    out = {}
    for cid in run:
        res = {"blocks_run": blocks_run}
        if cid in pruned:
            res["pruned_at"] = pruned[cid] + 1
            res["curve"] = curve[cid]
        else:
            seeds_of = rows[cid]
            terms = {"test_all": float(both[seeds_of].mean()),
                     "final_payoff": float(pay[seeds_of].mean()),
                     "final_success": float(sr[seeds_of].mean())}
            res.update(terms, curve=curve[cid], value=_value(spec, terms))
        out[cid] = res
    return out


def evaluate_batch(spec: Tune, entries, pruning: bool):
    """Trains the configurations of ``entries`` ([(optuna.Trial, k, point)]);
    returns {k: result}: the per-block values, blocks run and, unless pruned (then
    ``pruned_at``, a block number), the final metrics and the objective ``value``."""
    import jax

    points = []
    for _, _, p in entries:
        if p not in points:
            points.append(p)
    sw = sweeps.parse(sweep_text(spec, spec.name, spec.seeds, spec.seed, points),
                      f"{spec.path}: batch")
    trials_of = {cid: [t for t, _, p in entries if p == points[cid]] for cid in range(len(points))}
    groups = {}
    for cid, _, config, _ in sw.configs:
        groups.setdefault(config, []).append(cid)
    trainer_chunk = min(spec.chunk, CHUNK_PER_DEVICE * len(jax.local_devices()))
    per_run = max(1, spec.chunk // spec.seeds)
    # Every run padded to the largest one's size: one compiled program per structure.
    pad = min(trainer_chunk, min(per_run, spec.batch) * spec.seeds)
    out = {}
    for config, cids in groups.items():
        for i in range(0, len(cids), per_run):
            out.update(_run(spec, sw, config, cids[i:i + per_run], trials_of, pruning,
                            trainer_chunk, pad))
    return {k: out[points.index(p)] for _, k, p in entries}


@contextlib.contextmanager
def _quiet():
    optuna = _optuna()
    level = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            warnings.simplefilter("ignore", FutureWarning)
            warnings.filterwarnings("ignore", message="Heartbeat of storage is supposed")
            yield
    finally:
        optuna.logging.set_verbosity(level)


def _redact(url: str) -> str:
    try:
        from sqlalchemy.engine import make_url
        return make_url(url).render_as_string(hide_password=True)
    except Exception:  # noqa: BLE001  (a message only)
        return "<storage URL>"


def open_study(spec: Tune, out: Path, storage: str | None):
    """The study (created, or loaded and checked to be this file's) and whether its
    storage is the embedded one."""
    optuna = _optuna()
    embedded = storage is None
    url = f"sqlite:///{(out / 'study.db').resolve()}" if embedded else storage
    kw = {"engine_kwargs": {"connect_args": {"timeout": 60}}} if url.startswith("sqlite") else {}
    if not embedded:
        kw.update(heartbeat_interval=claims.HEARTBEAT_S, grace_period=claims.GRACE_S,
                  heartbeat_stale_trial_callback=claims.heartbeat_stale)
    try:
        with _quiet():
            rdb = optuna.storages.RDBStorage(url, **kw)
            study = optuna.create_study(storage=rdb, study_name=spec.name, direction="maximize",
                                        pruner=make_pruner(spec), load_if_exists=True)
    except Exception as err:  # noqa: BLE001  (sqlalchemy's, the driver's, optuna's)
        raise TuneError(f"storage {_redact(url)}: {type(err).__name__}: {err}") from None
    sha = hashlib.sha256(spec.source.encode()).hexdigest()
    have = study.user_attrs.get(SOURCE)
    if have is None and study.trials:
        raise TuneError(f"the study {spec.name!r} in {_redact(url)} was not made by fqjax tune; "
                        "use another [tune] name")
    if have is not None and have != sha:
        raise TuneError(f"the study {spec.name!r} in {_redact(url)} was made from another tune "
                        f"file; use another [tune] name (or storage) for {spec.path}")
    if have is None:
        study.set_user_attr(SOURCE, sha)
    return study, embedded, _redact(url)


def _finished(spec: Tune, study):
    """{k: the told trial} of the configurations told so far."""
    from optuna.trial import TrialState
    by_k = {}
    for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.PRUNED)):
        k = t.user_attrs.get(claims.K)
        if k is not None and k < spec.trials:
            by_k.setdefault(k, t)
    return by_k


def _check_folder(spec: Tune, out: Path):
    guard = out / "tune.toml"
    if guard.exists() and guard.read_text() != spec.source:
        raise TuneError(f"{out} holds a different search (tune.toml differs from "
                        f"{spec.path}); use a new folder")


def _tell(study, entries, results, log):
    """Each configuration's result to its Optuna trial (pruned, or its value)."""
    from optuna.exceptions import UpdateFinishedTrialError
    from optuna.trial import TrialState
    for trial, k, _ in entries:
        res = results[k]
        try:
            trial.set_user_attr(RESULT, res)
            if "pruned_at" in res:
                study.tell(trial, state=TrialState.PRUNED)
            else:
                study.tell(trial, res["value"])
        except UpdateFinishedTrialError:    # taken for gone (a stalled heartbeat)
            log(f"trial {trial.number} (configuration {k}) was failed by another "
                "process meanwhile; its queued copy counts instead")


def _log_batch(spec: Tune, study, entries, results, seconds, log):
    from optuna.trial import TrialState
    done = _finished(spec, study)
    best = max((t for t in done.values() if t.state == TrialState.COMPLETE),
               key=lambda t: (t.value, -t.user_attrs[claims.K]), default=None)
    ks = sorted(k for _, k, _ in entries)
    log(f"batch {ks[0] // spec.batch + 1}/{math.ceil(spec.trials / spec.batch)}: "
        f"configurations {', '.join(map(str, ks))}: "
        f"{sum('pruned_at' in results[k] for k in ks)} pruned, "
        f"{seconds:.1f} s; {len(done)}/{spec.trials} told"
        + (f", best {best.value:.4f} (configuration {best.user_attrs[claims.K]})"
           if best else ""))


def _search(spec: Tune, study, owner, embedded: bool, heartbeat, log):
    """Claims batches of configurations until none is left, runs and tells each."""
    import time
    dists = distributions(spec)
    pruning = spec.pruner != "none"
    while True:
        got = claims.claim(study, owner, dists, lambda s: make_sampler(spec, s), spec.seed,
                           spec.trials, spec.batch, embedded,
                           on_trial=heartbeat.add if heartbeat else None)
        if not got:
            return
        t0 = time.perf_counter()
        entries = [(t, k, point_of(spec, t.params)) for t, k in got]
        results = evaluate_batch(spec, entries, pruning)
        _tell(study, entries, results, log)
        if heartbeat:
            heartbeat.clear()
        _log_batch(spec, study, entries, results, time.perf_counter() - t0, log)


def run(spec: Tune, out, storage: str | None = None, log=None):
    """Runs (or resumes, or joins) the search of ``spec`` into folder ``out``; returns
    the summary (``out/summary.json``), or None when configurations are still
    running in other processes (the last process to finish writes the outputs).

    ``storage``: an Optuna RDB URL (``postgresql://...``) shared by the processes of
    several hosts; default ``out/study.db`` (SQLite). ``log(line)`` gets progress.
    """
    _optuna()
    log = log or (lambda line: None)
    out = Path(out)
    _check_folder(spec, out)          # before touching anything
    out.mkdir(parents=True, exist_ok=True)
    owner = claims.Owner(out)
    heartbeat = None
    try:
        with _quiet():
            with owner.claim_lock():
                _check_folder(spec, out)
                if not (out / "tune.toml").exists():
                    files.write_text(out / "tune.toml", spec.source)
                study, embedded, where = open_study(spec, out, storage)
            if not embedded:
                heartbeat = claims.Heartbeat(study._storage)
            _search(spec, study, owner, embedded, heartbeat, log)
            done = _finished(spec, study)
            if len(done) < spec.trials:
                log(f"{spec.trials - len(done)} configuration(s) still run in other processes; "
                    "the last process to finish writes the outputs (or run this again later)")
                return None
            with owner.claim_lock():
                return _outputs(spec, out, study, done, where, log)
    finally:
        if heartbeat:
            heartbeat.close()
        owner.close()


def _table(spec: Tune, done):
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


def _cell(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v) if isinstance(v, float) else str(v)


def set_args(spec: Tune, point: dict) -> str:
    """The ``fqjax seeds`` command that re-runs ``point`` as the confirm stage did."""
    kv = {**spec.config, **{k: v for k, v in spec.params.items() if k != "env"},
          **{f"env.{k}": v for k, v in (spec.params.get("env") or {}).items()}, **point}
    if any(isinstance(v, list) for v in kv.values()):
        return "# (a list value, e.g. centers, has no --set form: use best.toml)"
    args = " ".join(f"--set {k}={_cell(v)}" for k, v in kv.items())
    return (f"fqjax seeds --env {spec.env_name} --learners {spec.confirm} --seed "
            f"{spec.confirm_seed} --chunk {spec.chunk} {args}")


def _outputs(spec: Tune, out: Path, study, done, where, log):
    from optuna.trial import TrialState

    header, rows = _table(spec, done)
    files.write_csv(out / "trials.csv", header, rows)
    complete = sorted((t for t in done.values() if t.state == TrialState.COMPLETE),
                      key=lambda t: (-t.value, t.user_attrs[claims.K]))
    top = []
    for t in complete:
        p = point_of(spec, t.params)
        if all(p != q for _, q, _ in top):
            top.append((t.user_attrs[claims.K], p, float(t.value)))
        if len(top) == spec.top:
            break
    summary = {
        "name": spec.name, "env": spec.env_name, "storage": where, "objective": spec.objective,
        "sampler": spec.sampler, "pruner": spec.pruner, "trials": spec.trials,
        "complete": len(complete), "pruned": len(done) - len(complete),
        "seeds": spec.seeds, "learners": {"search": spec.trials * spec.seeds,
                                          "confirm": len(top) * spec.confirm},
        "learner_blocks": {"run": int(sum(t.user_attrs.get(RESULT, {}).get("blocks_run", 0)
                                          for t in done.values()) * spec.seeds),
                           "without_pruning": spec.trials * spec.seeds * spec.blocks},
        "confirm": [], "best": None, "plots": {}}
    if top:
        text = sweep_text(spec, f"{spec.name}-confirm", spec.confirm, spec.confirm_seed,
                          [p for _, p, _ in top])
        cspec = sweeps.parse(text, str(out / "confirm" / "sweep.toml"))
        log(f"confirm: the best {len(top)} on {spec.confirm} fresh seeds (root key "
            f"{spec.confirm_seed}) -> {out / 'confirm'}/")
        sweeps.run(cspec, out / "confirm", process=(0, 1))
        learners = tables.read_results(out / "confirm", "learners")
        table = {int(r["config_id"]): r for r in _csv(out / "confirm" / "summary.csv")}
        for cid, (k, p, v) in enumerate(top):
            sel = learners["config_id"] == cid
            terms = {"test_all": float(learners["test_all"][sel].mean()),
                     "final_payoff": float(learners["final_payoff"][sel].mean()),
                     "final_success": float(learners["final_success"][sel].mean())}
            row = table[cid]
            summary["confirm"].append({
                "k": k, "rank": cid + 1, "point": p, "search_value": v,
                "confirm_value": _value(spec, terms), **terms,
                "test_all_ci95": [float(row["p_lo"]), float(row["p_hi"])],
                "final_payoff_ci95": [float(row["final_payoff_lo"]),
                                      float(row["final_payoff_hi"])]})
        best = max(summary["confirm"], key=lambda c: (c["confirm_value"], -c["rank"]))
        files.write_text(out / "best.toml", sweep_text(spec, f"{spec.name}-best", spec.confirm,
                                                    spec.confirm_seed, merge=best["point"]))
        files.write_text(out / "best_set.txt", set_args(spec, best["point"]) + "\n")
        summary["best"] = {**best, "set": set_args(spec, best["point"]),
                           "files": ["best.toml", "best_set.txt"]}
    summary["plots"] = _plots(out, study)
    files.write_json(out / "summary.json", summary)
    log(format_summary(summary))
    return summary


def _csv(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def _plots(out: Path, study) -> dict:
    """Optuna's history and importance plots as files (matplotlib)."""
    done = {}
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from optuna.visualization import matplotlib as ovm
    except ImportError as err:
        return {"history.png": f"skipped: {err}", "importance.png": f"skipped: {err}"}
    for name, draw in (("history.png", ovm.plot_optimization_history),
                       ("importance.png", ovm.plot_param_importances)):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ax = draw(study)
            fig = ax.figure if hasattr(ax, "figure") else ax.flat[0].figure
            fig.set_size_inches(8, 5)
            fig.tight_layout()
            with files.atomic_path(out / name) as tmp:
                fig.savefig(tmp, dpi=110, format="png")
            plt.close(fig)
            done[name] = "written"
        except Exception as err:  # noqa: BLE001  (too few trials, one value: no plot)
            done[name] = f"skipped: {type(err).__name__}: {err}"
    return done


def format_summary(s: dict) -> str:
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


def tune(file, out, storage: str | None = None, log=None):
    """Runs (or resumes, or joins) a tune file (a path, or a parsed :class:`Tune`) into
    ``out``; returns the summary dict, or None while other processes still run
    configurations. See :func:`run`."""
    spec = file if isinstance(file, Tune) else load(file)
    return run(spec, out, storage, log)
