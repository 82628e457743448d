"""Sweep results on disk: checked chunk files, and the tables merged from them.

A sweep folder holds::

    sweep.toml        the sweep file (a rerun on the folder must match it)
    chunks/gGGG_cCCCCC.csv   one per finished work unit, written atomically,
                      ending in a line "#rows=N sha256=H" over everything above it
    results.csv       tidy: one row per learner per block (config_id, every swept
                      value, seed, block, payoff, success, test_all)
    learners.csv      one row per learner: final-block payoff and success, test_all
    curves.csv        per config and block: mean payoff and success with 95% CIs
    summary.csv       per config: final payoff (mean, CI, IQM), P(success from all test starts)
    *.parquet         results and learners as Parquet too, when pyarrow is installed
    manifest.json     versions, devices, times

``test_all`` is 1 when the learner's best FCS of the last block succeeds in the
greedy test from every test start of the env (chase-ball: gets behind the ball
from both poses; a gymnax task: all of its random test starts). Every table is a pure function of the chunk files and
is written atomically, after every chunk has been checked, so an interrupted or
resumed sweep gives byte-identical tables.
"""
from __future__ import annotations

import csv
import hashlib
import time
from pathlib import Path

import numpy as np

from fqjax import files

FIXED = ("seed", "block", "payoff", "success", "test_all")
_TABLES = ("results", "learners", "curves", "summary")


class ResultsError(ValueError):
    """A results or chunk file is missing, corrupt or truncated; the message names it."""


def chunk_path(out, g, c) -> Path:
    return Path(out) / "chunks" / f"g{g:03d}_c{c:05d}.csv"


def _header(cols):
    return ["config_id", *cols, *FIXED]


def _trailer(body: str, rows: int) -> str:
    return f"#rows={rows} sha256={hashlib.sha256(body.encode()).hexdigest()}\n"


def write_chunk(path, cols, points, learners, pay_b, suc_b, both):
    """Writes one work unit's rows (learner-major, blocks in order), atomically."""
    lines = [",".join(_header(cols))]
    for i, (cid, s) in enumerate(learners):
        values = ",".join(files.fmt(points[cid].get(a, "")) for a in cols)
        prefix = f"{cid},{values}," if cols else f"{cid},"
        for b in range(pay_b.shape[1]):
            lines.append(f"{prefix}{s},{b + 1},{files.fmt(float(pay_b[i, b]))},"
                         f"{files.fmt(float(suc_b[i, b]))},{int(both[i])}")
    body = "\n".join(lines) + "\n"
    files.write_text(path, body + _trailer(body, len(lines) - 1))


def read_chunk(path, cols, rows: int):
    """The body lines (header first) of a chunk file, after checking its trailer."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise ResultsError(f"{path}: unreadable ({err}); delete it and rerun") from None
    body, _, last = text.rstrip("\n").rpartition("\n")
    body += "\n"
    if last + "\n" != _trailer(body, rows) or not body.startswith(",".join(_header(cols)) + "\n"):
        raise ResultsError(f"{path} is corrupt or truncated (expected {rows} rows and a "
                           "matching checksum line); delete it and rerun")
    return body.splitlines()


def merge(out, sweep, work, cols, manifest):
    """Checks every chunk, then writes the tables and the manifest; returns
    ``out/results.csv``. Memory: one chunk's lines plus f32 payoff and success
    per learner and block."""
    out = Path(out)
    points = {cid: point for cid, point, _, _ in sweep.configs}
    n_cols = len(_header(cols))
    k_pay, k_suc, k_both = n_cols - 3, n_cols - 2, n_cols - 1
    per = {}                                        # cid -> lists of arrays
    with files.atomic_open(out / "results.csv") as f:
        f.write(",".join(_header(cols)) + "\n")
        for g, c, learners, config in work:
            rows = len(learners) * config.blocks
            lines = read_chunk(chunk_path(out, g, c), cols, rows)[1:]
            f.write("\n".join(lines) + "\n")
            fields = [line.split(",") for line in lines]
            if any(len(x) != n_cols for x in fields):
                raise ResultsError(f"{chunk_path(out, g, c)}: rows of the wrong width")
            pay = np.asarray([x[k_pay] for x in fields], np.float32).reshape(-1, config.blocks)
            suc = np.asarray([x[k_suc] for x in fields], np.float32).reshape(-1, config.blocks)
            both = np.asarray([x[k_both] for x in fields[::config.blocks]], np.int8)
            start = 0
            for cid in dict.fromkeys(cid for cid, _ in learners):
                n = sum(1 for x, _ in learners if x == cid)
                e = per.setdefault(cid, {"seed": [], "pay": [], "suc": [], "both": []})
                e["seed"] += [s for x, s in learners if x == cid]
                e["pay"].append(pay[start:start + n])
                e["suc"].append(suc[start:start + n])
                e["both"].append(both[start:start + n])
                start += n
    per = {cid: {k: (np.concatenate(v) if k != "seed" else np.asarray(v)) for k, v in e.items()}
           for cid, e in sorted(per.items())}
    _learners_table(out, cols, points, per)
    _curves_table(out, cols, points, per)
    _summary_table(out, cols, points, per)
    _parquet(out, cols, points)
    files.write_json(out / "manifest.json", {**manifest, "finished": time.time(),
                                          "tables": [f"{t}.csv" for t in _TABLES]})
    return out / "results.csv"


def _values(points, cid, cols):
    return [points[cid].get(a, "") for a in cols]


def _learners_table(out, cols, points, per):
    rows = []
    for cid, e in per.items():
        for i, s in enumerate(e["seed"]):
            rows.append([cid, *_values(points, cid, cols), int(s), float(e["pay"][i, -1]),
                         float(e["suc"][i, -1]), int(e["both"][i])])
    files.write_csv(out / "learners.csv", ["config_id", *cols, "seed", "final_payoff",
                                        "final_success", "test_all"], rows)


def _curves_table(out, cols, points, per):
    from fqjax.studies.stats import bootstrap_mean_ci
    rows = []
    for cid, e in per.items():
        pay, suc = bootstrap_mean_ci(e["pay"]), bootstrap_mean_ci(e["suc"])
        for b in range(e["pay"].shape[1]):
            rows.append([cid, *_values(points, cid, cols), b + 1, len(e["seed"]),
                         *(float(x[b]) for x in pay), *(float(x[b]) for x in suc)])
    files.write_csv(out / "curves.csv", ["config_id", *cols, "block", "learners", "payoff",
                                      "payoff_lo", "payoff_hi", "success", "success_lo",
                                      "success_hi"], rows)


def _summary_table(out, cols, points, per):
    from scipy.stats import trim_mean

    from fqjax.studies.stats import bootstrap_mean_ci, wilson_ci
    rows = []
    for cid, e in per.items():
        x = e["pay"][:, -1].astype(np.float64)
        mean, lo, hi = bootstrap_mean_ci(x)
        rate, rlo, rhi = wilson_ci(int(e["both"].sum()), len(x))
        rows.append([cid, *_values(points, cid, cols), len(x), float(mean), float(lo), float(hi),
                     float(trim_mean(x, 0.25)), rate, rlo, rhi])
    files.write_csv(out / "summary.csv",
                 ["config_id", *cols, "learners", "final_payoff", "final_payoff_lo",
                  "final_payoff_hi", "final_payoff_iqm", "p_success_all", "p_lo", "p_hi"],
                 rows)


def _axis_kind(points, a):
    values = [p[a] for p in points.values() if a in p]
    if all(isinstance(v, bool) for v in values):
        return "bool"
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return "float"
    return "str"


def _parquet(out, cols, points):
    """results.parquet and learners.parquet, converted from the CSVs in bounded memory."""
    try:
        import pyarrow as pa
        import pyarrow.csv as pcsv
        import pyarrow.parquet as pq
    except ImportError:
        return
    arrow = {"bool": pa.bool_(), "float": pa.float64(), "str": pa.string()}
    types = {a: arrow[_axis_kind(points, a)] for a in cols}
    types |= {"config_id": pa.int32(), "seed": pa.int32(), "block": pa.int16(),
              "payoff": pa.float32(), "success": pa.float32(), "test_all": pa.int8(),
              "final_payoff": pa.float32(), "final_success": pa.float32()}
    for name in ("results", "learners"):
        reader = pcsv.open_csv(
            out / f"{name}.csv", read_options=pcsv.ReadOptions(block_size=1 << 22),
            convert_options=pcsv.ConvertOptions(
                column_types=types, true_values=["True"], false_values=["False"],
                null_values=[""], strings_can_be_null=True))
        with files.atomic_path(out / f"{name}.parquet") as tmp:
            with pq.ParquetWriter(tmp, reader.schema) as writer:
                for batch in reader:
                    writer.write_batch(batch)


def read_rows(path) -> list:
    """The rows of a CSV table with a header line, as dicts of strings
    (``csv.DictReader``): ``summary.csv``, ``trials.csv``, ``blocks.csv`` and the like."""
    with open(path) as f:
        return list(csv.DictReader(f))


def read_results(out, table: str = "results"):
    """A table of a sweep folder (``results``, ``learners``, ``curves`` or
    ``summary``) as a dict of typed NumPy columns (``pandas.DataFrame(...)`` of it
    if you like). Reads the Parquet file when there is one and pyarrow is
    installed, else the CSV."""
    if table not in _TABLES:
        raise ValueError(f"table must be one of {_TABLES}, got {table!r}")
    out = Path(out)
    pq_path = out / f"{table}.parquet"
    if pq_path.exists():
        try:
            import pyarrow.parquet as pq
        except ImportError:
            pass
        else:
            t = pq.read_table(pq_path)
            return {name: t.column(name).to_numpy(zero_copy_only=False)
                    for name in t.column_names}
    path = out / f"{table}.csv"
    if not path.exists():
        raise ResultsError(f"{path} does not exist (has the sweep finished?)")
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    cols = list(zip(*(line.split(",") for line in lines[1:]))) or [()] * len(header)
    return {h: _typed(np.asarray(c)) for h, c in zip(header, cols)}


def _typed(col):
    if col.size and set(np.unique(col)) <= {"True", "False"}:
        return col == "True"
    for kind in (np.int64, np.float64):
        try:
            return col.astype(kind)
        except ValueError:
            pass
    try:        # a numeric axis that some configurations do not set: NaN there
        return np.where(col == "", "nan", col).astype(np.float64)
    except ValueError:
        return col
