"""The learner a run is shown by: its best FCS succeeds from every test start with the
median test payoff."""
from __future__ import annotations

import numpy as np


def representative(test_pay, test_suc) -> int:
    """The learner whose best FCS succeeds from every test start with the median test
    payoff (or, if none does, the one with the highest mean test payoff). Ties in the
    sort keep the learners' order (a stable sort), so the choice does not depend on
    the sorting algorithm's platform."""
    mean = test_pay.mean(axis=1)
    ok = np.flatnonzero(test_suc.all(axis=1))
    if ok.size == 0:
        return int(np.argmax(mean))
    return int(ok[np.argsort(mean[ok], kind="stable")[ok.size // 2]])
