"""The range an unbounded input's sets span, and the sets per input (issue 23;
docs/defaults_study/README.md, "Unbounded inputs" and "Resolution"): ``optimistic`` at its shipped defaults with the probe quantiles of
the undeclared inputs forced, explicit centres for chosen inputs, changed env numbers
(CartPole variants), inputs whose declared range is dropped, or alpha decayed over the
protocol; trained and tested like ``fqjax train`` (best FCS by re-test).

    python sweeps/unbounded_ranges.py --task CartPole-v1 --seed 0 1 --quantile 0.25
    python sweeps/unbounded_ranges.py --task CartPole-v1 --seed 0 --quantile 0.025 --envp force_mag=5.0
    python sweeps/unbounded_ranges.py --task MountainCar-v0 --seed 0 1 --undeclare 1 --quantile 0.25
    python sweeps/unbounded_ranges.py --task park --seed 0 1 --quantile 0.005
    python sweeps/unbounded_ranges.py --task CartPole-v1 --seed 0 1 --centers 0=-2.4:2.4:3
    python sweeps/unbounded_ranges.py --task swing --seed 0 1 --sets 4,4

``--quantile q`` bounds every undeclared input by the probe's (q, 1 - q) quantiles
instead of what ``fqjax.env.derived.derived_quantiles`` picks; ``--centers i=lo:hi:n``
puts input i's n centres evenly from lo to hi; ``--envp NAME=VALUE`` changes an env
number before the defaults are derived (they probe the changed env); ``--undeclare i``
drops input i's declared range (it then comes from the probe); ``--alpha-final f``
scales alpha along a half cosine from 1 at the first trial to f at the last block's
(a study-only patch of the schedule; lockstep, which reads it: the same bits as lanes
otherwise); ``--facts`` prints the centres, the probe's median episode, whether
random play fails fast, each input's coverage (the probe's 2.5-97.5% spread over the
partition's width) and the grid cells random play visits, and stops. ``--sets N[,N]``
sets the sets per input (unset: the grid ``fqjax.default_config`` keeps, the
resolution pilot's where it has a choice; the row records the pilot), ``--blocks B`` the protocol's blocks (the derived sets follow
it), ``--config NAME=VALUE`` a Config field (``membership=trapezoid``), ``--param NAME=VALUE`` a learner number after the defaults are
derived, ``--rule NAME=VALUE`` a constant of ``fqjax.env.derived`` before
(``HORIZON_RANGE=(10.0,50.0)``). ``park``, ``reach`` and ``swing`` are sweeps/defaults_study.py's user envs. One JSON
line per seed is appended to ``--out``. Single process; pin it to a core and one device
(``XLA_FLAGS=--xla_force_host_platform_device_count=1``) to compare its seconds.
"""
from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

import fqjax
from fqjax import defaults
from fqjax.app.train_command import parse_sets    # fqjax train --sets, the same syntax
from fqjax.env import derived


#: sweeps/defaults_study.py's user envs (their trials last: run in lockstep).
USER_ENVS = ("park", "reach", "swing")


def _env(task, envp, undeclare):
    if task in USER_ENVS or "@" in task:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import defaults_study                     # a script beside this one
        env = defaults_study.make_task(task)
    else:
        env = fqjax.make_env(task)
    if envp:      # (a gymnax env's reward range stays the one its own numbers gave)
        env.params = env.params.replace(**envp)
    if undeclare:
        declared = env.obs_bounds

        def obs_bounds(params):
            b = [tuple(x) for x in declared(params)]
            for i in undeclare:
                b[i] = (-np.inf, np.inf)
            return tuple(b)
        env.obs_bounds = obs_bounds
    return env


def _alpha_decay(final):
    """Patches the schedule so that alpha follows a half cosine to ``final`` x alpha."""
    import optax
    from fqjax.learner import schedules
    at_trial = schedules.at_trial

    def decayed(params, t, config):
        p = at_trial(params, t, config)
        scale = optax.cosine_decay_schedule(1.0, schedules.decay_trials(config), alpha=final)
        return p.replace(alpha=p.alpha * scale(t))
    schedules.at_trial = decayed


def _print_coverage(env, config):
    """Per input, the probe's 2.5-97.5% spread over the partition's width (its
    coverage); and the grid cells (the rules whose centres are nearest) the probe's
    states visit, out of all."""
    from fqjax.env.partitions import probe_observations
    obs = probe_observations(env)
    nearest = []
    for i, c in enumerate(config.centers):
        lo, hi = np.quantile(obs[:, i], (0.025, 0.975))
        print(f"  {env.obs_names[i]}: coverage {(hi - lo) / (c[-1] - c[0]):.2f}")
        nearest.append(np.abs(obs[:, i:i + 1] - np.asarray(c)[None]).argmin(1))
    cells = len(set(zip(*nearest)))
    print(f"  cells random play visits: {cells} of {config.num_rules} "
          f"(x {config.num_actions} commands: {cells * config.num_actions} pairs)")


def _kv(items, cast=float):
    return {k: cast(v) for k, v in (x.split("=", 1) for x in items)}


def _parser():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="CartPole-v1")
    ap.add_argument("--learners", type=int, default=256)
    ap.add_argument("--seed", type=int, nargs="+", default=[0])
    ap.add_argument("--quantile", type=float, default=None)
    ap.add_argument("--centers", action="append", default=[], metavar="I=LO:HI:N")
    ap.add_argument("--envp", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--undeclare", type=int, action="append", default=[])
    ap.add_argument("--alpha-final", type=float, default=None)
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                    help="a learner number set after the defaults are derived (e.g. gamma=0.99)")
    ap.add_argument("--rule", action="append", default=[], metavar="NAME=VALUE",
                    help="a constant of fqjax.env.derived before the defaults are derived "
                         "(HORIZON_RANGE=(10.0,50.0))")
    ap.add_argument("--config", action="append", default=[], metavar="NAME=VALUE",
                    help="a Config field (membership=gaussian, tnorm=min, inference=max, "
                         "credit=all, target=sarsa)")
    ap.add_argument("--blocks", type=int, default=None,
                    help="blocks of the protocol (default 30; the derived sets follow it)")
    ap.add_argument("--sets", default=None, metavar="N[,N...]",
                    help="sets per input (one count, or one per input) instead of the derived ones")
    ap.add_argument("--facts", action="store_true",
                    help="print the centres, whether random play fails fast and what it "
                         "covers; no training")
    ap.add_argument("--out", default="runs/unbounded_ranges.jsonl")
    return ap


def main():
    ap = _parser()
    a = ap.parse_args()
    if a.quantile is not None and not 0 < a.quantile < 0.5:
        ap.error(f"--quantile must be in (0, 0.5), got {a.quantile}")
    env = _env(a.task, _kv(a.envp), a.undeclare)
    for name, value in _kv(a.rule, ast.literal_eval).items():
        if not hasattr(derived, name):
            ap.error(f"--rule: fqjax.env.derived has no constant {name!r}")
        setattr(derived, name, value)
    if a.quantile is not None:
        q = (a.quantile, 1 - a.quantile)
        defaults.derived_quantiles = lambda env, params=None: q   # what default_config reads
    if a.alpha_final is not None:
        _alpha_decay(a.alpha_final)
    kw = dict(selection="optimistic", **({} if a.blocks is None else {"blocks": a.blocks}),
              **_kv(a.config, str))
    # no --sets: the grid fqjax.default_config keeps (the resolution pilot's, memoized)
    pilot = None if a.sets is not None else fqjax.resolution_pilot(env, **kw)
    if pilot is not None:
        print(pilot.describe(), flush=True)
    config = fqjax.default_config(env, sets_per_input=parse_sets(a.sets), **kw)
    if a.centers:
        centers = list(config.centers)
        for i, spec in _kv(a.centers, str).items():
            lo, hi, n = spec.split(":")
            centers[int(i)] = tuple(float(np.float32(c)) for c in np.linspace(float(lo), float(hi), int(n)))
        config = dataclasses.replace(config, centers=tuple(centers))
    params = fqjax.default_params(config, env).replace(**_kv(a.param))
    lasting = a.task.startswith("MountainCar") or a.task in USER_ENVS
    stepping = "lockstep" if lasting or a.alpha_final is not None else "lanes"
    facts = dict(fails_fast=derived.fails_fast(env),
                 probe_median_episode=derived.probe_median_episode(env), T=env.max_steps)
    print("centres:", config.centers, facts, flush=True)
    if a.facts:
        _print_coverage(env, config)
        return
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    for seed in a.seed:
        t0 = time.perf_counter()
        r = fqjax.train(seed, config, params, a.learners, env, stepping=stepping)
        _, suc = fqjax.evaluate(r)
        every = suc.all(axis=1)
        rate, lo, hi = fqjax.wilson_ci(int(every.sum()), every.size)
        success = np.asarray(r.success)
        first = np.where(success.any(1), success.argmax(1), -1)
        row = dict(task=a.task, seed=seed, learners=a.learners, quantile=a.quantile,
                   sets=a.sets, param=a.param, rule=a.rule, config=a.config,
                   blocks=config.blocks,
                   centers_override=a.centers, envp=a.envp, undeclare=a.undeclare,
                   alpha_final=a.alpha_final, centers=config.centers, **facts,
                   test_all=rate, test_all_ci95=[lo, hi], test_success_per_run=float(suc.mean()),
                   passes_per_learner=np.bincount(suc.sum(1), minlength=suc.shape[1] + 1).tolist(),
                   first_success_trial_median=float(np.median(first[first >= 0])) if (first >= 0).any() else None,
                   payoff_last_block=float(r.block_mean("payoff").mean(0)[-1]),
                   steps_per_learner=float(r.steps.sum(1).mean()), wall_s=time.perf_counter() - t0,
                   pilot=None if pilot is None else dataclasses.asdict(pilot))
        print(json.dumps(row), flush=True)
        with open(a.out, "a") as f:
            f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
