"""``fqjax train``: one experiment, in phases — set up, train (the test's programs
compiling meanwhile), test, statistics, print, write the tables, the run, the FCS
and the figures."""
from __future__ import annotations

import dataclasses
import sys
import threading
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import jaxlib
import numpy as np

from fqjax import files
from fqjax.config import Config
from fqjax.defaults import default_params
from fqjax.env import actions
from fqjax.env.registry import make_env, spec
from fqjax.learner.rollout import jit_test_run
from fqjax.population.evaluate import evaluate, warm_evaluate
from fqjax.population.params import broadcast_params
from fqjax.population.train import train
from fqjax.portable import deploy, rules
from fqjax.results import checkpoint as checkpoints
from fqjax.results.fcs import save_fcs
from fqjax.results.representative import representative
from fqjax.results.rollout import test_key
from fqjax.studies import stats
from fqjax.studies.resolution import (PILOT_LEARNERS, Pilot, default_config, grid,
                                      pilot_grids, resolution_pilot)
from fqjax.studies.seeds import parse_assignments
from fqjax.version import __version__


def parse_set(items, params):
    """Applies ``--set name=value`` (``env.name`` for environment numbers)."""
    for name, value in parse_assignments(items, "--set").items():
        target, field = (params.env, name[4:]) if name.startswith("env.") else (params, name)
        names = {f.name for f in dataclasses.fields(target)} - {"env"}
        if field not in names:
            raise ValueError(f"--set: unknown parameter {name!r}; known: "
                             f"{sorted(names)} (environment numbers as env.NAME)")
        want_bool = target is params.env and np.asarray(getattr(target, field)).dtype == bool
        if want_bool != isinstance(value, bool) or isinstance(value, str):
            raise ValueError(f"--set {name}: {value!r} is not a "
                             f"{'bool' if want_bool else 'number'}")
        number = value if want_bool else float(value)
        if target is params.env:
            params = params.replace(env=params.env.replace(**{field: number}))
        else:
            params = params.replace(**{field: number})
    return params


def parse_sets(text, flag: str = "--sets"):
    """``--sets`` (or ``--levels``): None, one count (``"4"``) or one per input (``"4,6"``)."""
    if text is None:
        return None
    try:
        counts = tuple(int(n) for n in text.split(","))
    except ValueError:
        raise ValueError(f"{flag}: {text!r} is not a count or comma-separated counts "
                         "(e.g. 4 or 4,6)") from None
    return counts[0] if len(counts) == 1 else counts


def start_label(env, i):
    """A test start's name: chase-ball's poses by their numbers, else its index."""
    poses = getattr(env, "test_poses", None)
    if poses is not None:
        x, y, h = poses[i]
        return f"pose {'AB'[i] if i < 2 else i} ({x:g}, {y:g}, {np.degrees(h):+.0f} deg)"
    return f"test start {i + 1}"


#: The flags that make a run: a checkpoint resumes only under the same ones.
RUN_FLAGS = ("env", "learners", "seed", "selection", "best", "blocks", "trials_per_block",
             "no_camera", "sets", "inference", "levels", "stepping", "lanes", "set")


def run_flags(args) -> dict:
    return {name: getattr(args, name) for name in RUN_FLAGS}


def _resume_point(args, out: Path):
    """The checkpoint ``out`` holds for these flags (its header), or None; an unfinished
    run of other flags is refused, naming them."""
    if args.checkpoint_every is not None and args.checkpoint_every < 0:
        raise ValueError(f"--checkpoint-every must be >= 0, got {args.checkpoint_every}")
    got = checkpoints.read(out)
    if got is None:
        return None
    head = got[0]
    saved = (head.get("extra") or {}).get("flags", {})
    now = checkpoints.as_json(run_flags(args))
    diff = [f"--{k.replace('_', '-')} {saved.get(k)!r} there, {now[k]!r} here"
            for k in RUN_FLAGS if saved.get(k) != now[k]]
    if diff:
        raise ValueError(f"{out}/ holds an unfinished run with other flags ({'; '.join(diff)}):"
                         f" run it with its own flags to resume it, or give another --out "
                         f"(or remove {out / checkpoints.FILE} to start over)")
    return head


def run(args) -> int:
    """The whole command; returns its exit code."""
    out = Path(args.out)
    head = _resume_point(args, out)
    saved = None if head is None else head["extra"]
    env, config, params, pilot = _setup(args, saved)
    trackers = _open_trackers(args, out, env, config, params, saved)
    extra = {"flags": checkpoints.as_json(run_flags(args)), "config": dataclasses.asdict(config),
             "pilot": None if pilot is None else dataclasses.asdict(pilot),
             "trackers": {t.name: t.ident() for t in trackers}}
    ckpt = checkpoints.Checkpoint(out, args.checkpoint_every, checkpoints.as_json(extra))
    ckpt.resumed_blocks = 0 if head is None else int(head["blocks_done"])
    camera = (f", camera={'on' if bool(params.env.camera) else 'off'}"
              if hasattr(params.env, "camera") else "")
    print(f"fqjax train: {env.name}, {args.learners} learners, seed {args.seed}, "
          f"selection={config.selection}{camera}, "
          f"{'x'.join(str(len(c)) for c in config.centers)} sets ({config.num_rules} rules), "
          f"{config.blocks} blocks x "
          f"{config.trials_per_block} trials -> {out}/", flush=True)
    if head is not None:
        print(f"resuming the run in {out}/ from its checkpoint: {head['blocks_done']} of "
              f"{config.blocks} blocks done", flush=True)
    from fqjax.log import closing
    with closing(trackers):
        _run(args, out, env, config, params, pilot, ckpt, trackers)
    return 0


def _open_trackers(args, out, env, config, params, saved):
    """The ``--log`` trackers, the run's params logged (a resumed run reopens its own)."""
    if not getattr(args, "log", None):
        return []
    from fqjax.log import open_trackers
    resume = (saved or {}).get("trackers") or {}
    trackers = open_trackers(args.log, out, tracking_uri=args.tracking_uri,
                             run_name=f"train {env.name} seed {args.seed}", resume=resume)
    for t in trackers:
        if t.name not in resume:
            t.log_run(config, params, env, learners=args.learners, seed=args.seed,
                      stepping=args.stepping, command=command_line(args))
    return trackers


def command_line(args) -> str:
    """The command as typed (``main(argv)``'s argv, else the process's)."""
    return "fqjax " + " ".join(sys.argv[1:] if args.argv is None else args.argv)


def _run(args, out, env, config, params, pilot, ckpt, trackers):
    """Trains, tests, prints and writes every output (and the report with --report);
    the trackers get every block, the test's rates and the outputs."""
    result, wall = _train(args, env, config, params, ckpt, trackers)
    t1 = time.perf_counter()
    test_pay, test_suc = evaluate(result)
    test_s = time.perf_counter() - t1
    t2 = time.perf_counter()
    figures = _statistics(result, test_suc)
    stats_s = time.perf_counter() - t2
    _print_results(result, env, figures, wall, ckpt.resumed_blocks)
    t3 = time.perf_counter()
    rep = representative(test_pay, test_suc)
    summary = _summary(args, env, config, params, figures, rep, wall, test_s, stats_s,
                       int(result.steps.sum()), pilot)
    summary["resumed_after_block"] = ckpt.resumed_blocks or None
    summary["retest_steps"] = None if result.retest_steps is None \
        else int(result.retest_steps.sum())
    written = _write_run(out, result, env, figures, summary, test_pay, test_suc, rep)
    written += _figures(out, result, env, figures, rep, args.learners)
    files_s = time.perf_counter() - t3
    rest = test_s + stats_s + files_s
    from fqjax.app.report import report_if_asked
    report_if_asked(args, out)          # before the trackers take the outputs
    rate, lo, hi = figures["both_ci"]
    for t in trackers:
        t.log_summary({"test_success": rate, "test_success_lo": lo, "test_success_hi": hi})
        t.log_outputs(out)
    ckpt.remove()               # every output is written: the run is finished
    print(f"wrote {', '.join(written)} to {out}/")
    print(f"time: training {wall:.1f} s; greedy test {test_s:.1f} s, statistics {stats_s:.1f} s, "
          f"files and plots {files_s:.1f} s (together {rest:.1f} s, {100 * rest / wall:.0f}% "
          f"of the training)")


def _setup(args, saved=None):
    """The env, config and params the flags ask for (``saved``: a checkpoint's extra,
    whose config and resolution pilot a resumed run keeps)."""
    env = make_env(args.env)
    sets = parse_sets(args.sets)
    kw = dict(selection=args.selection, blocks=args.blocks,
              trials_per_block=args.trials_per_block,
              **({} if args.best is None else {"best": args.best}),
              **({} if args.inference is None else {"inference": args.inference}))
    if args.levels is not None:
        if not actions.is_continuous(env):
            raise ValueError(f"--levels is for an env with continuous actions; {env.name} "
                             f"has discrete commands")
        kw["actions"] = actions.level_points(actions.action_bounds(env),
                                             parse_sets(args.levels, "--levels"))
    config = default_config(env, sets, pilot=False, **kw)      # names a bad flag first
    params = default_params(config, env)                       # (they do not follow the grid)
    if args.no_camera:
        if not hasattr(params.env, "camera"):
            raise ValueError(f"--no-camera is a chase-ball option; {env.name} has no camera")
        params = params.replace(env=params.env.replace(camera=False))
    params = parse_set(args.set, params)                       # a bad --set before any pilot
    pilot = None
    grids = pilot_grids(env, **kw) if sets is None and args.selection == "optimistic" else None
    if saved is not None:          # a resumed run keeps its config and resolution pilot
        cfg = dict(saved["config"])
        config = Config(**{**cfg, "centers": tuple(tuple(r) for r in cfg["centers"])})
        p = saved.get("pilot")
        if p is not None:
            pilot = Pilot(sets=tuple(p["sets"]), candidates=tuple(map(tuple, p["candidates"])),
                          shares=tuple(p["shares"]), learners=p["learners"],
                          seconds=p["seconds"])
            print(f"{pilot.describe()} (from the checkpoint)", flush=True)
        return env, config, params, pilot
    if grids is not None:                                      # optimistic picks its grid
        print(f"resolution pilot: {PILOT_LEARNERS} learners at {grid(grids[0])} (derived) and "
              f"{grid(grids[1])} ...", flush=True)
        pilot = resolution_pilot(env, **kw)
        print(pilot.describe(), flush=True)
        config = default_config(env, sets, **kw)
    return env, config, params, pilot


def _progress(config, done: int = 0):
    """(callback for train, close): a tqdm bar of blocks (``done`` of them already), or a
    line per block."""
    try:
        from tqdm import tqdm
        bar = tqdm(total=config.blocks, initial=done, unit="block", file=sys.stderr,
                   dynamic_ncols=True)
    except ImportError:  # pragma: no cover
        bar = None

    def progress(block, block_out):
        msg = (f"payoff {block_out.payoff.mean():.3f}  success {block_out.success.mean():.3f}")
        if bar is not None:
            bar.set_postfix_str(msg)
            bar.update(1)
        else:
            print(f"block {block + 1}/{config.blocks}: {msg}", file=sys.stderr, flush=True)
    return progress, (bar.close if bar is not None else (lambda: None))


def _train(args, env, config, params, ckpt=None, trackers=()):
    """Trains the learners; the greedy test's program and the figures' rollout compile
    in background threads meanwhile (they would otherwise follow the run). Returns
    (Result, training wall time)."""
    show, close = _progress(config, ckpt.resumed_blocks if ckpt is not None else 0)

    def progress(block, out):
        show(block, out)
        for t in trackers:
            t(block, out)
    t0 = time.perf_counter()
    warm = [warm_evaluate((config, env, args.learners,
                           broadcast_params(params, args.learners, env))),
            _warm_rollout(config, env, params)]
    try:
        result = train(args.seed, config, params, args.learners, env=env, callback=progress,
                       stepping=args.stepping, lanes=args.lanes, checkpoint=ckpt)
    finally:
        close()
    wall = time.perf_counter() - t0
    for thread in warm:
        thread.join()
    return result, wall


def _warm_rollout(config, env, params):
    """Compiles the figures' test-run program (and imports matplotlib) in a thread."""
    def work():
        one = jax.tree.map(lambda x: jax.ShapeDtypeStruct(np.shape(x), np.asarray(
            x).dtype if np.asarray(x).dtype == bool else (np.int32 if np.issubdtype(
                np.asarray(x).dtype, np.integer) else np.float32)), params)
        jit_test_run.lower(jax.ShapeDtypeStruct((2,), jnp.uint32),
                           jax.ShapeDtypeStruct((config.num_rules,), jnp.int32),
                           jax.ShapeDtypeStruct((), jnp.int32), one, config, env).compile()
        try:
            import matplotlib.pyplot  # noqa: F401  (its import takes a second)
        except ImportError:
            pass
    thread = threading.Thread(target=work, daemon=True, name="fqjax-warm-rollout")
    thread.start()
    return thread


def _statistics(result, test_suc) -> dict:
    """Per-block and per-trial means with 95% bootstrap intervals (one bootstrap for
    every column: the same resamples, one matrix product), and the test's rates
    with Wilson intervals."""
    nb = result.config.blocks
    cols = np.concatenate([result.block_mean("payoff"), result.block_mean("success"),
                           result.payoff], axis=1)
    ci = stats.bootstrap_mean_ci(cols)
    both = test_suc.all(axis=1)
    return {"block_pay": tuple(c[:nb] for c in ci), "block_suc": tuple(c[nb:2 * nb] for c in ci),
            "trial_pay": tuple(c[2 * nb:] for c in ci), "both": both,
            "both_ci": stats.wilson_ci(both.sum(), both.size),
            "start_ci": [stats.wilson_ci(test_suc[:, i].sum(), both.size)
                         for i in range(test_suc.shape[1])]}


def _print_results(result, env, figures, wall, resumed_blocks: int = 0):
    block_pay, block_suc = figures["block_pay"], figures["block_suc"]
    start_ci, both_ci, both = figures["start_ci"], figures["both_ci"], figures["both"]
    print("\nblock  mean payoff [95% CI]     success rate [95% CI]")
    for b in range(result.config.blocks):
        print(f"{b + 1:5d}  {block_pay[0][b]:.3f} [{block_pay[1][b]:.3f}, {block_pay[2][b]:.3f}]"
              f"     {block_suc[0][b]:.3f} [{block_suc[1][b]:.3f}, {block_suc[2][b]:.3f}]")
    print("\ngreedy test of each learner's best FCS of the last block (noise on):")
    if len(start_ci) <= 4:
        for i, (r, lo, hi) in enumerate(start_ci):
            print(f"  success from {start_label(env, i)}: {r:.3f} [{lo:.3f}, {hi:.3f}]")
    else:
        rates = [c[0] for c in start_ci]
        print(f"  success per test start ({len(rates)} random starts): mean {np.mean(rates):.3f}, "
              f"min {min(rates):.3f}, max {max(rates):.3f}")
    what = "BOTH poses" if len(start_ci) == 2 else f"ALL {len(start_ci)} test starts"
    print(f"  success from {what}: {both_ci[0]:.3f} [{both_ci[1]:.3f}, "
          f"{both_ci[2]:.3f}] of {both.size} learners")
    steps = int(result.steps[:, resumed_blocks * result.config.trials_per_block:].sum())
    here = f" (blocks {resumed_blocks + 1}-{result.config.blocks}, resumed)" \
        if resumed_blocks else ""
    print(f"\n{steps:,} live learner-steps{here} in {wall:.1f} s ({steps / max(wall, 1e-9):,.0f}"
          f" per s, compile included)")
    if result.retest_steps is not None:
        print(f"  of which the re-test that picks each learner's best FCS (best=retest: each "
              f"distinct FCS of the last block once): {int(result.retest_steps.sum()):,} env "
              f"steps")


def _summary(args, env, config, params, figures, rep, wall, test_s, stats_s, steps,
             pilot=None) -> dict:
    """summary.json: the command, versions, settings, the test's rates, the times."""
    block_pay, both_ci = figures["block_pay"], figures["both_ci"]
    return {
        "command": command_line(args),
        "versions": {"fqjax": __version__, "jax": jax.__version__, "jaxlib": jaxlib.__version__},
        "representative": rep,
        "learners": args.learners, "seed": args.seed, "env": spec(env),
        "config": dataclasses.asdict(config),
        "params": jax.tree.map(lambda x: np.asarray(x).tolist(), dataclasses.asdict(params)),
        "test_success_all": {"rate": both_ci[0], "ci95": both_ci[1:]},
        "test_success_per_start": [{"rate": c[0], "ci95": c[1:]} for c in figures["start_ci"]],
        "final_block_payoff": {"mean": float(block_pay[0][-1]),
                               "ci95": [float(block_pay[1][-1]), float(block_pay[2][-1])]},
        "wall_s": wall, "test_s": test_s, "stats_s": stats_s, "live_learner_steps": steps,
        "resolution_pilot": None if pilot is None else dataclasses.asdict(pilot),
    }


def _write_run(out, result, env, figures, summary, test_pay, test_suc, rep):
    """The tables, summary, the loadable run, the test, the representative's FCS and
    the population's rule counts; returns the names written."""
    config, block_pay, block_suc = result.config, figures["block_pay"], figures["block_suc"]
    files.write_csv(out / "blocks.csv",
                    ["block", "payoff", "payoff_lo", "payoff_hi", "success", "success_lo",
                     "success_hi"],
                    [[b + 1, *(float(s[b]) for s in block_pay),
                      *(float(s[b]) for s in block_suc)] for b in range(config.blocks)])
    files.write_csv(out / "trials.csv", ["trial", "payoff", "payoff_lo", "payoff_hi"],
                    [[t + 1, *(float(s[t]) for s in figures["trial_pay"])]
                     for t in range(config.num_trials)])
    files.write_json(out / "summary.json", summary)
    result.save(out / "result.npz")       # fqjax.load_result reads it; train(init=) continues
    with files.atomic_path(out / "test.npz") as tmp:
        with files._open(tmp, "wb") as f:
            np.savez_compressed(f, test_payoff=test_pay, test_success=test_suc)
    save_fcs(out / "fcs.json", result, rep)
    counts = rules.population_summary(result.best_fcs, config.num_actions)
    table = rules.rule_table(deploy.load(out / "fcs.json"))
    names = actions.command_names(env, config)
    files.write_csv(out / "rules_population.csv", ["rule", "if", *names],
                    [[m, f'"{table[m]["if"]}"', *counts[m].tolist()] for m in range(len(counts))])
    return ["blocks.csv", "trials.csv", "summary.json", "result.npz", "test.npz", "fcs.json",
            "rules_population.csv"]


def _figures(out, result, env, figures, rep, learners):
    """The learning curve, the representative's test runs, partitions and policy map
    (needs matplotlib); returns the names written."""
    try:
        from fqjax.app import figures as draw
    except ImportError as err:  # pragma: no cover
        print(f"(no plots: {err})")
        return []
    config, i = result.config, rep
    fcs = deploy.load(out / "fcs.json")
    written = []
    try:
        draw.learning_curve(out / "learning_curve.png", figures["trial_pay"],
                            figures["block_pay"], config.trials_per_block,
                            title=f"{env.name}, {config.selection}, {learners} learners "
                                  "(mean, 95% CI)")
        p_i = jax.tree.map(lambda x: np.asarray(x)[i], result.params)
        n_show = min(env.num_test_starts, 3)
        rolls = [jax.device_get(jit_test_run(test_key(result, i, j), result.best_fcs[i],
                                             np.int32(j), p_i, config, env))
                 for j in range(n_show)]
        labels = [start_label(env, j) for j in range(n_show)]
        title = f"best FCS of learner {i} (representative), greedy test"
        if hasattr(env, "test_poses"):
            draw.trajectories(out / "trajectories.png", rolls, p_i.env, labels, title=title)
            written.append("trajectories.png")
        else:
            draw.observation_traces(out / "observations.png", rolls, env.obs_names, labels,
                                    title=title + " runs")
            written.append("observations.png")
        draw.membership_functions(out / "memberships.png", fcs)
        draw.policy_map(out / "policy.png", fcs,
                        title=f"best FCS of learner {i}: command over "
                              f"({fcs.inputs[0]}, {fcs.inputs[min(1, len(fcs.inputs) - 1)]})")
        written += ["learning_curve.png", "memberships.png", "policy.png"]
    except ImportError as err:
        print(f"(no plots: {err})")
    return written
