"""What the trackers log of a study (``fqjax sweep``, ``seeds``, ``tune`` with
``--log``): progress per chunk (learners done, learner-steps/s), each trained chunk's
last-block payoff and success with 95% intervals under its configuration's number,
each tuned configuration's value and the best so far, and at the end the summary
table's rows and the outputs."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from fqjax.studies import stats


class StudyLog:
    """The study's hooks (``progress``, ``chunk``, ``batch``) over its trackers."""

    def __init__(self, trackers):
        self.trackers = list(trackers)
        self.step = 0

    def _log(self, metrics, step):
        self.step = max(self.step, step)
        for t in self.trackers:
            t.log_metrics(metrics, step)

    def progress(self, units_done: int, units: int, learners_done: int, rate: float):
        self._log({"chunks_done": units_done, "chunks": units, "learners_done": learners_done,
                   "learner_steps_per_s": rate}, units_done)

    def chunk(self, units_done: int, g: int, block_pay, block_suc, test_success):
        """A trained chunk of configuration ``g``: its learners' last-block payoff and
        success (bootstrap intervals) and their test success (Wilson)."""
        mean, lo, hi = stats.bootstrap_mean_ci(np.stack([block_pay[:, -1], block_suc[:, -1]], 1))
        rate, r_lo, r_hi = stats.wilson_ci(int(np.sum(test_success)), len(test_success))
        key = f"config{g}"
        self._log({f"{key}/payoff": mean[0], f"{key}/payoff_lo": lo[0],
                   f"{key}/payoff_hi": hi[0], f"{key}/success": mean[1],
                   f"{key}/success_lo": lo[1], f"{key}/success_hi": hi[1],
                   f"{key}/test_success": rate, f"{key}/test_success_lo": r_lo,
                   f"{key}/test_success_hi": r_hi}, units_done)

    def batch(self, results: dict, best):
        """A tuning batch: each configuration's value (or where it was pruned) at step
        configuration + 1, and the best value so far."""
        for k, res in sorted(results.items()):
            self._log({"value": res["value"]} if "value" in res else
                      {"pruned_at_block": res["pruned_at"]}, k + 1)
        if best is not None:
            self._log({"best_value": best}, max(results) + 1)

    def finish(self, out) -> None:
        """The summary table's numbers (summary.csv: one row per configuration) and the
        outputs."""
        path = Path(out) / "summary.csv"
        if path.exists():
            with open(path, newline="") as f:
                for row in csv.DictReader(f):
                    key = f"config{row.get('config_id', '')}"
                    metrics = {}
                    for name, value in row.items():
                        try:
                            metrics[f"{key}/final/{name}"] = float(value)
                        except (TypeError, ValueError):
                            pass
                    for t in self.trackers:
                        t.log_summary(metrics)
        for t in self.trackers:
            t.log_outputs(out)
