"""Deep-RL peers on gymnax tasks: rejax's PPO and DQN (library trainers, default
hyperparameters, vmapped over seeds), tested exactly as fqjax tests a best FCS.

Runs in its own environment (rejax pins what it needs; fqjax does not depend on it):

    python -m venv .venv-peers
    .venv-peers/bin/pip install -c constraints.txt rejax==0.1.3 gymnax==1.1.0
    .venv-peers/bin/python sweeps/peers_gymnax.py --task CartPole-v1 \\
        --steps 20000 50000 150000 --seconds 60 --seeds 16 --out docs/gymnax/peers_CartPole-v1.json

rejax 0.1.3 was written for gymnax's older step API (5 outputs); gymnax 1.1 returns
``terminated`` and ``truncated`` apart (6 outputs). ``OldStepAPI`` below gives rejax the
5-output form (done = terminated or truncated, as the older gymnax did); nothing else
of the library is changed.

The test (as ``fqjax.evaluate`` on a gymnax task): each trained policy acts greedily
(PPO: the mode of its action distribution; DQN: argmax Q) for ``--test-runs`` episodes
(10) from gymnax's random starts; a run succeeds by the task's criterion (CartPole:
all 500 steps; MountainCar, Acrobot: reached the goal before the time limit), and a
seed passes when every run succeeds. The payoff of a run is the one fqjax uses
(``envs/gymnax_env.py``). Budgets: ``--steps`` (environment steps per seed, to match
fqjax's steps per learner) and ``--seconds`` (a wall-clock budget for all seeds
together on this machine: the total steps are found by timing a short run first).

``--tiny`` (tests/test_sweeps.py, in fqjax's own venv, which has no rejax): with rejax
installed, PPO at 2 seeds and a few hundred steps; without it, the rejax training is
skipped and the rest of the script (the greedy test harness on gymnax's CartPole, the
Wilson interval, the JSON) runs on a fixed policy (always command 0), a row marked
``"algo": "fixed"``. This script imports nothing of fqjax (its venv does not have it),
so its Wilson interval is written out below.
"""
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

#: task: (max_steps, success rule, per-step reward range), as envs/gymnax_env.py.
TASKS = {"CartPole-v1": (500, "survive", (0.0, 1.0)), "MountainCar-v0": (200, "terminal", (-1.0, 0.0)),
         "Acrobot-v1": (500, "terminal", (-1.0, 0.0))}


class OldStepAPI:
    """A gymnax >= 1.1 env with the 5-output ``step`` rejax 0.1.3 expects."""

    def __init__(self, env):
        self._env = env

    def __getattr__(self, name):
        if name.startswith("__") or name == "_env":
            raise AttributeError(name)
        return getattr(self._env, name)

    def step(self, key, state, action, params=None):
        import jax.numpy as jnp
        obs, state, reward, terminated, truncated, info = self._env.step(key, state, action, params)
        return obs, state, reward, jnp.logical_or(terminated, truncated), info

    def __hash__(self):
        return hash((type(self), self._env.name))

    def __eq__(self, other):
        return type(other) is type(self) and other._env.name == self._env.name


def policy(algo_name, algo, ts):
    """The greedy action of one trained seed: PPO the mode of its action distribution,
    DQN argmax Q."""
    import jax.numpy as jnp
    if algo_name == "ppo":
        def act(obs):
            return jnp.argmax(algo.actor.apply(ts.actor_ts.params, obs[None],
                                               method="_action_dist").logits[0])
    else:
        def act(obs):
            return jnp.argmax(algo.agent.apply(ts.q_ts.params, obs[None])[0])
    return act


def greedy_test(act, env, params, task, key, runs):
    """(payoff f32[runs], success bool[runs]) of the greedy policy ``act(obs)`` on the
    gymnax ``env`` from its random starts."""
    import jax
    import jax.numpy as jnp
    t_max, rule, (r_lo, r_hi) = TASKS[task]

    def run(k):
        k0, k1 = jax.random.split(k)
        obs, state = env.reset_env(k0, params)

        def body(carry, kt):
            obs, state, ret, t, term, done = carry
            o2, s2, r, te, _ = env.step_env(kt, state, act(obs), params)
            keep = lambda a, b: jnp.where(done, a, b)  # noqa: E731
            state = jax.tree.map(keep, state, s2)
            ret = ret + jnp.where(done, 0.0, r)
            t = t + (~done).astype(jnp.int32)
            term = term | (te & ~done)
            return (keep(obs, o2), state, ret, t, term, done | te), None
        init = (obs, state, jnp.float32(0), jnp.int32(0), jnp.bool_(False), jnp.bool_(False))
        (_, _, ret, t, term, _), _ = jax.lax.scan(body, init, jax.random.split(k1, t_max))
        payoff = jnp.clip((ret - t_max * r_lo) / (t_max * (r_hi - r_lo)), 0.0, 1.0)
        ok = term if rule == "terminal" else (~term & (t >= t_max))
        return payoff, ok
    return jax.vmap(run)(jax.random.split(key, runs))


def train_seeds(algo_name, task, steps, seeds, seed=0):
    """rejax's trainer for ``seeds`` seeds at once (vmap); returns (algo, states, s)."""
    import gymnax
    import jax
    import rejax
    env, params = gymnax.make(task)
    algo_cls = rejax.get_algo(algo_name)
    algo = algo_cls.create(env=OldStepAPI(env), env_params=params, total_timesteps=int(steps),
                           eval_freq=int(steps) + 1)
    train = jax.jit(jax.vmap(algo.train))
    keys = jax.random.split(jax.random.PRNGKey(seed), seeds)
    train.lower(keys).compile()
    t0 = time.perf_counter()
    ts, _ = jax.block_until_ready(train(keys))
    return algo, ts, time.perf_counter() - t0


def wilson(k, n, z=1.959963984540054):
    """The Wilson score interval of k successes in n (as ``fqjax.wilson_ci``)."""
    centre = (k + z * z / 2) / (n + z * z)
    half = z * math.sqrt(k * (n - k) / n + z * z / 4) / (n + z * z)
    return [max(0.0, centre - half), min(1.0, centre + half)]


def summary(task, algo_name, budget, steps, seeds, sec, pays, oks):
    """The JSON row of ``seeds`` tested policies (payoff, success ``[seeds, runs]``)."""
    passed = oks.all(axis=1)
    k = int(passed.sum())
    return {"task": task, "algo": algo_name, "budget": budget, "steps_per_seed": int(steps),
            "seeds": seeds, "train_s": sec, "test_payoff": float(pays.mean()),
            "test_success_per_run": float(oks.mean()), "test_all": k / seeds,
            "test_all_ci95": wilson(k, seeds)}


def row(algo_name, task, steps, seeds, runs, budget):
    import jax
    import numpy as np
    algo, ts, sec = train_seeds(algo_name, task, steps, seeds)
    pays, oks = [], []
    for i in range(seeds):
        act = policy(algo_name, algo, jax.tree.map(lambda x: x[i], ts))
        p, ok = greedy_test(act, algo.env._env, algo.env_params, task,
                            jax.random.PRNGKey(10_000 + i), runs)
        pays.append(np.asarray(p))
        oks.append(np.asarray(ok))
    return summary(task, algo_name, budget, steps, seeds, sec, np.stack(pays), np.stack(oks))


def fixed_row(task, seeds, runs):
    """The row of a fixed policy (always command 0), tested as a trained seed is."""
    import gymnax
    import jax
    import jax.numpy as jnp
    import numpy as np
    env, params = gymnax.make(task)
    tests = [greedy_test(lambda obs: jnp.int32(0), env, params, task,
                         jax.random.PRNGKey(10_000 + i), runs) for i in range(seeds)]
    pays, oks = (np.stack([np.asarray(t[j]) for t in tests]) for j in (0, 1))
    return summary(task, "fixed", "none (no training)", 0, seeds, 0.0, pays, oks)


def has_rejax():
    import importlib.util
    return importlib.util.find_spec("rejax") is not None


def add_budget_args(ap):
    """The budget flags both peers scripts take: --steps, --seconds, --probe-steps,
    --seeds, --out."""
    ap.add_argument("--steps", nargs="*", type=float, default=[],
                    help="environment steps per seed (e.g. fqjax's steps per learner)")
    ap.add_argument("--seconds", type=float, default=None,
                    help="a wall-clock budget for the whole run of --seeds seeds")
    ap.add_argument("--probe-steps", type=int, default=20_000,
                    help="steps per seed of the timing run behind --seconds")
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--out", required=True, help="the JSON file to write")


def write_rows(path, rows):
    """The rows as JSON at ``path``, written whole (a temporary file, then a rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(rows, indent=1) + "\n")
    tmp.replace(path)


def budget_rows(args, rows, make_row, train_seconds):
    """Per algorithm of ``args.algos``: a row at each of ``args.steps`` (equal env steps),
    then, with ``args.seconds``, one at the steps a timing run of ``args.probe_steps``
    says fit in that time (equal wall time). ``make_row(algo, steps, budget)`` trains and
    tests; ``train_seconds(algo, steps)`` times a training. Each row is printed and
    ``--out`` rewritten as it comes."""
    for algo in args.algos:
        for steps in args.steps:
            rows.append(make_row(algo, steps, "equal env steps"))
            print(json.dumps(rows[-1]), flush=True)
            write_rows(args.out, rows)
        if args.seconds:
            probe = args.probe_steps
            steps = max(probe, int(probe * args.seconds / train_seconds(algo, probe)))
            rows.append(make_row(algo, steps, f"equal wall time ({args.seconds:.0f} s)"))
            print(json.dumps(rows[-1]), flush=True)
            write_rows(args.out, rows)
    write_rows(args.out, rows)


#: --tiny: the smallest run of the same code (tests/test_sweeps.py).
TINY = dict(task="CartPole-v1", algos=["ppo"], steps=[512.0], seeds=2, test_runs=2)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="--tiny without rejax skips the peers' training: "
                                        "see the module docstring")
    ap.add_argument("--task", default=None, choices=sorted(TASKS), help="(required)")
    ap.add_argument("--algos", nargs="+", default=["ppo", "dqn"])
    add_budget_args(ap)
    ap.add_argument("--test-runs", type=int, default=10)
    ap.add_argument("--tiny", action="store_true",
                    help="the test's run (tests/test_sweeps.py): CartPole-v1, PPO at 512 steps x "
                         "2 seeds, 2 test runs; without rejax (fqjax's venv) a fixed policy "
                         "through the same test and JSON; writes only --out")
    args = ap.parse_args(argv)
    if args.tiny:
        ap.set_defaults(**TINY)
        args = ap.parse_args(argv)
    if args.task is None:
        ap.error("--task is required")
    return args


def main(argv=None):
    args = parse_args(argv)
    rows = []
    if args.tiny and not has_rejax():
        rows.append(fixed_row(args.task, args.seeds, args.test_runs))
        print(json.dumps(rows[-1]), "(rejax is not installed: its training skipped)", flush=True)
        args.algos = []
    budget_rows(args, rows,
                lambda algo, steps, budget: row(algo, args.task, steps, args.seeds,
                                                args.test_runs, budget),
                lambda algo, steps: train_seeds(algo, args.task, steps, args.seeds)[2])


if __name__ == "__main__":
    main()
