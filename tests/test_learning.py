"""Learning, measured against oracles that do not come from the learner itself.

Default suite: on every task, a small population learns (its payoff rises over the
protocol) and its best FCSs beat uniformly random FCSs on the very same greedy-test
runs (same keys, same starts: a paired comparison, ``sweeps/random_fcs.py``'s
baseline). Few learners; chase-ball runs a short protocol, the gymnax tasks the
paper's at their derived defaults (so these also guard the defaults, issue 23):
chase-ball and MountainCar-v0 in the default suite (about 40 s together on 2 cores),
CartPole-v1 and Acrobot-v1 in the slow tier.

Slow tier (``pytest -m slow``): the headline figures reproduce within the 95% CIs
that the docs print beside them (1000 learners each, the documented commands): the
chase-ball ``optimistic`` ablation table (``docs/best/ablation.json``: 95.8%, and
91.4% without the decay, so a regression of that size is caught), the ``paper`` mode's
0.9%, and the gymnax figures of ``docs/gymnax*`` (at the derived defaults, and with
chase-ball's settings for the tables that ran with those).
"""
import json
from pathlib import Path

import numpy as np
import pytest

import fqjax
from _optional import require
from fqjax.studies import stats

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _random_fcs(result, seed=0):
    """Uniformly random winners, one FCS per learner, the shape of ``best_fcs``."""
    rng = np.random.default_rng(seed)
    n_act = result.config.num_actions
    return rng.integers(0, n_act, size=result.best_fcs.shape).astype(result.best_fcs.dtype)


# Per task: env arguments, Config changes, Params changes, learners, and the bars
# (measured on 2 cores; each bar sits well inside the measured margin, see the
# comments): payoff rise from the first block to the last, the paired test-payoff
# gain over random FCSs, and the share of best FCSs that succeed from every test start.
# The gymnax tasks run at their defaults (``default_config(env, selection="optimistic")``
# and ``default_params``: the partitions and numbers derived from the task, issue 23),
# nothing set, so a regression of the derived defaults fails here; ``sets`` is the grid
# ``fqjax.default_config`` must give (the resolution pilot keeps the budget rule's on
# each: MountainCar 6x6 at 89% of its 64 pilot learners against 34% at 4x4, CartPole
# 3^4 at 98% against 66% at 2^4; Acrobot's 2^6 has nothing coarser).
SMALL = {
    # 16 learners, 10 blocks: payoff 0.18 -> 0.85 at 64 learners (test_honoured).
    "chase_ball": dict(env={}, config=dict(blocks=10), params={}, learners=16, sets=(3, 3, 3),
                       rise=0.3, gain=0.25, every=0.5),
    # The paper's protocol at the derived defaults (81 rules, the velocities over the
    # probe's middle half, gamma 0.96, q_init 22.8, epsilon 0, re-test pick): measured
    # payoff 0.33 -> 1.00, test-payoff gain 0.97 (SE 0.005) over random FCSs, 15 of 16
    # succeed from all 10 starts (random FCSs 0).
    "CartPole-v1": dict(env={}, config={}, params={}, learners=16, sets=(3,) * 4,
                        rise=0.5, gain=0.5, every=0.6),
    # Derived: 6 sets per input (36 rules), q_init -1 under -1 rewards, epsilon 0:
    # measured payoff 0 -> 0.25, gain 0.32 (SE 0.024), 15 of 16 from all 10 starts
    # (random FCSs 1 of 16).
    "MountainCar-v0": dict(env={}, config={}, params={}, learners=16, sets=(6, 6),
                           rise=0.1, gain=0.15, every=0.6),
    # Derived: 2 sets per input (64 rules instead of 729), q_init 0: measured payoff
    # 0.019 -> 0.48, gain 0.58 (SE 0.036), 14 of 16 from all 10 starts (random 1).
    "Acrobot-v1": dict(env={}, config={}, params={}, learners=16, sets=(2,) * 6,
                       rise=0.2, gain=0.2, every=0.6),
}


def _needs(task):
    """gymnax tasks need gymnax: skipped without it, an error where CI requires it."""
    if task != "chase_ball":
        require("gymnax")


#: In the slow tier: Acrobot-v1 (33 s; its 2^6 grid has nothing coarser to pilot) and
#: CartPole-v1 (60 s: 16 learners through 300 trials of up to 500 steps, then the
#: re-test). Both tasks' defaults are checked there at 1000 learners too
#: (``test_gymnax_defaults_headlines_reproduce``); the default suite keeps chase-ball
#: and MountainCar-v0, which catch the same learner bugs (the list below).
SLOW_TASKS = ("Acrobot-v1", "CartPole-v1")


@pytest.fixture(scope="module", params=[
    pytest.param(t, marks=pytest.mark.slow) if t in SLOW_TASKS else t for t in sorted(SMALL)])
def small_run(request):
    task = request.param
    _needs(task)
    spec = SMALL[task]
    env = fqjax.make_env(task, **spec["env"])
    config = fqjax.default_config(env, selection="optimistic", **spec["config"])
    assert tuple(len(c) for c in config.centers) == spec["sets"], (task, config.centers)
    params = fqjax.default_params(config, env).replace(**spec["params"])
    r = fqjax.train(0, config, params, spec["learners"], env)
    rand = _random_fcs(r)
    pay, suc = fqjax.evaluate(r)
    rpay, rsuc = fqjax.evaluate(r, rand)
    return task, spec, r, (pay, suc), (rpay, rsuc)


def test_every_task_learns_and_beats_random_fcss_on_the_same_test_runs(small_run):
    """On each task the population's payoff rises over the protocol, and its best FCSs
    beat random FCSs tested on the same runs (paired: same keys and starts).

    Catches: q never updated (``q = tables.q`` in ``learner._learn``), the TD error's
    sign flipped (``sarsa.td_step``), the greedy choice picking the worst action
    (``argmin`` for ``argmax`` in the GA's egreedy branch), a best FCS that is not the
    best trial's — any of these leaves a best FCS no better than a random one."""
    task, spec, r, (pay, suc), (rpay, rsuc) = small_run
    blocks = r.block_mean("payoff").mean(axis=0)
    assert blocks[-1] - blocks[0] > spec["rise"], (task, blocks[0], blocks[-1])
    gain = pay.mean(axis=1) - rpay.mean(axis=1)              # per learner, same runs
    se = gain.std(ddof=1) / np.sqrt(gain.size)
    assert gain.mean() > spec["gain"] and gain.mean() > 4 * se, (task, gain.mean(), se)
    every, rand_every = suc.all(axis=1).mean(), rsuc.all(axis=1).mean()
    assert every >= spec["every"] and every > rand_every, (task, every, rand_every)


def test_random_fcss_are_tested_on_the_same_runs_as_the_best(small_run):
    """The baseline is paired: ``evaluate(result, fcs)`` runs each learner's own test
    keys whatever the FCS, so the same FCS gives the same test result, and two
    learners' rows differ only through their FCS and keys.

    Catches: ``evaluate`` ignoring its ``fcs`` argument (testing ``best_fcs`` twice)."""
    task, spec, r, (pay, _), (rpay, _) = small_run
    again, _ = fqjax.evaluate(r, r.best_fcs)
    np.testing.assert_array_equal(again, pay)
    assert not np.array_equal(rpay, pay)


# ---- slow tier: the headline figures reproduce within their documented CIs --------------

def _within(rate_count, n, doc_rate, doc_ci, what):
    """The rerun's rate lies in the documented 95% CI, and the documented rate lies in
    the rerun's (a shift the size of either interval's half-width fails)."""
    rate, lo, hi = stats.wilson_ci(rate_count, n)
    assert doc_ci[0] <= rate <= doc_ci[1] and lo <= doc_rate <= hi, \
        (what, rate, (lo, hi), doc_rate, doc_ci)


@pytest.mark.slow
def test_chase_ball_optimistic_ablation_reproduces():
    """``python sweeps/optimistic_ablation.py`` (1000 learners, root key 2026): every row
    of docs/best/ablation.json within its CI. ~2 min on 2 cores.

    Catches: a regression of the headline learner the size of its ablations (95.8% ->
    91.4% with constant exploration: ``schedules.at_trial`` returning params unscaled)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location("ablation", ROOT / "sweeps" /
                                                  "optimistic_ablation.py")
    ablation = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ablation)
    shipped = {row["row"]: row for row in json.loads((DOCS / "best" /
                                                      "ablation.json").read_text())}
    for name, cfg_kw, p_kw in ablation.ROWS:
        config = fqjax.Config(selection="egreedy") if cfg_kw is None else \
            fqjax.Config(selection="optimistic", **cfg_kw)
        params = fqjax.default_params(config).replace(**(p_kw or {}))
        r = fqjax.train(2026, config, params, 1000)
        _, suc = fqjax.evaluate(r)
        doc = shipped[name]
        _within(int(suc.all(axis=1).sum()), 1000, doc["test_both"], doc["ci95"], name)


@pytest.mark.slow
def test_chase_ball_paper_mode_headline_reproduces():
    """``fqjax train`` (the paper's mode, 1000 learners, seed 0): 0.9% [0.5%, 1.7%] behind
    the ball from both poses (README, Results). ~30 s.

    Catches: a change that makes the faithful mode's documented failure a different
    number (e.g. the GA's roulette weights computed from q instead of fitness)."""
    r = fqjax.train(0, fqjax.Config(), None, 1000)
    _, suc = fqjax.evaluate(r)
    _within(int(suc.all(axis=1).sum()), 1000, 0.009, (0.005, 0.017), "paper")


def _gymnax_rows(folder):
    rows = json.loads((DOCS / folder / "gymnax_study.json").read_text())
    return {(row["task"], row["mode"]): row for row in rows}


def _chase_ball_settings(env):
    """sweeps/chase_ball_settings.py: 3 sets per input and chase-ball's numbers, the
    defaults the tables "with chase-ball's settings" of docs/gymnax.md ran with."""
    import sys
    sys.path.insert(0, str(ROOT / "sweeps"))
    try:
        from chase_ball_settings import settings
    finally:
        sys.path.remove(str(ROOT / "sweeps"))
    return settings(env, "optimistic")


@pytest.mark.slow
@pytest.mark.parametrize("folder, task, mode", [
    ("gymnax", "CartPole-v1", "optimistic"),
    ("gymnax", "MountainCar-v0", "optimistic"),
    ("gymnax_tuned", "CartPole-v1", "optimistic (tuned)"),
])
def test_gymnax_headlines_reproduce(folder, task, mode):
    """``python sweeps/gymnax_study.py --chase-ball-settings`` rows (1000 learners, seed
    0): success from all 10 test starts within the shipped CI. CartPole ~1 min,
    MountainCar ~30 s, tuned CartPole ~1 min on 2 cores. (Acrobot's row with
    chase-ball's settings, 729 rules and 7.7 min, left the tier when the derived
    defaults' row below took over as the Acrobot headline.)

    Catches: a regression of the gymnax learners or of the adapter the size of the
    CI (e.g. the adapter's payoff off by one step, which shifts every TD target)."""
    _needs(task)
    row = _gymnax_rows(folder)[(task, mode)]
    env = fqjax.make_env(task)
    config, params = _chase_ball_settings(env)
    params = params.replace(**(row.get("params") or {}))
    r = fqjax.train(0, config, params, 1000, env)
    _, suc = fqjax.evaluate(r)
    _within(int(suc.all(axis=1).sum()), 1000, row["test_all"], row["test_all_ci95"],
            f"{task} {mode}")


@pytest.mark.slow
@pytest.mark.parametrize("task", ["CartPole-v1", "MountainCar-v0", "Acrobot-v1"])
def test_gymnax_defaults_headlines_reproduce(task):
    """docs/gymnax.md's table at the defaults: ``fqjax train --env TASK --selection
    optimistic --learners 1000 --seed 2031`` (``docs/gymnax_defaults/TASK.json``),
    success from all 10 test starts within the shipped CI, by lanes (the same bits as
    lockstep). CartPole ~2 min, MountainCar ~1 min, Acrobot ~3 min on 2 cores.

    Catches: a regression of the derived defaults the size of the CI (e.g. the
    horizon cap of 25 steps lost: CartPole 89% -> 65% at H = 100)."""
    _needs(task)
    doc = json.loads((DOCS / "gymnax_defaults" / f"{task}.json").read_text())
    env = fqjax.make_env(task)
    config = fqjax.default_config(env, selection="optimistic")
    r = fqjax.train(2031, config, fqjax.default_params(config, env), 1000, env,
                    stepping="lanes")
    _, suc = fqjax.evaluate(r)
    _within(int(suc.all(axis=1).sum()), 1000, doc["test_all"], doc["test_all_ci95"],
            f"{task} at its defaults")
