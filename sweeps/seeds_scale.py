"""How a seed study grows: ``fqjax seeds`` at 10^4, 10^5 and 10^6 learners, its wall time
and peak memory, and a kill and resume of the largest.

Each size runs as its own ``fqjax seeds`` process (chase-ball, the paper protocol, the
command's defaults), one after the other; its wall time and peak resident memory come
from the operating system (``os.wait4``). With ``--kill-after S`` the largest study is
killed (SIGKILL) S seconds after it starts and run again on the same folder, which
resumes it: its time is the two processes' together, its peak the larger. Every smaller
study's per-learner table (``learners.csv``) must equal the first rows of the largest's
(the same seeds give the same learners whatever the study's size, and across the kill).
Writes ``seeds_scale.json`` and a log-log figure ``seeds_scale.png`` to ``--out``::

    python sweeps/seeds_scale.py --kill-after 900 --runs /tmp/scale_runs --out docs/scale
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path


def _run(cmd, log, kill_after=None):
    """Runs ``cmd`` (its output appended to ``log``: a pipe would fill and stall it);
    returns (wall s, peak RSS bytes, exit status, killed)."""
    t0 = time.perf_counter()
    with open(log, "a") as sink:
        p = subprocess.Popen(cmd, stdout=sink, stderr=subprocess.STDOUT)
        killed = False
        if kill_after is not None:
            try:
                p.wait(timeout=kill_after)
            except subprocess.TimeoutExpired:
                p.send_signal(signal.SIGKILL)
                killed = True
        _, status, usage = os.wait4(p.pid, 0)
        p.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - t0
    if p.returncode != 0 and not killed:
        tail = Path(log).read_text()[-3000:]
        raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}):\n{tail}")
    return wall, usage.ru_maxrss * 1024, p.returncode, killed   # ru_maxrss: KiB on Linux


def _learner_rows(folder):
    return (Path(folder) / "learners.csv").read_text().splitlines()


def study(n, folder, env, extra, kill_after=None):
    """One study of ``n`` learners in ``folder``; a dict of what it cost."""
    cmd = [sys.executable, "-m", "fqjax", "seeds", "--env", env, "--learners", str(n),
           "--out", str(folder), "--report", *extra]
    log = Path(folder).with_suffix(".log")
    Path(folder).parent.mkdir(parents=True, exist_ok=True)
    wall, peak, _, killed = _run(cmd, log, kill_after)
    row = {"learners": n, "wall_s": round(wall, 1), "peak_rss_bytes": peak}
    if killed:
        done = len(list((Path(folder) / "chunks").glob("*.csv")))
        wall2, peak2, _, _ = _run(cmd, log)
        row.update(killed_after_s=kill_after, chunks_done_at_kill=done,
                   resumed_wall_s=round(wall2, 1), wall_s=round(wall + wall2, 1),
                   peak_rss_bytes=max(peak, peak2))
    row["disk_bytes"] = sum(f.stat().st_size for f in Path(folder).rglob("*") if f.is_file())
    return row


def figure(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    n = [r["learners"] for r in rows]
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.6))
    ax[0].loglog(n, [r["wall_s"] for r in rows], "o-")
    ax[0].set(xlabel="learners", ylabel="wall time (s)", title="fqjax seeds: time")
    ax[1].loglog(n, [r["peak_rss_bytes"] / 2 ** 30 for r in rows], "o-")
    ax[1].set(xlabel="learners", ylabel="peak resident memory (GiB)", title="peak memory")
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def parse(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    ap.add_argument("--env", default="chase_ball")
    ap.add_argument("--kill-after", type=float, default=None,
                    help="SIGKILL the largest study this many seconds in, then resume it")
    ap.add_argument("--runs", default=None, help="where the studies go (default OUT/runs)")
    ap.add_argument("--out", required=True, help="folder for seeds_scale.json and .png")
    ap.add_argument("--tiny", action="store_true", help="a seconds-long run of the same code")
    return ap.parse_args(argv)


def main(argv=None):
    args = parse(argv)
    extra = []
    if args.tiny:   # a small study of a one-block protocol, killed early and resumed
        args.sizes, args.kill_after = [32], 6.0
        extra = ["--chunk", "16", "--set", "blocks=1", "--set", "trials_per_block=2"]
    sizes = sorted(args.sizes)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = Path(args.runs) if args.runs else out / "runs"
    rows = []
    for n in sizes:
        kill = args.kill_after if n == sizes[-1] else None
        rows.append(study(n, runs / str(n), args.env, extra, kill))
        print(json.dumps(rows[-1]), flush=True)
    largest = _learner_rows(runs / str(sizes[-1]))
    for r in rows:
        mine = _learner_rows(runs / str(r["learners"]))
        r["learners_equal_largest_prefix"] = mine == largest[:len(mine)]
    print(f"{'learners':>9} {'wall s':>8} {'peak GiB':>9} {'disk MB':>8} same learners")
    for r in rows:
        print(f"{r['learners']:>9,} {r['wall_s']:>8.1f} {r['peak_rss_bytes'] / 2 ** 30:>9.2f} "
              f"{r['disk_bytes'] / 1e6:>8.1f} {r['learners_equal_largest_prefix']}")
    import fqjax
    (out / "seeds_scale.json").write_text(json.dumps(
        {"rows": rows, "env": args.env, "extra": extra, "machine": fqjax.machine_facts(),
         "command": " ".join(sys.argv)}, indent=1))
    figure(rows, out / "seeds_scale.png")
    print(f"wrote {out / 'seeds_scale.json'} and {out / 'seeds_scale.png'}")


if __name__ == "__main__":
    main()
