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

The package, by job: :mod:`~fqjax.studies.tune.spec` (the parsed file, :class:`Tune`,
and what every stage derives from it), :mod:`~fqjax.studies.tune.tune_file` (reading
and checking a tune file), :mod:`~fqjax.studies.tune.optuna_parts` (distributions,
samplers, pruners), :mod:`~fqjax.studies.tune.training` (a batch's population runs),
:mod:`~fqjax.studies.tune.storage` (the study and the folder),
:mod:`~fqjax.studies.tune.search` (the search loop), :mod:`~fqjax.studies.tune.confirm`
(the confirm stage and the outputs) and :mod:`~fqjax.studies.tune.plots` (the
figures). Studies layer: it imports the population and the sweeps below it, never
:mod:`fqjax.app`; Optuna only when a search runs.
"""
from __future__ import annotations

from fqjax.studies.tune.confirm import format_summary, set_args, trials_table, write_outputs
from fqjax.studies.tune.optuna_parts import (distributions, make_pruner, make_sampler, quiet,
                                             require_optuna)
from fqjax.studies.tune.search import run, tune
from fqjax.studies.tune.spec import (OBJECTIVES, PRUNERS, RESULT, SAMPLERS, SOURCE, Tune,
                                     TuneError, objective_value, point_of, sweep_text)
from fqjax.studies.tune.storage import finished, open_study
from fqjax.studies.tune.training import evaluate_batch
from fqjax.studies.tune.tune_file import load, parse

__all__ = ["OBJECTIVES", "PRUNERS", "RESULT", "SAMPLERS", "SOURCE", "Tune", "TuneError",
           "distributions", "evaluate_batch", "finished", "format_summary", "load",
           "make_pruner", "make_sampler", "objective_value", "open_study", "parse",
           "point_of", "quiet", "require_optuna", "run", "set_args", "sweep_text",
           "trials_table", "tune", "write_outputs"]
