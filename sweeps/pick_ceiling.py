"""How much could a better pick of the best FCS give? (issue 23: what limits CartPole)

Trains ``--learners`` learners at the optimistic defaults (lanes), keeping the FCSs of
the last three blocks (``fqjax.train(init=...)`` a block at a time; ε = 0, so the same
training as one run), then scores other picks on that same training: the re-test
over the last 10, 20 or 30 FCSs with 10, 20 or 30 re-test runs each, the last
trial's FCS, and an oracle that knows the final test (does any of the last block's
FCSs pass all 10 test starts?). Every pick is judged by the final test (10 runs from
the env's test starts, ``keys.test_key``); the re-test runs are ``keys.retest_key``'s,
so the pick never sees the test.

    python sweeps/pick_ceiling.py --task CartPole-v1 --learners 256 --seed 0
"""
from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import fqjax
from fqjax import keys
from fqjax.learner.protocol import best_trial, greedy_test
from fqjax.xla_options import compiler_options


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="CartPole-v1")
    ap.add_argument("--learners", type=int, default=256)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    n = a.learners
    env = fqjax.make_env(a.task)
    config = fqjax.default_config(env, selection="optimistic")
    params = fqjax.default_params(config, env)
    t0 = time.perf_counter()
    blocks, r = [], None
    for b in (config.blocks - 3, 1, 1, 1):
        seen = {}
        r = fqjax.train(None if r else a.seed, config.replace(blocks=b), params, n, env,
                        init=r, stepping="lanes", callback=lambda _, o: seen.update(o=o))
        blocks.append(seen["o"].winners)
    fcs = np.concatenate(blocks[1:], axis=1)          # [n, 30, rules]: the last 3 blocks
    print(f"trained in {time.perf_counter() - t0:.0f} s", flush=True)
    lkeys = keys.learner_keys(jnp.asarray(r.key), jnp.asarray(r.learner_ids))

    def scores(runs, retest):
        f = jax.jit(jax.vmap(lambda k, w, p: greedy_test(k, w, p, config, env, runs, 0, retest)),
                    compiler_options=compiler_options())
        parts = [jax.device_get(f(lkeys[lo:lo + 128], jnp.asarray(fcs[lo:lo + 128], jnp.int32),
                                  jax.tree.map(lambda x: x[lo:lo + 128], r.params)))
                 for lo in range(0, n, 128)]
        return np.concatenate([p[0] for p in parts])   # payoff [n, 30, runs]
    re_pay = scores(30, True)
    test_ok = np.asarray(jax.device_get(jax.jit(jax.vmap(
        lambda k, w, p: greedy_test(k, w, p, config, env, env.num_test_starts, 0, False)[1]),
        compiler_options=compiler_options())(
            lkeys, jnp.asarray(fcs, jnp.int32), r.params))).all(-1)   # [n, 30]
    rows = np.arange(n)
    shipped = 20 + best_trial(re_pay[:, 20:, :env.num_test_starts].mean(-1))
    assert np.array_equal(re_pay[rows, shipped, :env.num_test_starts].mean(-1), r.best_payoff), \
        "the re-test here is not fqjax.train's"
    print(f"{a.task}, {n} learners, seed {a.seed}: learners whose picked FCS passes all "
          f"{env.num_test_starts} test starts")
    print("| candidates | re-test runs each | passes |\n|---|---:|---:|")
    for cand in (10, 20, 30):
        for runs in (10, 20, 30):
            j = 30 - cand + best_trial(re_pay[:, 30 - cand:, :runs].mean(-1))
            mark = " (the default)" if (cand, runs) == (10, env.num_test_starts) else ""
            print(f"| last {cand} FCSs | {runs} | {test_ok[rows, j].mean():.3f}{mark} |")
    print(f"| the last trial's FCS | none | {test_ok[:, -1].mean():.3f} |")
    print(f"| oracle: any of the last block's 10 passes the test | - | "
          f"{test_ok[:, 20:].any(1).mean():.3f} |")


if __name__ == "__main__":
    main()
