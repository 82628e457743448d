"""Defaults that fit the task (issue 23): learner settings derived from an env's
declared facts only, then trained and tested.

The rules (``derive``; docs/defaults_study/README.md gives each with its rationale)
read only what any fqjax environment declares or what random-command episodes show:
the trial length ``max_steps`` (T), the inputs' ranges (``obs_bounds``, and for
unbounded inputs the probe's quantiles, as ``fqjax.default_config`` does), the
number of inputs (d) and commands (K), the per-step reward range (``env.reward_range``
where declared, e.g. the gymnax adapter's; else the min/max step reward of the
probe episodes) and the trial budget (blocks x trials_per_block). No task name is
looked up.

Uses the public API only (fqjax.make_env / default_config / default_params / Config /
Params / train / evaluate / wilson_ci) and the env protocol. Results go to a JSON
list (one row per task and seed, appended as each finishes):

    python sweeps/defaults_study.py --tasks CartPole-v1 MountainCar-v0 Acrobot-v1 \\
        chase_ball reach --learners 256 --seed 2027 --out docs/defaults_study/final.json

``--rule NAME=VALUE`` changes a rule constant (development sweeps), ``--param
NAME=VALUE`` sets a learner param outright, ``--sets 6,6`` the sets per input.
Tasks: a gymnax id, ``chase_ball``, ``reach`` (the user env of tests/test_user_env.py,
imported below), ``park`` and ``swing`` (user envs written for this study and its
follow-up, tuned by nobody), and ``ID@T`` for a gymnax id with ``max_steps=T`` (an
untuned variant).
"""
from __future__ import annotations

import argparse
import ast
import json
import math
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

import fqjax
from fqjax.env import derived
from fqjax.env.partitions import PROBE_EPISODES, probe_episodes

# -- the user env of tests/test_user_env.py (written there from the protocol's docs) ----

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from test_user_env import Reach  # noqa: E402


# -- a second user env, written for this study and tuned on by nobody -------------------

class _GoalTask:
    """What the study's goal-reaching user envs share: tests from random starts, and a
    payoff of 1 - t / 2T once the goal (the terminal) is reached, 0 otherwise."""

    def check_params(self, params):
        pass

    def test_start(self, index, key, params):
        return self.random_start(key, params)

    def payoff(self, state, params):
        return jnp.where(state.done, 1.0 - 0.5 * state.t / self.max_steps, 0.0)

    def success(self, state, params):
        return state.done


@struct.dataclass
class ParkParams:
    accel: float = 1.0       # |acceleration| of PUSH_BACK / PUSH_FORWARD
    dt: float = 0.05         # seconds per step
    noise: float = 0.1       # std of the acceleration noise (fraction of accel)
    tolerance: float = 0.1   # |x| and |v| / 2 below this: parked (terminal, success)


@struct.dataclass
class ParkState:
    x: jax.Array
    v: jax.Array
    t: jax.Array
    done: jax.Array


class Park(_GoalTask):
    """A double integrator (a cart with a throttle) must stop at the origin: inputs
    position and velocity, commands PUSH_BACK / COAST / PUSH_FORWARD; reward -1 per
    step (no reward range declared), terminal (a success) once |x| < tolerance and
    |v| < 2 tolerance; random starts at rest, x in [-1, 1] (tests: 10 of them)."""

    name = "park"
    obs_names = ("position", "velocity")
    command_names = ("PUSH_BACK", "COAST", "PUSH_FORWARD")
    max_steps = 200
    num_test_starts = 10
    params = ParkParams()

    def obs_bounds(self, params):
        return ((-1.5, 1.5), (-float("inf"), float("inf")))

    def random_start(self, key, params):
        x = jax.random.uniform(key, (), minval=0.3, maxval=1.0)
        return jnp.where(jax.random.bernoulli(jax.random.fold_in(key, 1)), x, -x)

    def reset(self, start, key, noise, params):
        z = jnp.zeros((), jnp.float32)
        state = ParkState(x=jnp.asarray(start, jnp.float32), v=z, t=jnp.zeros((), jnp.int32),
                          done=jnp.zeros((), bool))
        return state, jnp.stack([state.x, state.v])

    def step(self, state, command, key, noise, params):
        a = (jnp.asarray(command, jnp.float32) - 1.0) * params.accel
        a = a + params.noise * params.accel * jax.random.normal(key)
        v = jnp.clip(state.v + a * params.dt, -2.0, 2.0)
        x = jnp.clip(state.x + v * params.dt, -1.5, 1.5)
        v = jnp.where(jnp.abs(x) >= 1.5, 0.0, v)          # the walls stop it
        done = (jnp.abs(x) < params.tolerance) & (jnp.abs(v) < 2 * params.tolerance)
        new = ParkState(x=x, v=v, t=state.t + 1, done=done)
        return new, jnp.stack([x, v]), jnp.float32(-1.0), done



# -- a third user env, written to test a resolution rule (docs/defaults_study/README.md,
#    "Resolution"), tuned on by nobody ----------------------------------------------------

@struct.dataclass
class SwingParams:
    torque: float = 2.0      # |angular acceleration| of PUSH_LEFT / PUSH_RIGHT (gravity's is 10)
    dt: float = 0.05         # seconds per step
    friction: float = 0.1    # angular velocity damping per second
    noise: float = 0.1       # std of the torque noise (fraction of torque)
    top: float = 0.85        # |angle| above top x pi: swung up (terminal, success)


@struct.dataclass
class SwingState:
    theta: jax.Array
    omega: jax.Array
    t: jax.Array
    done: jax.Array


class Swing(_GoalTask):
    """A pendulum too weak to lift itself must be swung up: inputs angle from the
    bottom (wrapped to [-pi, pi]) and angular velocity, commands PUSH_LEFT / COAST /
    PUSH_RIGHT; reward -1 per step (no reward range declared), terminal (a success)
    once |angle| > top x pi; random starts near the bottom at rest (tests: 10 of
    them). The pump takes several swings, like MountainCar's."""

    name = "swing"
    obs_names = ("angle", "angular_velocity")
    command_names = ("PUSH_LEFT", "COAST", "PUSH_RIGHT")
    max_steps = 300
    num_test_starts = 10
    params = SwingParams()

    def obs_bounds(self, params):
        return ((-math.pi, math.pi), (-8.0, 8.0))

    def random_start(self, key, params):
        return jax.random.uniform(key, (), minval=-0.2, maxval=0.2)

    def reset(self, start, key, noise, params):
        z = jnp.zeros((), jnp.float32)
        state = SwingState(theta=jnp.asarray(start, jnp.float32), omega=z,
                           t=jnp.zeros((), jnp.int32), done=jnp.zeros((), bool))
        return state, jnp.stack([state.theta, state.omega])

    def step(self, state, command, key, noise, params):
        u = (jnp.asarray(command, jnp.float32) - 1.0) * params.torque
        u = u + params.noise * params.torque * jax.random.normal(key)
        acc = -10.0 * jnp.sin(state.theta) + u - params.friction * state.omega
        omega = jnp.clip(state.omega + acc * params.dt, -8.0, 8.0)
        theta = jnp.mod(state.theta + omega * params.dt + jnp.pi, 2 * jnp.pi) - jnp.pi
        done = jnp.abs(theta) > params.top * jnp.pi
        new = SwingState(theta=theta, omega=omega, t=state.t + 1, done=done)
        return new, jnp.stack([theta, omega]), jnp.float32(-1.0), done



def make_task(name):
    """An env by task name: ``reach``, ``park``, ``swing``, ``chase_ball``, a gymnax id, or
    ``ID@T``."""
    if name == "reach":
        return Reach()
    if name == "park":
        return Park()
    if name == "swing":
        return Swing()
    if "@" in name:
        gid, t = name.split("@")
        return fqjax.make_env(gid, max_steps=int(t))
    return fqjax.make_env(name)


# -- what random commands show ---------------------------------------------------------


def probe(env, episodes=PROBE_EPISODES, seed=0):
    """Random-command episodes from the env's random starts (key ``seed``), through the
    env protocol (``fqjax.env.partitions.probe_episodes``, the probe behind
    ``default_config``'s unbounded ranges). Returns observations (every state
    visited), the per-step rewards, the rewards of terminal steps, and the
    undiscounted returns and lengths."""
    obs0, obs_t, r_t, term_t, done_t = probe_episodes(env, episodes, seed)
    obs_t = obs_t.reshape(obs_t.shape[:2] + (-1,))
    live = ~done_t                                   # steps taken before the episode ended
    obs = np.concatenate([obs0.reshape(len(obs0), -1), obs_t[live]])
    rewards = r_t[live]
    return {"obs": obs, "rewards": rewards, "terminal_rewards": r_t[live & term_t],
            "reward_steps": np.where(live, r_t, 0.0), "live": live,
            "returns": (r_t * live).sum(1), "lengths": live.sum(1),
            "terminal_share": float((live & term_t).any(1).mean())}


# -- the rules --------------------------------------------------------------------------

#: The rules' constants (``--rule NAME=VALUE`` changes one).
RULES = {
    # gamma = 1 - 1/H, H = clip(T / gamma_div, h_min, h_max): the discount's horizon
    # is a fraction of the trial length.
    "gamma_div": 4.0, "h_min": 10.0, "h_max": 25.0,
    # optimism: q_init = q_opt * (q_rule "probe": the best discounted return-to-go
    # the probe episodes saw, at most the reward's bound; "bound": the best
    # discounted return the reward range allows)
    "q_rule": "probe", "q_opt": 1.0,
    # learning: alpha, lambda
    "alpha": 0.2, "lambda_": 0.9,
    # exploration on top of optimism: epsilon (cosine decay to explore_final of it)
    "epsilon": 0.0, "explore_final": 0.01,
    # the rule grid: rule x command pairs per trial of the budget
    # (pairs ~ pair_per_trial * trials), sets in [s_min, s_max] per input;
    # sets_round "even": the nearest even count (a set boundary at the middle of
    # each range), "nearest": the nearest count, "even_low_d": even where d <=
    # even_max_d, else nearest
    "pair_per_trial": 0.4, "s_min": 2, "s_max": 6, "sets_round": "even_low_d",
    "even_max_d": 2,
    # input ranges: "declared" (obs_bounds; probe quantiles where unbounded, as
    # fqjax.default_config) or "probe" (the probe's quantile range widened by
    # range_margin of its width on each side, within the declared bounds)
    "ranges": "declared", "range_margin": 0.5,
    # the best FCS of the last block: by its trial "payoff", or "retest" greedily
    "best": "payoff",
    # q guard: q_max = max(100, q_guard * the largest |discounted return|)
    "q_guard": 2.0,
}


def reward_range(env, pr):
    """(low, high) per-step reward: declared (``env.reward_range``) or the probe's."""
    declared = getattr(env, "reward_range", None)
    if declared is not None:
        return tuple(float(x) for x in declared), "declared"
    lo, hi = float(pr["rewards"].min()), float(pr["rewards"].max())
    return (lo, hi if hi > lo else lo + 1.0), "probe"


def discounted_sum(gamma, T):
    """sum_{t<T} gamma^t: the discounted return of a reward of 1 every step."""
    return T if gamma >= 1.0 else (1.0 - gamma ** T) / (1.0 - gamma)


def best_return_to_go(pr, gamma):
    """The largest discounted return-to-go of any state the probe visited (the rule
    fqjax's defaults use: ``fqjax.env.derived.best_return_to_go``)."""
    return derived.best_return_to_go(pr["reward_steps"], pr["live"], gamma)


def input_ranges(env, pr, rules):
    """Per input, (low, high) the partition spans."""
    bounds = [tuple(float(v) for v in b) for b in env.obs_bounds(env.params)]
    out = []
    for i, (lo, hi) in enumerate(bounds):
        q_lo, q_hi = (float(v) for v in np.quantile(pr["obs"][:, i], (0.025, 0.975)))
        if rules["ranges"] == "probe":
            m = rules["range_margin"] * (q_hi - q_lo)
            a, b = max(lo, q_lo - m), min(hi, q_hi + m)
        else:
            a = lo if math.isfinite(lo) else q_lo
            b = hi if math.isfinite(hi) else q_hi
        if not b > a:
            a, b = min(a, q_lo) - 1.0, max(b, q_hi) + 1.0
        out.append((a, b))
    return out


def sets_per_input(d, k, trials, rules):
    """The same number of sets on every input: the grid whose rule x command pairs
    come closest to pair_per_trial x trials (in log), within [s_min, s_max]."""
    pairs = rules["pair_per_trial"] * trials
    n = (pairs / k) ** (1.0 / d)
    even = rules["sets_round"] == "even" or (rules["sets_round"] == "even_low_d"
                                             and d <= rules["even_max_d"])
    n = 2 * max(1, round(n / 2)) if even else round(n)
    n = max(rules["s_min"], min(rules["s_max"], n))
    while n > rules["s_min"] and n ** d > 6561:
        n -= 1
    return (n,) * d


def derive(env, blocks=30, trials_per_block=10, rules=None, sets=None, params_kw=None,
           use_env_centers=True):
    """(config, params, facts): optimistic-mode settings from the env's facts."""
    rules = {**RULES, **(rules or {})}
    pr = probe(env)
    T = int(env.max_steps)
    d, k = len(env.obs_names), len(env.command_names)
    trials = blocks * trials_per_block
    (r_lo, r_hi), r_src = reward_range(env, pr)
    H = min(rules["h_max"], max(rules["h_min"], T / rules["gamma_div"]))
    gamma = 1.0 - 1.0 / H
    G = discounted_sum(gamma, T)
    best_return = r_hi * G if r_hi > 0 else r_hi      # r_hi <= 0: at best one step
    seen = best_return_to_go(pr, gamma)
    q_init = rules["q_opt"] * (best_return if rules["q_rule"] == "bound"
                               else min(best_return, seen))
    q_max = max(100.0, rules["q_guard"] * max(abs(r_lo), abs(r_hi)) * G)
    recommended = getattr(env, "default_centers", None) if use_env_centers else None
    if sets is not None:
        counts = tuple(sets)
    elif recommended is not None:          # the env's own partitions, as it gives them
        counts = tuple(len(c) for c in recommended)
    else:
        counts = sets_per_input(d, k, trials, rules)
    ranges = input_ranges(env, pr, rules)
    centers = []
    for i, (n, (a, b)) in enumerate(zip(counts, ranges)):
        if recommended is not None and len(recommended[i]) == n:
            centers.append(tuple(float(c) for c in recommended[i]))
        else:
            centers.append(tuple(float(np.float32(c)) for c in np.linspace(a, b, n)))
    config = fqjax.default_config(env, selection="optimistic", centers=tuple(centers),
                                  blocks=blocks, trials_per_block=trials_per_block,
                                  best=rules["best"])
    p = {"alpha": rules["alpha"], "gamma": gamma, "lambda_": rules["lambda_"],
         "epsilon": rules["epsilon"], "explore_final": rules["explore_final"],
         "q_init": q_init, "q_max": q_max}
    p.update(params_kw or {})
    params = fqjax.default_params(config, env).replace(**p)
    facts = {"T": T, "inputs": d, "commands": k, "trials": trials,
             "reward_range": [r_lo, r_hi], "reward_range_from": r_src,
             "probe_return_max": float(pr["returns"].max()),
             "probe_best_return_to_go": seen,
             "reward_bound_return": best_return,
             "probe_terminal_share": pr["terminal_share"],
             "sets": list(counts), "rules": config.num_rules, "ranges": ranges}
    learner = {n: float(v) for n, v in p.items()}
    return config, params, facts, learner


# -- train and test ---------------------------------------------------------------------

def shipped(env, blocks=30, trials_per_block=10):
    """Today's defaults: ``fqjax train --env TASK --selection optimistic``."""
    config = fqjax.default_config(env, selection="optimistic", blocks=blocks,
                                  trials_per_block=trials_per_block)
    params = fqjax.default_params(config, env)
    learner = {n: float(getattr(params, n)) for n in
               ("alpha", "gamma", "lambda_", "epsilon", "explore_final", "q_init", "q_max")}
    facts = {"sets": [len(c) for c in config.centers], "rules": config.num_rules,
             "T": int(env.max_steps), "shipped": True}
    return config, params, facts, learner


def run(task, learners, seed, blocks=30, trials_per_block=10, rules=None, sets=None,
        params_kw=None, use_env_centers=True, today=False):
    env = make_task(task)
    if today:
        config, params, facts, learner = shipped(env, blocks, trials_per_block)
    else:
        config, params, facts, learner = derive(env, blocks, trials_per_block, rules, sets,
                                                params_kw, use_env_centers)
    t0 = time.perf_counter()
    r = fqjax.train(seed, config, params, learners, env)
    train_s = time.perf_counter() - t0
    _, suc = fqjax.evaluate(r)
    wall = time.perf_counter() - t0
    every = suc.all(axis=1)
    rate, lo, hi = fqjax.wilson_ci(int(every.sum()), every.size)
    curve = r.block_mean("payoff").mean(0)
    steps = float(r.steps.sum(1).mean())
    return {"task": task, "seed": seed, "learners": learners, "shipped": today,
            "blocks": blocks, "trials_per_block": trials_per_block,
            "rules_constants": None if today else {**RULES, **(rules or {})},
            "params_override": params_kw,
            "facts": facts, "learner": learner,
            "test_all": rate, "test_all_ci95": [lo, hi],
            "test_success_per_run": float(suc.mean()),
            "payoff_first_block": float(curve[0]), "payoff_last_block": float(curve[-1]),
            "payoff_curve": [float(c) for c in curve],
            "steps_per_learner": steps, "train_s": train_s, "wall_s": wall}


def summary(rows):
    """Markdown: per (tag, task), pooled over seeds: share of learners whose best FCS
    succeeds from all test starts (Wilson 95% CI), per seed, payoff first/last block,
    steps per learner, wall s per run."""
    import collections
    groups = collections.OrderedDict()
    for r in rows:
        groups.setdefault((r["tag"], r["task"], r["blocks"], r["trials_per_block"]), []).append(r)
    lines = [("| task | settings | blocks x trials | sets (rules) | gamma | q_init | "
              "learners (seeds) | best FCS succeeds from all test starts [95% CI] | per seed | "
              "test runs succeeded | payoff first -> last block | env steps per learner | "
              "wall s per 256 |"),
             "|---|---|---|---|---:|---:|---|---|---|---:|---|---:|---:|"]
    for (_tag, task, b, tpb), rs in groups.items():
        n = sum(r["learners"] for r in rs)
        k = sum(round(r["test_all"] * r["learners"]) for r in rs)
        rate, lo, hi = fqjax.wilson_ci(k, n)
        f, le = rs[0]["facts"], rs[0]["learner"]
        per = ", ".join(f"{r['test_all']:.2f}" for r in rs)
        def w(key, rs=rs, n=n):
            return sum(r[key] * r["learners"] for r in rs) / n
        lines.append(
            f"| {task} | {'shipped' if rs[0].get('shipped') else 'derived'} | {b} x {tpb} | "
            f"{'x'.join(map(str, f['sets']))} ({f['rules']}) | {le['gamma']:.3f} | "
            f"{le['q_init']:.3g} | {n} ({len(rs)}) | **{rate:.3f}** [{lo:.3f}, {hi:.3f}] | "
            f"{per} | {w('test_success_per_run'):.3f} | {w('payoff_first_block'):.3f} -> "
            f"{w('payoff_last_block'):.3f} | {w('steps_per_learner'):,.0f} | "
            f"{sum(r['wall_s'] * 256 / r['learners'] for r in rs) / len(rs):.0f} |")
    return "\n".join(lines) + "\n"


def _kv(items):
    out = {}
    for item in items or ():
        name, value = item.split("=", 1)
        try:
            out[name] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[name] = value
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=["CartPole-v1", "MountainCar-v0",
                                                   "Acrobot-v1", "chase_ball", "reach"])
    ap.add_argument("--learners", type=int, default=64)
    ap.add_argument("--seed", type=int, nargs="+", default=[0])
    ap.add_argument("--blocks", type=int, default=30)
    ap.add_argument("--trials-per-block", type=int, default=10)
    ap.add_argument("--rule", action="append", help="NAME=VALUE: a rule constant")
    ap.add_argument("--param", action="append", help="NAME=VALUE: a learner param outright")
    ap.add_argument("--sets", default=None, help="sets per input, e.g. 6,6")
    ap.add_argument("--no-env-centers", action="store_true",
                    help="ignore an env's recommended partitions (chase-ball's)")
    ap.add_argument("--shipped", action="store_true",
                    help="today's defaults instead of the rules (fqjax.default_config(env, "
                         "selection='optimistic'), fqjax.default_params)")
    ap.add_argument("--summary", default=None, metavar="MD",
                    help="write the pooled table of --out's rows to MD and stop")
    ap.add_argument("--tag", default="")
    ap.add_argument("--facts", action="store_true", help="print the derived settings only")
    ap.add_argument("--out", default="runs/defaults_study.json")
    args = ap.parse_args()
    assert len(jax.devices()) == 1 or os.environ.get("DEFAULTS_STUDY_ANY_DEVICES"), \
        f"run on one device (XLA_FLAGS=--xla_force_host_platform_device_count=1): {jax.devices()}"
    rules, params_kw = _kv(args.rule), _kv(args.param)
    sets = tuple(int(s) for s in args.sets.split(",")) if args.sets else None
    if args.summary:
        text = summary(json.loads(Path(args.out).read_text()))
        Path(args.summary).write_text(text)
        print(text)
        return
    if args.facts:
        for task in args.tasks:
            env = make_task(task)
            _, _, facts, learner = derive(env, args.blocks, args.trials_per_block, rules, sets,
                                          params_kw, not args.no_env_centers)
            print(task, json.dumps(facts), json.dumps(learner))
        return
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rows = json.loads(out.read_text()) if out.exists() else []
    for seed in args.seed:
        for task in args.tasks:
            row = run(task, args.learners, seed, args.blocks, args.trials_per_block, rules,
                      sets, params_kw, not args.no_env_centers, args.shipped)
            row["tag"] = args.tag
            rows.append(row)
            out.write_text(json.dumps(rows, indent=1))
            f = row["facts"]
            print(f"{args.tag} {task} seed {seed}: all {row['test_all']:.3f} "
                  f"[{row['test_all_ci95'][0]:.3f}, {row['test_all_ci95'][1]:.3f}] per-run "
                  f"{row['test_success_per_run']:.3f} payoff {row['payoff_first_block']:.3f}"
                  f"->{row['payoff_last_block']:.3f} sets {f['sets']} "
                  f"g {row['learner']['gamma']:.4f} q0 {row['learner']['q_init']:.3g} "
                  f"steps {row['steps_per_learner']:,.0f} {row['wall_s']:.0f}s", flush=True)


if __name__ == "__main__":
    main()
