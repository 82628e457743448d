"""Chase-ball: the fuzzy learners and brax's own PPO side by side (issue 14).

Every method is tested as fqjax tests a best FCS: the greedy (deterministic) policy
from both paper poses, noise on, the 100-step limit, success = behind the ball; a
learner (a PPO seed) scores 1 when it succeeds from both poses.

- Fuzzy modes (``paper``, ``xcs``, ``egreedy``, ``optimistic``; ``--learners`` each,
  default params): the paper's protocol lengthened to the budget, ``budget /
  (10 x 100)`` blocks of 10 trials (30 blocks = the paper's 30,000-step ceiling);
  the steps the learners really took are reported too (trials end early).
- PPO (``brax.training.agents.ppo.train`` unchanged, 256 envs, episode length 100,
  learning rate 3e-4, entropy 1e-2, discount 0.97, observations normalised;
  ``--ppo-seeds`` seeds per budget): ``num_timesteps = budget``; its deterministic
  policy is tested ``--ppo-tests`` times from each pose (fresh noise each time), so a
  seed's score is its probability of succeeding from both poses, the quantity the
  fuzzy learners' fraction estimates.
- Equal wall time: PPO trained for as long as fqjax takes to train ``--learners``
  learners of ``optimistic`` through the paper's protocol, on this machine.

    python sweeps/peers_chase_ball.py --out docs/peers      # table, JSON and figure
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import fqjax  # noqa: F401  (gives JAX one CPU device per core before it starts)
from fqjax.studies import stats

MODES = ("paper", "xcs", "egreedy", "optimistic")
BUDGETS = (3_000, 10_000, 30_000, 100_000, 300_000, 1_000_000)


def fuzzy_row(selection, budget, learners, seed=0):
    blocks = max(1, budget // 1000)
    config = fqjax.Config(selection=selection, blocks=blocks)
    t0 = time.perf_counter()
    r = fqjax.train(seed, config, None, learners)
    wall = time.perf_counter() - t0
    _, suc = fqjax.evaluate(r)
    both = suc.all(axis=1)
    k, n = int(both.sum()), both.size
    return {"method": selection, "budget": budget, "blocks": blocks, "learners": n,
            "steps_per_learner": float(r.steps.sum(axis=1).mean()), "train_s": wall,
            "success_both": k / n, "ci95": list(stats.wilson_ci(k, n)[1:]),
            "final_block_payoff": float(r.block_mean("payoff")[:, -1].mean())}


def ppo_policy(steps, seed):
    """Trains brax's PPO on chase_ball; returns (deterministic policy, wall s)."""
    from brax.training.agents.ppo import train as ppo

    from fqjax_envs import ChaseBall
    t0 = time.perf_counter()
    make_policy, params, _ = ppo.train(
        environment=ChaseBall(), num_timesteps=int(steps), episode_length=100,
        num_envs=256, batch_size=256, num_minibatches=4, unroll_length=10,
        num_updates_per_batch=4, learning_rate=3e-4, entropy_cost=1e-2, discounting=0.97,
        normalize_observations=True, num_evals=1, run_evals=False, seed=seed)
    return make_policy(params, deterministic=True), time.perf_counter() - t0


def test_policy(policy, tests, seed):
    """P(success from both poses) of a policy: ``tests`` noisy runs from each pose."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from fqjax_envs import chase_ball as cb
    params = cb.EnvParams()

    def run(key, pose):
        k_reset, k_noise, k_act = jax.random.split(key, 3)
        es, obs = cb.reset_to(pose, params, jax.random.normal(k_reset, (3,)))

        def body(carry, xs):
            es, obs = carry
            noise, k = xs
            action, _ = policy(obs, k)
            es2, obs2, _, _ = cb.step_command(es, cb.command_index(action), params, noise)
            keep = lambda a, b: jnp.where(es.terminal, a, b)  # noqa: E731
            return (jax.tree.map(keep, es, es2), keep(obs, obs2)), None
        noise = jax.random.normal(k_noise, (100, 5))
        (es, _), _ = jax.lax.scan(body, (es, obs), (noise, jax.random.split(k_act, 100)))
        return es.success

    poses = jnp.asarray(cb.PAPER_POSES, jnp.float32)
    keys = jax.random.split(jax.random.PRNGKey(10_000 + seed), (tests, 2))
    ok = jax.jit(jax.vmap(jax.vmap(run, in_axes=(0, 0)), in_axes=(0, None)))(keys, poses)
    return float(np.asarray(ok).all(axis=1).mean())


def ppo_row(budget, seeds, tests, label="equal env steps"):
    import numpy as np
    scores, walls = [], []
    for s in range(seeds):
        policy, wall = ppo_policy(budget, s)
        scores.append(test_policy(policy, tests, s))
        walls.append(wall)
    scores = np.asarray(scores)
    half = 1.96 * scores.std(ddof=1) / np.sqrt(seeds) if seeds > 1 else float("nan")
    return {"method": "ppo", "budget": int(budget), "budget_kind": label, "seeds": seeds,
            "tests_per_pose": tests, "steps_per_learner": float(budget),
            "train_s": float(np.mean(walls)), "success_both": float(scores.mean()),
            "ci95": [max(0.0, float(scores.mean() - half)), min(1.0, float(scores.mean() + half))],
            "per_seed": scores.tolist()}


def figure(rows, path):
    from fqjax.plotting import pyplot as _pyplot
    from fqjax.plotting import save as _save
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for method in [*MODES, "ppo"]:
        rs = sorted((r for r in rows if r["method"] == method and r.get("budget_kind",
                    "equal env steps") == "equal env steps"), key=lambda r: r["budget"])
        if not rs:
            continue
        x = [r["steps_per_learner"] for r in rs]
        y = [r["success_both"] for r in rs]
        lo = [r["success_both"] - r["ci95"][0] for r in rs]
        hi = [r["ci95"][1] - r["success_both"] for r in rs]
        ax.errorbar(x, y, yerr=[lo, hi], marker="o", ms=4, capsize=2, lw=1.4,
                    ls="--" if method == "ppo" else "-", label=method)
    ax.set(xscale="log", xlabel="environment steps per learner (fuzzy: steps taken; PPO: budget)",
           ylabel="success from both poses", ylim=(-0.02, 1.02),
           title="chase-ball: greedy test from both poses (95% CIs)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="upper left")
    _save(fig, path)
    plt.close(fig)


def table(rows):
    lines = ["| method | budget (steps) | blocks / seeds | steps per learner | train s | "
             "success from both poses [95% CI] |", "|---|---:|---:|---:|---:|---|"]
    for r in rows:
        who = f"{r['blocks']} blocks x {r['learners']}" if r["method"] != "ppo" else \
            f"{r['seeds']} seeds ({r['budget_kind']})"
        lines.append(f"| {r['method']} | {r['budget']:,} | {who} | {r['steps_per_learner']:,.0f} | "
                     f"{r['train_s']:.1f} | {r['success_both']:.3f} [{r['ci95'][0]:.3f}, "
                     f"{r['ci95'][1]:.3f}] |")
    return "\n".join(lines) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--budgets", nargs="+", type=int, default=list(BUDGETS))
    ap.add_argument("--learners", type=int, default=1000)
    ap.add_argument("--modes", nargs="+", default=list(MODES))
    ap.add_argument("--ppo-seeds", type=int, default=4)
    ap.add_argument("--ppo-tests", type=int, default=50)
    ap.add_argument("--out", default="runs/peers")
    args = ap.parse_args()
    from fqjax import files
    out = Path(args.out)
    rows = []

    def save():
        files.write_json(out / "peers.json", rows)
        files.write_text(out / "peers.md", table(rows))
    for budget in args.budgets:
        for mode in args.modes:
            rows.append(fuzzy_row(mode, budget, args.learners))
            print(json.dumps(rows[-1]), flush=True)
            save()
        rows.append(ppo_row(budget, args.ppo_seeds, args.ppo_tests))
        print(json.dumps({k: v for k, v in rows[-1].items() if k != "per_seed"}), flush=True)
        save()
    # Equal wall time: PPO for as long as the optimistic fuzzy learners' paper protocol.
    ref = next((r for r in rows if r["method"] == "optimistic" and r["budget"] == 30_000), None)
    if ref is not None:
        _, probe = ppo_policy(30_000, 99)      # PPO's own compile included, as in fqjax's
        steps = max(2560, int(30_000 * ref["train_s"] / probe))
        rows.append(ppo_row(steps, args.ppo_seeds, args.ppo_tests,
                            f"equal wall time ({ref['train_s']:.1f} s)"))
        print(json.dumps({k: v for k, v in rows[-1].items() if k != "per_seed"}), flush=True)
        save()
    figure(rows, out / "peers.png")
    print(table(rows))


if __name__ == "__main__":
    main()
