"""The parsed tune file (:class:`Tune`), its error, and what every stage of a search
derives from it: the sweep file of a set of configurations (:func:`sweep_text`), a
trial's configuration (:func:`point_of`) and the objective (:func:`objective_value`)."""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np

from fqjax.studies.sweeps import CONFIG_FIELDS, SweepError

OBJECTIVES = ("test_all", "final_payoff", "final_success")
#: The per-block value each objective term reports for pruning.
BLOCK_TERM = {"test_all": "success", "final_payoff": "payoff", "final_success": "success"}
SAMPLERS = {"tpe": "TPESampler", "random": "RandomSampler", "qmc": "QMCSampler",
            "cmaes": "CmaEsSampler"}
PRUNERS = {"none": "NopPruner", "median": "MedianPruner", "percentile": "PercentilePruner",
           "successive_halving": "SuccessiveHalvingPruner", "hyperband": "HyperbandPruner",
           "threshold": "ThresholdPruner"}
#: The Optuna trial's user attribute holding its configuration's result.
RESULT = "fqjax.result"
#: The study's user attribute holding the SHA-256 of the tune file that made it.
SOURCE = "fqjax.tune_sha256"


class TuneError(SweepError):
    """A tune file, its folder or its storage is unusable; the message names the key."""


@dataclasses.dataclass
class Tune:
    """A checked tune file (:func:`fqjax.studies.tune.parse`): the ``[tune]`` keys with
    their defaults filled in, the sampler's and pruner's keyword arguments, the
    searched distributions and the base ``[config]`` and ``[params]``."""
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


def _toml(v, where):
    """``v`` as a TOML value (a number, string, bool or a list of them)."""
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


def _f32(x) -> float:
    """``x`` as the float32 the learners use, written in its shortest form."""
    v = float(str(np.float32(x)))
    return v if np.float32(v) == np.float32(x) else float(np.float32(x))


def point_of(spec: Tune, params: dict) -> dict:
    """The configuration of a trial's params: ranges rounded to float32."""
    return {k: (params[k] if "choices" in d else _f32(params[k])) for k, d in spec.search.items()}


def objective_value(spec: Tune, terms: dict) -> float:
    """The objective of ``terms`` ({``test_all``, ``final_payoff``, ``final_success``:
    value}): their sum weighted by ``spec.objective``."""
    return float(sum(w * terms[k] for k, w in spec.objective.items()))
