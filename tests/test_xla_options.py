"""``import fqjax`` lets XLA:CPU compile small loops into one kernel (fqjax.xla_options):
when it does, when it leaves the user's flags alone, and that the trainer's results
are the same bits with the option on and off."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from fqjax import xla_options
from fqjax.population.devices import cores

_STATUS = ("import json, fqjax; from fqjax import xla_options as x; "
           "print(json.dumps([x.SMALL_LOOPS, x.small_loops_active()]))")


def _run(code, **env_vars):
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", xla_options.SMALL_LOOP_ENV)}
    env.update(env_vars)
    out = subprocess.run([sys.executable, "-c", code], env=env, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def test_import_sets_the_option_unless_the_user_chose():
    assert _run(_STATUS) == ["set", True]
    assert _run(_STATUS, **{xla_options.SMALL_LOOP_ENV: "0"}) == ["off", False]
    # the user's own backend extra options are kept (here: XLA's small-loop pass off)
    user = "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=0"
    assert _run(_STATUS, XLA_FLAGS=user) == ["user", False]
    # other flags are kept beside the option
    count = f"--xla_force_host_platform_device_count={cores() + 1}"
    assert _run("import os, json, fqjax; print(json.dumps(os.environ['XLA_FLAGS']))",
                XLA_FLAGS=count) == (
        f"{count} --xla_backend_extra_options="
        f"{xla_options.SMALL_LOOP_OPTION}={xla_options.SMALL_LOOP_BYTES}")


@pytest.mark.skipif(cores() < 2, reason="needs a device with several cores")
def test_left_off_where_a_device_has_several_cores():
    """One device on several cores: XLA's threads within the device are worth more
    than one kernel per loop (measured: 24% slower with the option on 2 cores)."""
    assert _run(_STATUS, JAX_NUM_CPU_DEVICES="1") == ["threads", False]
    assert _run(_STATUS, XLA_FLAGS="--xla_force_host_platform_device_count=1") == [
        "threads", False]


def test_too_late_when_jax_has_started():
    code = ("import json, jax, jax.numpy as jnp; jnp.zeros(1).block_until_ready(); "
            "import fqjax; from fqjax import xla_options as x; print(json.dumps(x.SMALL_LOOPS))")
    assert _run(code) == "late"


_DIGESTS = textwrap.dedent("""
    import hashlib, json, jax, numpy as np, fqjax
    out = {}
    for name, sel, stepping, n in CASES:
        env = fqjax.make_env(name, max_steps=60)
        c = fqjax.default_config(env, selection=sel, blocks=2, trials_per_block=3)
        r = fqjax.train(3, c, None, n, env, stepping=stepping)
        h = hashlib.sha256()
        for x in (r.payoff, r.success, r.steps, r.best_fcs, *jax.tree.leaves(r.state)):
            h.update(np.ascontiguousarray(np.asarray(x)).tobytes())
        out[f"{name}/{sel}/{stepping}"] = h.hexdigest()
    print(json.dumps(out))
""")


def _same_bits(cases):
    code = f"CASES = {cases!r}\n" + _DIGESTS
    on = _run(code)
    off = _run(code, **{xla_options.SMALL_LOOP_ENV: "0"})
    assert on == off
    assert len(set(on.values())) == len(on)


@pytest.mark.slow   # 70 s: four programs compiled in two processes
def test_the_same_bits_with_small_loops_on_and_off():
    """Catches: a loop compiled into one kernel computing other float bits than its
    thunks (another fusion or summation order), in lockstep or on lanes (CartPole,
    40 and 24 learners: each case its own digest)."""
    _same_bits([("CartPole-v1", "optimistic", "lockstep", 40),
                ("CartPole-v1", "optimistic", "lanes", 24)])


@pytest.mark.slow
def test_the_same_bits_with_small_loops_on_and_off_everywhere():
    """The same in full chunks (600 CartPole learners: a full 512-learner chunk) and
    on the other tasks."""
    _same_bits([("CartPole-v1", "optimistic", "lockstep", 600),
                ("chase_ball", "optimistic", "lockstep", 24),
                ("chase_ball", "paper", "lanes", 24),
                ("MountainCar-v0", "optimistic", "lanes", 40),
                ("Acrobot-v1", "optimistic", "lockstep", 40)])


def test_bench_reports_the_option():
    from fqjax.app.bench import machine_facts
    facts = machine_facts()
    assert facts["small_loop_kernels"] is xla_options.small_loops_active()
    # pytest imports the test modules, and fqjax with them, before any test runs
    if xla_options.SMALL_LOOPS == "set":
        assert facts["small_loop_kernels"] is True


def test_every_population_program_is_compiled_with_the_options():
    """Every ``jax.jit`` of the population's programs (fqjax/population/) passes
    ``compiler_options=`` (YNNPACK's fusions off: sums over the learners that do not
    depend on the batch; module docstring of fqjax.xla_options). The bit checks that
    need the option (``test_full_chunks``) fail only on CPUs whose XLA uses YNNPACK
    there, so this reads the source.

    Catches: a program of programs.py or lanes.py compiled without the options."""
    import ast
    import pathlib
    import fqjax.population
    folder = pathlib.Path(fqjax.population.__file__).parent
    calls = []
    for path in sorted(folder.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and ast.unparse(node.func) == "jax.jit":
                calls.append((path.name, node.lineno,
                              {k.arg for k in node.keywords}))
    assert len(calls) >= 3, calls        # init and block (programs.py), lanes, the test
    missing = [(name, line) for name, line, kws in calls if "compiler_options" not in kws]
    assert not missing, f"jax.jit without compiler_options= at {missing}"
