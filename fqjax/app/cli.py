"""The ``fqjax`` command line: argparse and dispatch (one module per command's work:
:mod:`~fqjax.app.train_command`, :mod:`~fqjax.app.study_commands`,
:mod:`~fqjax.app.report`, :mod:`~fqjax.app.animate`, :mod:`~fqjax.app.bench`).
``fqjax train`` runs the paper's experiment."""
from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from fqjax.config import MODES  # importing fqjax gives JAX one CPU device per core


def _train_parser(sub):
    t = sub.add_parser("train", help="train the paper's chase-ball experiment")
    t.add_argument("--env", default="chase_ball",
                   help="the task: chase_ball (default) or a gymnax id, e.g. CartPole-v1")
    t.add_argument("--learners", type=int, default=1000, help="independent learners (1000)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", default="runs/train", help="output folder (runs/train)")
    t.add_argument("--selection", choices=MODES["selection"], default="paper")
    t.add_argument("--best", choices=MODES["best"], default=None,
                   help="how the best FCS of the last block is picked (default: payoff; "
                        "optimistic from random starts: retest)")
    t.add_argument("--blocks", type=int, default=30)
    t.add_argument("--trials-per-block", type=int, default=10)
    t.add_argument("--no-camera", action="store_true", help="turn the camera model off")
    t.add_argument("--sets", default=None, metavar="N[,N...]",
                   help="fuzzy sets per input, one count for every input or one per input, "
                        "e.g. --sets 4 or --sets 4,6 (default: the env's own partitions; for "
                        "optimistic the count derived from the inputs, commands and trials)")
    t.add_argument("--inference", choices=("vote", "max", "blend"), default=None,
                   help="how the rules' picks make the command (default: vote; blend for an "
                        "env with continuous actions: the mix of the picks)")
    t.add_argument("--levels", default=None, metavar="N[,N...]",
                   help="an env with continuous actions: command levels per action "
                        "dimension, spread over its bounds (default 3)")
    t.add_argument("--stepping", choices=("lockstep", "lanes"), default="lockstep",
                   help="lockstep (default): a chunk's learners run each trial together; "
                        "lanes: learners never wait for each other (faster where trials "
                        "end at different times, e.g. CartPole-v1; same results)")
    t.add_argument("--lanes", type=int, default=None,
                   help="with --stepping lanes: learners stepped at once per device (128)")
    t.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a param, e.g. --set nu=50 --set env.fov=0.6")
    t.add_argument("--checkpoint-every", type=int, default=None, metavar="N",
                   help="save the run in --out every N blocks (default: after a block once "
                        "a minute has passed since the last save; 0: only after the last "
                        "block and on Ctrl-C); the same command on a folder holding an "
                        "unfinished run resumes it, bit for bit")
    return t


def _bench_parser(sub):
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
    b.add_argument("--selection", choices=MODES["selection"], default="optimistic",
                   help="the --env rows' mode, at each env's defaults (optimistic)")
    b.add_argument("--last-block-learners", type=int, default=1024,
                   help="the --env rows' last-block learners, trained through the blocks "
                        "before it first (0: fresh learners only)")


def _study_parsers(sub):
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
    return sw, s, tu


def _file_parsers(sub):
    rp = sub.add_parser("report", help="write DIR/report.html: one self-contained page of a "
                        "train folder or a sweep / seed study, test runs animated")
    rp.add_argument("dir", help="a folder written by fqjax train, sweep or seeds")
    an = sub.add_parser("animate", help="a saved FCS's greedy test runs as an animated GIF")
    an.add_argument("file", help="a portable FCS file, e.g. runs/train/fcs.json")
    an.add_argument("--out", default="run.gif", help="output file (.gif, or .mp4 with ffmpeg)")
    an.add_argument("--fps", type=int, default=12)
    r = sub.add_parser("rules", help="print a saved FCS (fcs.json) as linguistic rules")
    r.add_argument("file", help="a portable FCS file, e.g. runs/paper/fcs.json")
    r.add_argument("--sort", choices=["rule", "fitness", "q", "dq", "fired"], default=None)
    r.add_argument("--format", choices=["text", "md", "csv", "fll"], default="text",
                   help="fll: the controller in the fuzzylite language")


def parser() -> argparse.ArgumentParser:
    """The ``fqjax`` argument parser (every subcommand)."""
    p = argparse.ArgumentParser(prog="fqjax", description="The fqjax command line: "
                                "``fqjax train`` runs the paper's experiment.")
    sub = p.add_subparsers(dest="command", required=True)
    t = _train_parser(sub)
    _bench_parser(sub)
    sw, s, tu = _study_parsers(sub)
    _file_parsers(sub)
    for q in (t, sw, s, tu):
        q.add_argument("--report", action="store_true", help="also write OUT/report.html")
        q.add_argument("--log", action="append", default=[],
                       choices=("mlflow", "tensorboard", "wandb"),
                       help="also log the run to a tracker (repeatable): its params, every "
                            "block's payoff and success while it runs, the outputs at the end "
                            "(MLflow: OUT/mlflow.db; TensorBoard: OUT/tensorboard; W&B: "
                            "OUT/wandb, offline unless logged in); pip install 'fqjax[track]'")
        q.add_argument("--tracking-uri", default=None,
                       help="with --log mlflow: an MLflow server (default: OUT/mlflow.db)")
    return p


def _studies(args) -> int:
    from fqjax.app import study_commands
    from fqjax.app.report import report_if_asked
    from fqjax.studies.sweeps import SweepError
    from fqjax.studies.tables import ResultsError
    try:
        args.study_log = _study_log(args)
    except (ValueError, ImportError) as err:
        print(f"fqjax: error: {err}", file=sys.stderr)
        return 2
    from fqjax.log import closing
    trackers = [] if args.study_log is None else args.study_log.trackers
    try:
        with closing(trackers):
            if getattr(study_commands, args.command)(args):
                report_if_asked(args, args.out)
                if args.study_log is not None:
                    args.study_log.finish(args.out)
    except (SweepError, ResultsError) as err:
        print(f"fqjax: error: {err}", file=sys.stderr)
        return 2
    return 0


def _study_log(args):
    """``--log``'s trackers for a study, its command and flags logged (None without)."""
    if not getattr(args, "log", None):
        return None
    from fqjax.log import open_trackers
    from fqjax.log.studies import StudyLog
    trackers = open_trackers(args.log, args.out, tracking_uri=args.tracking_uri,
                             run_name=f"{args.command} {Path(args.out).name}")
    flags = {f"flag.{k}": v if isinstance(v, (int, float, str, bool)) else str(v)
             for k, v in vars(args).items() if k not in ("log", "tracking_uri", "argv")}
    from fqjax.app.train_command import command_line
    for t in trackers:
        t.log_run(command=command_line(args), **flags)
    return StudyLog(trackers)


def _files(args) -> int:
    from fqjax.portable.deploy import FCSFileError
    from fqjax.results.files import ResultFileError
    try:
        if args.command == "report":
            from fqjax.app.report import write_report
            path = write_report(args.dir)
        else:
            from fqjax.app.animate import animate
            path = animate(args.file, args.out, fps=args.fps)
    except (FCSFileError, ResultFileError, ValueError, OSError) as err:
        print(f"fqjax: error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB)")
    return 0


def _rules(args) -> int:
    from fqjax.portable import deploy, rules
    try:
        fcs = deploy.load(args.file)
        if args.format == "fll":
            print(rules.to_fll(fcs), end="")
        else:
            print(rules.format_table(rules.rule_table(fcs, args.sort), args.format), end="")
    except (deploy.FCSFileError, ValueError) as err:
        print(f"fqjax: error: {err}", file=sys.stderr)
        return 2
    return 0


def _train(args) -> int:
    from fqjax.app import train_command
    from fqjax.results.checkpoint import Interrupted
    try:
        if args.learners < 1:
            raise ValueError(f"--learners must be >= 1, got {args.learners}")
        return train_command.run(args)      # (with --report, it writes the report too)
    except (ValueError, TypeError, ImportError) as err:
        print(f"fqjax: error: {err}", file=sys.stderr)
        return 2
    except Interrupted as err:
        print(err, file=sys.stderr)
        return 130
    except OSError as err:     # a full disk, a failed write: the message names the file
        print(f"fqjax: error: {err}", file=sys.stderr)
        return 1


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    args.argv = argv
    if getattr(args, "tracking_uri", None) and "mlflow" not in args.log:
        print("fqjax: error: --tracking-uri is for --log mlflow", file=sys.stderr)
        return 2
    if args.command in ("sweep", "seeds", "plot", "tune"):
        return _studies(args)
    if args.command in ("report", "animate"):
        return _files(args)
    if args.command == "rules":
        return _rules(args)
    if args.command == "bench":
        from fqjax.app.bench import run_bench
        run_bench([int(x) for x in args.sizes.split(",")], args.repeats, out=args.out,
                  protocol_learners=args.protocol_learners, envs=args.env or (),
                  selection=args.selection, last_block_learners=args.last_block_learners)
        return 0
    return _train(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
