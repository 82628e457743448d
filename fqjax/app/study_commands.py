"""``fqjax sweep``, ``fqjax seeds``, ``fqjax tune`` and ``fqjax plot``: studies from the
command line, with a progress bar, over one or several hosts."""
from __future__ import annotations

import sys
import time
from pathlib import Path

from fqjax import files


def distributed(args):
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


def run_sweep(spec, out, what, log=None):
    """Runs a parsed sweep with a progress bar (``log``: a
    :class:`fqjax.log.studies.StudyLog` for ``--log``); returns the results path (None
    when other processes of a multi-host run still hold chunks)."""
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
    steps, learners_done = [0], [0]

    def progress(n, units, learners, live_steps):
        steps[0] += live_steps
        learners_done[0] += learners
        rate = steps[0] / max(time.perf_counter() - t0, 1e-9)
        if bar is not None:
            bar.set_postfix_str(f"chunk {n}/{units}, {rate / 1e6:.2f} M learner-steps/s")
            bar.update(learners)
        if log is not None:
            log.progress(n, units, learners_done[0], rate)

    path = sweeps.run(spec, out, progress, on_chunk=None if log is None else log.chunk)
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - t0
    print(f"{steps[0]:,} live learner-steps run in {wall:.1f} s", flush=True)
    if path is None:
        print("chunks of other processes are still running; the last process to finish "
              "writes the tables")
    return path


def sweep(args) -> bool:
    """``fqjax sweep FILE``; returns whether this process wrote the tables."""
    from fqjax.studies import sweeps
    spec = sweeps.load(args.file)
    distributed(args)
    path = run_sweep(spec, args.out, f"fqjax sweep {args.file}", getattr(args, "study_log", None))
    if path is None:
        return False
    print(Path(args.out, "summary.csv").read_text(), end="")
    print(f"wrote {path.name}, learners.csv, curves.csv, summary.csv, manifest.json "
          f"to {args.out}/ (fqjax plot {args.out} draws them)")
    return True


def tune(args) -> bool:
    """``fqjax tune FILE``; returns whether this process wrote the outputs."""
    from fqjax.studies import tune
    spec = tune.load(args.file)
    print(f"fqjax tune {args.file}: {spec.trials} configurations x {spec.seeds} seeds, batches "
          f"of {spec.batch} ({spec.sampler}, pruner {spec.pruner}) -> {args.out}/", flush=True)
    study_log = getattr(args, "study_log", None)
    summary = tune.run(spec, args.out, args.storage, log=lambda line: print(line, flush=True),
                       on_batch=None if study_log is None else study_log.batch)
    if summary is None:
        return False
    plots = [k for k, v in summary["plots"].items() if v == "written"]
    print(f"wrote trials.csv, confirm/, best.toml, best_set.txt, summary.json"
          f"{''.join(', ' + p for p in plots)} to {args.out}/")
    return True


def seeds(args) -> bool:
    """``fqjax seeds``: a seed study (``--vs``: two configurations compared on the same
    seeds); returns whether this process wrote the report."""
    from fqjax.studies import seeds
    set_kw = seeds.parse_assignments(args.set, "--set")
    if args.selection:
        set_kw["selection"] = args.selection
    vs_kw = seeds.parse_assignments(args.vs, "--vs")
    spec = seeds.study(args.learners, args.seed, args.chunk, set_kw, vs_kw, env=args.env)
    distributed(args)
    if run_sweep(spec, args.out, "fqjax seeds", getattr(args, "study_log", None)) is None:
        return False
    rep = seeds.report(args.out)
    files.write_json(Path(args.out, "report.json"), rep)
    print(seeds.format_report(rep), end="")
    written = ["report.json"]
    if not args.no_plots:
        try:
            from fqjax.studies.figures import plot
            written += [str(p.relative_to(args.out)) for p in plot(args.out)]
        except ImportError as err:
            print(f"(no plots: {err})")
    print(f"wrote {', '.join(written)} and the sweep tables to {args.out}/")
    return True


def plot(args) -> bool:
    """``fqjax plot DIR``: a sweep folder's figures."""
    from fqjax.studies.figures import plot
    for p in plot(args.dir, args.format):
        print(p)
    return False
