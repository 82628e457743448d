"""The ``fqjax`` command line: ``fqjax train`` runs the paper's experiment."""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np


def _parse_set(items, params):
    """Applies ``--set name=value`` (``env.name`` for environment numbers)."""
    from fqjax.studies.seeds import parse_assignments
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


def _start_label(env, i):
    """A test start's name: chase-ball's poses by their numbers, else its index."""
    poses = getattr(env, "test_poses", None)
    if poses is not None:
        x, y, h = poses[i]
        return f"pose {'AB'[i] if i < 2 else i} ({x:g}, {y:g}, {np.degrees(h):+.0f} deg)"
    return f"test start {i + 1}"


def _train(args) -> int:
    import jax

    from fqjax import io
    from fqjax.config import default_params
    from fqjax.env import make_env, spec
    from fqjax.greedy import jit_test_run
    from fqjax.partitions import default_config
    from fqjax.studies import stats
    from fqjax.trainer import evaluate, train

    env = make_env(args.env)
    config = default_config(env, selection=args.selection, blocks=args.blocks,
                            trials_per_block=args.trials_per_block, best=args.best)
    params = default_params(config, env)
    if args.no_camera:
        if not hasattr(params.env, "camera"):
            raise ValueError(f"--no-camera is a chase-ball option; {env.name} has no camera")
        params = params.replace(env=params.env.replace(camera=False))
    params = _parse_set(args.set, params)
    out = Path(args.out)
    camera = (f", camera={'on' if bool(params.env.camera) else 'off'}"
              if hasattr(params.env, "camera") else "")
    print(f"fqjax train: {env.name}, {args.learners} learners, seed {args.seed}, "
          f"selection={config.selection}{camera}, {config.blocks} blocks x "
          f"{config.trials_per_block} trials -> {out}/", flush=True)

    try:
        from tqdm import tqdm
        bar = tqdm(total=config.blocks, unit="block", file=sys.stderr, dynamic_ncols=True)
    except ImportError:  # pragma: no cover
        bar = None

    def progress(block, block_out):
        msg = (f"payoff {block_out.payoff.mean():.3f}  success {block_out.success.mean():.3f}")
        if bar is not None:
            bar.set_postfix_str(msg)
            bar.update(1)
        else:
            print(f"block {block + 1}/{config.blocks}: {msg}", file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    # The greedy test's program and the figures' rollout compile in a background
    # thread while the learners train (they would otherwise follow the run).
    from fqjax.trainer import broadcast_params, warm_evaluate
    warm = [warm_evaluate((config, env, args.learners, broadcast_params(params, args.learners,
                                                                        env)))]
    warm.append(_warm_rollout(config, env, params))
    result = train(args.seed, config, params, args.learners, env=env, callback=progress)
    wall = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    t1 = time.perf_counter()
    for thread in warm:
        thread.join()
    test_pay, test_suc = evaluate(result)
    test_s = time.perf_counter() - t1

    t2 = time.perf_counter()
    # One bootstrap for every column (the same resamples; one matrix product).
    nb = config.blocks
    cols = np.concatenate([result.block_mean("payoff"), result.block_mean("success"),
                           result.payoff], axis=1)
    ci = stats.bootstrap_mean_ci(cols)
    block_pay = tuple(c[:nb] for c in ci)
    block_suc = tuple(c[nb:2 * nb] for c in ci)
    trial_pay = tuple(c[2 * nb:] for c in ci)
    both = test_suc.all(axis=1)
    both_ci = stats.wilson_ci(both.sum(), both.size)
    start_ci = [stats.wilson_ci(test_suc[:, i].sum(), both.size)
                for i in range(test_suc.shape[1])]
    stats_s = time.perf_counter() - t2

    print("\nblock  mean payoff [95% CI]     success rate [95% CI]")
    for b in range(config.blocks):
        print(f"{b + 1:5d}  {block_pay[0][b]:.3f} [{block_pay[1][b]:.3f}, {block_pay[2][b]:.3f}]"
              f"     {block_suc[0][b]:.3f} [{block_suc[1][b]:.3f}, {block_suc[2][b]:.3f}]")
    steps = int(result.steps.sum())
    print("\ngreedy test of each learner's best FCS of the last block (noise on):")
    if len(start_ci) <= 4:
        for i, (r, lo, hi) in enumerate(start_ci):
            print(f"  success from {_start_label(env, i)}: {r:.3f} [{lo:.3f}, {hi:.3f}]")
    else:
        rates = [c[0] for c in start_ci]
        print(f"  success per test start ({len(rates)} random starts): mean {np.mean(rates):.3f}, "
              f"min {min(rates):.3f}, max {max(rates):.3f}")
    what = "BOTH poses" if len(start_ci) == 2 else f"ALL {len(start_ci)} test starts"
    print(f"  success from {what}: {both_ci[0]:.3f} [{both_ci[1]:.3f}, "
          f"{both_ci[2]:.3f}] of {both.size} learners")
    print(f"\n{steps:,} live learner-steps in {wall:.1f} s ({steps / wall:,.0f} per s, "
          f"compile included)")
    t3 = time.perf_counter()

    # Numbers behind the figures, then the figures.
    io.write_csv(out / "blocks.csv",
                 ["block", "payoff", "payoff_lo", "payoff_hi", "success", "success_lo",
                  "success_hi"],
                 [[b + 1, *(float(s[b]) for s in block_pay), *(float(s[b]) for s in block_suc)]
                  for b in range(config.blocks)])
    io.write_csv(out / "trials.csv", ["trial", "payoff", "payoff_lo", "payoff_hi"],
                 [[t + 1, *(float(s[t]) for s in trial_pay)] for t in range(config.num_trials)])
    import jaxlib

    from fqjax import __version__
    summary = {
        "command": "fqjax " + " ".join(sys.argv[1:]) if args.argv is None else
        "fqjax " + " ".join(args.argv),
        "versions": {"fqjax": __version__, "jax": jax.__version__, "jaxlib": jaxlib.__version__},
        "representative": None,
        "learners": args.learners, "seed": args.seed, "env": spec(env),
        "config": dataclasses.asdict(config),
        "params": jax.tree.map(lambda x: np.asarray(x).tolist(), dataclasses.asdict(params)),
        "test_success_all": {"rate": both_ci[0], "ci95": both_ci[1:]},
        "test_success_per_start": [{"rate": c[0], "ci95": c[1:]} for c in start_ci],
        "final_block_payoff": {"mean": float(block_pay[0][-1]),
                               "ci95": [float(block_pay[1][-1]), float(block_pay[2][-1])]},
        "wall_s": wall, "test_s": test_s, "stats_s": stats_s, "live_learner_steps": steps,
    }
    rep = _representative(test_pay, test_suc)
    summary["representative"] = rep
    io.write_json(out / "summary.json", summary)
    result.save(out / "result.npz")       # fqjax.load_result reads it; train(init=) continues
    with io.atomic_path(out / "test.npz") as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, test_payoff=test_pay, test_success=test_suc)
    from fqjax.portable import rules
    rules.save_fcs(out / "fcs.json", result, rep)
    counts = rules.population_summary(result.best_fcs, config.num_actions)
    fcs = rules.deploy.load(out / "fcs.json")
    table = rules.rule_table(fcs)
    io.write_csv(out / "rules_population.csv", ["rule", "if", *env.command_names],
                 [[m, f'"{table[m]["if"]}"', *counts[m].tolist()] for m in range(len(counts))])
    written = ["blocks.csv", "trials.csv", "summary.json", "result.npz", "test.npz", "fcs.json",
               "rules_population.csv"]
    try:
        from fqjax import plots
        plots.learning_curve(out / "learning_curve.png", trial_pay, block_pay,
                             config.trials_per_block,
                             title=f"{env.name}, {config.selection}, {args.learners} learners "
                                   "(mean, 95% CI)")
        i = rep
        p_i = jax.tree.map(lambda x: np.asarray(x)[i], result.params)
        n_show = min(env.num_test_starts, 3)
        rolls = [jax.device_get(jit_test_run(_test_key(result, i, j), result.best_fcs[i],
                                             np.int32(j), p_i, config, env))
                 for j in range(n_show)]
        labels = [_start_label(env, j) for j in range(n_show)]
        if hasattr(env, "test_poses"):
            plots.trajectories(out / "trajectories.png", rolls, p_i.env, labels,
                               title=f"best FCS of learner {i} (representative), greedy test")
            written.append("trajectories.png")
        else:
            plots.observation_traces(out / "observations.png", rolls, env.obs_names, labels,
                                     title=f"best FCS of learner {i} (representative), "
                                           "greedy test runs")
            written.append("observations.png")
        plots.membership_functions(out / "memberships.png", fcs)
        plots.policy_map(out / "policy.png", fcs,
                         title=f"best FCS of learner {i}: command over "
                               f"({fcs.inputs[0]}, {fcs.inputs[min(1, len(fcs.inputs) - 1)]})")
        written += ["learning_curve.png", "memberships.png", "policy.png"]
    except ImportError as err:
        print(f"(no plots: {err})")
    files_s = time.perf_counter() - t3
    rest = test_s + stats_s + files_s
    print(f"wrote {', '.join(written)} to {out}/")
    print(f"time: training {wall:.1f} s; greedy test {test_s:.1f} s, statistics {stats_s:.1f} s, "
          f"files and plots {files_s:.1f} s (together {rest:.1f} s, {100 * rest / wall:.0f}% "
          f"of the training)")
    _maybe_report(args, out)
    return 0


def _maybe_report(args, out):
    if getattr(args, "report", False):
        from fqjax.report import write_report
        t0 = time.perf_counter()
        path = write_report(out)
        print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB, {time.perf_counter() - t0:.1f} s)")


def _warm_rollout(config, env, params):
    """Compiles the figures' test-run program (and imports matplotlib) in a thread."""
    import threading

    import jax
    import jax.numpy as jnp

    def work():
        from fqjax.greedy import jit_test_run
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


def _test_key(result, i, run):
    """The key of learner i's greedy-test run ``run`` (as ``fqjax.evaluate``)."""
    from fqjax import keys
    return keys.test_key(result.learner_key(i), run)


def _distributed(args):
    """``jax.distributed.initialize`` from the flags (or, with ``--distributed``
    alone, from the cluster's environment: SLURM, Open MPI, TPU pods)."""
    if not (args.distributed or args.coordinator or args.num_processes is not None):
        return
    import jax
    kw = {}
    if args.coordinator:
        kw["coordinator_address"] = args.coordinator
    if args.num_processes is not None:
        kw["num_processes"] = args.num_processes
    if args.process_id is not None:
        kw["process_id"] = args.process_id
    jax.distributed.initialize(**kw)


def _run_sweep(spec, out, what):
    """Runs a parsed sweep with a progress bar; returns the results path (None when
    other processes of a multi-host run still hold chunks)."""
    from fqjax.studies import sweeps
    total = len(spec.configs) * spec.seeds
    print(f"{what}: {len(spec.configs)} configuration(s) x {spec.seeds} seeds "
          f"= {total:,} learners -> {out}/", flush=True)
    try:
        from tqdm import tqdm
        bar = tqdm(total=total, unit="learner", file=sys.stderr, dynamic_ncols=True)
    except ImportError:  # pragma: no cover
        bar = None
    t0 = time.perf_counter()
    steps = [0]

    def progress(n, units, learners, live_steps):
        steps[0] += live_steps
        rate = steps[0] / max(time.perf_counter() - t0, 1e-9)
        if bar is not None:
            bar.set_postfix_str(f"chunk {n}/{units}, {rate / 1e6:.2f} M learner-steps/s")
            bar.update(learners)

    path = sweeps.run(spec, out, progress)
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - t0
    print(f"{steps[0]:,} live learner-steps run in {wall:.1f} s", flush=True)
    if path is None:
        print("chunks of other processes are still running; the last process to finish "
              "writes the tables")
    return path


def _sweep(args) -> int:
    from fqjax.studies import sweeps
    spec = sweeps.load(args.file)
    _distributed(args)
    path = _run_sweep(spec, args.out, f"fqjax sweep {args.file}")
    if path is not None:
        print(Path(args.out, "summary.csv").read_text(), end="")
        print(f"wrote {path.name}, learners.csv, curves.csv, summary.csv, manifest.json "
              f"to {args.out}/ (fqjax plot {args.out} draws them)")
        _maybe_report(args, args.out)
    return 0


def _tune(args) -> int:
    from fqjax.studies import tune
    spec = tune.load(args.file)
    print(f"fqjax tune {args.file}: {spec.trials} configurations x {spec.seeds} seeds, batches "
          f"of {spec.batch} ({spec.sampler}, pruner {spec.pruner}) -> {args.out}/", flush=True)
    summary = tune.run(spec, args.out, args.storage, log=lambda line: print(line, flush=True))
    if summary is not None:
        plots = [k for k, v in summary["plots"].items() if v == "written"]
        print(f"wrote trials.csv, confirm/, best.toml, best_set.txt, summary.json"
              f"{''.join(', ' + p for p in plots)} to {args.out}/")
        _maybe_report(args, args.out)
    return 0


def _seeds(args) -> int:
    from fqjax import io
    from fqjax.studies import seeds
    set_kw = seeds.parse_assignments(args.set, "--set")
    if args.selection:
        set_kw["selection"] = args.selection
    vs_kw = seeds.parse_assignments(args.vs, "--vs")
    spec = seeds.study(args.learners, args.seed, args.chunk, set_kw, vs_kw, env=args.env)
    _distributed(args)
    if _run_sweep(spec, args.out, "fqjax seeds") is None:
        return 0
    rep = seeds.report(args.out)
    io.write_json(Path(args.out, "report.json"), rep)
    print(seeds.format_report(rep), end="")
    written = ["report.json"]
    if not args.no_plots:
        try:
            from fqjax.studies.plots import plot
            written += [str(p.relative_to(args.out)) for p in plot(args.out)]
        except ImportError as err:
            print(f"(no plots: {err})")
    print(f"wrote {', '.join(written)} and the sweep tables to {args.out}/")
    _maybe_report(args, args.out)
    return 0


def _plot(args) -> int:
    from fqjax.studies.plots import plot
    for p in plot(args.dir, args.format):
        print(p)
    return 0


def _rules(args) -> int:
    from fqjax.portable import deploy, rules
    fcs = deploy.load(args.file)
    if args.format == "fll":
        print(rules.to_fll(fcs), end="")
    else:
        print(rules.format_table(rules.rule_table(fcs, args.sort), args.format), end="")
    return 0


def _representative(test_pay, test_suc):
    """The learner whose best FCS succeeds from both poses with the median test payoff
    (or, if none does, the one with the highest mean test payoff)."""
    mean = test_pay.mean(axis=1)
    ok = np.flatnonzero(test_suc.all(axis=1))
    if ok.size == 0:
        return int(np.argmax(mean))
    return int(ok[np.argsort(mean[ok])[ok.size // 2]])


def main(argv=None) -> int:
    from fqjax.config import MODES  # importing fqjax gives JAX one CPU device per core
    parser = argparse.ArgumentParser(prog="fqjax", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="train the paper's chase-ball experiment")
    t.add_argument("--env", default="chase_ball",
                   help="the task: chase_ball (default) or a gymnax id, e.g. CartPole-v1")
    t.add_argument("--learners", type=int, default=1000, help="independent learners (1000)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", default="runs/train", help="output folder (runs/train)")
    t.add_argument("--selection", choices=MODES["selection"], default="paper")
    t.add_argument("--best", choices=MODES["best"], default="payoff")
    t.add_argument("--blocks", type=int, default=30)
    t.add_argument("--trials-per-block", type=int, default=10)
    t.add_argument("--no-camera", action="store_true", help="turn the camera model off")
    t.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a param, e.g. --set nu=50 --set env.fov=0.6")
    b = sub.add_parser("bench", help="throughput, compile time and memory of the trainer")
    b.add_argument("--env", action="append", default=None, metavar="NAME",
                   help="also measure these envs (learner-steps/s at 4096 learners); "
                        "repeatable, e.g. --env CartPole-v1")
    b.add_argument("--sizes", default="1,16,256,1024,4096,16384,65536",
                   help="learner counts, comma-separated")
    b.add_argument("--repeats", type=int, default=5)
    b.add_argument("--out", default="bench.json", help="JSON output (bench.json)")
    b.add_argument("--protocol-learners", type=int, default=10000,
                   help="learners for the end-to-end full-protocol timing (0: skip)")
    sw = sub.add_parser("sweep", help="run (or resume) a declarative sweep file")
    sw.add_argument("file", help="a sweep file, e.g. sweeps/selection.toml")
    sw.add_argument("--out", required=True, help="results folder (resumed if it exists)")
    s = sub.add_parser("seeds", help="a seed study of the paper protocol (resumable); "
                       "--vs compares a second configuration")
    s.add_argument("--env", default="chase_ball", help="the task (chase_ball or a gymnax id)")
    s.add_argument("--learners", type=int, default=1000, help="learners per configuration")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--chunk", type=int, default=2048, help="learners per chunk (2048)")
    s.add_argument("--out", default="runs/seeds", help="results folder (resumed if it exists)")
    s.add_argument("--selection", choices=MODES["selection"], default=None)
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="change the base configuration: a Config field, a param or env.NAME")
    s.add_argument("--vs", action="append", default=[], metavar="KEY=VALUE",
                   help="compare with the base changed so, e.g. --vs selection=egreedy")
    s.add_argument("--no-plots", action="store_true")
    for p in (sw, s):
        g = p.add_argument_group("several hosts (jax.distributed; see the README)")
        g.add_argument("--distributed", action="store_true",
                       help="jax.distributed.initialize() from the cluster environment")
        g.add_argument("--coordinator", default=None, metavar="HOST:PORT")
        g.add_argument("--num-processes", type=int, default=None)
        g.add_argument("--process-id", type=int, default=None)
    tu = sub.add_parser("tune", help="a hyperparameter search on Optuna: resumable, shared by "
                        "several processes or hosts (docs/tune.md)")
    tu.add_argument("file", help="a tune file, e.g. sweeps/tune_cartpole_optimistic.toml")
    tu.add_argument("--out", required=True, help="study folder (resumed or joined if it exists)")
    tu.add_argument("--storage", default=None, metavar="URL",
                    help="an Optuna database URL shared by several hosts, e.g. "
                         "postgresql://user@host/db (default: OUT/study.db, SQLite)")
    pl = sub.add_parser("plot", help="draw a sweep folder: curves, heatmaps, distributions")
    pl.add_argument("dir", help="a folder written by fqjax sweep or fqjax seeds")
    pl.add_argument("--format", default="png", choices=["png", "pdf", "svg"])
    rp = sub.add_parser("report", help="write DIR/report.html: one self-contained page of a "
                        "train folder or a sweep / seed study, test runs animated")
    rp.add_argument("dir", help="a folder written by fqjax train, sweep or seeds")
    an = sub.add_parser("animate", help="a saved FCS's greedy test runs as an animated GIF")
    an.add_argument("file", help="a portable FCS file, e.g. runs/train/fcs.json")
    an.add_argument("--out", default="run.gif", help="output file (.gif, or .mp4 with ffmpeg)")
    an.add_argument("--fps", type=int, default=12)
    for q in (t, sw, s, tu):
        q.add_argument("--report", action="store_true", help="also write OUT/report.html")
    r = sub.add_parser("rules", help="print a saved FCS (fcs.json) as linguistic rules")
    r.add_argument("file", help="a portable FCS file, e.g. runs/paper/fcs.json")
    r.add_argument("--sort", choices=["rule", "fitness", "q", "dq", "fired"], default=None)
    r.add_argument("--format", choices=["text", "md", "csv", "fll"], default="text",
                   help="fll: the controller in the fuzzylite language")
    args = parser.parse_args(argv)
    args.argv = argv
    if args.command in ("sweep", "seeds", "plot", "tune"):
        from fqjax.studies.results import ResultsError
        from fqjax.studies.sweeps import SweepError
        try:
            return {"sweep": _sweep, "seeds": _seeds, "plot": _plot,
                    "tune": _tune}[args.command](args)
        except (SweepError, ResultsError) as err:
            print(f"fqjax: error: {err}", file=sys.stderr)
            return 2
    if args.command in ("report", "animate"):
        from fqjax.portable.deploy import FCSFileError
        from fqjax.result_file import ResultFileError
        try:
            if args.command == "report":
                from fqjax.report import write_report
                path = write_report(args.dir)
            else:
                from fqjax.animate import animate
                path = animate(args.file, args.out, fps=args.fps)
        except (FCSFileError, ResultFileError, ValueError, OSError) as err:
            print(f"fqjax: error: {err}", file=sys.stderr)
            return 2
        print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB)")
        return 0
    if args.command == "rules":
        from fqjax.portable.deploy import FCSFileError
        try:
            return _rules(args)
        except (FCSFileError, ValueError) as err:
            print(f"fqjax: error: {err}", file=sys.stderr)
            return 2
    if args.command == "bench":
        from fqjax.bench import run_bench
        run_bench([int(x) for x in args.sizes.split(",")], args.repeats, out=args.out,
                  protocol_learners=args.protocol_learners, envs=args.env or ())
        return 0
    try:
        if args.learners < 1:
            raise ValueError(f"--learners must be >= 1, got {args.learners}")
        return _train(args)
    except (ValueError, TypeError) as err:
        print(f"fqjax: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
