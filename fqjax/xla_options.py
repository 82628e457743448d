"""XLA options: results independent of the batch size, and small loops as one kernel.

XLA:CPU (jaxlib 0.9) hands reductions above a size threshold to YNNPACK, which
sums in another order than XLA's own loops: summing 81 rules' values over 512
learners rounds differently from summing them over 256 (measured: ``jnp.sum(x,
axis=0)`` of ``f32[81, N]`` differs in the last bits for N >= 512; for 729 rules
from N = 256; 27 rules never). The trainer's results then depended on the chunk
size, and a last bit sometimes tipped a decision (2 of 1024 CartPole-v1 learners
over the protocol; docs/speed.md). Compiled with YNNPACK's fusions off, every
reduction sums in XLA's order whatever the batch, which is the order small
batches always had.

Small loops as one kernel: XLA:CPU runs a program as a sequence of *thunks* (one
per fused kernel, copy or control-flow op), and a ``while`` loop pays each of its
body's thunks every iteration, however few lanes or learners they touch. A loop
whose body moves fewer than ``xla_cpu_small_while_loop_byte_threshold`` bytes per
iteration (1024 by default in jaxlib 0.9) is compiled into one kernel instead. The
trainer's step loops move more than that, so ``import fqjax`` raises the threshold
where each CPU device has one core, as fqjax's own device count gives
(:func:`configure_small_loops`); XLA still leaves a loop to thunks when its body
holds something a single kernel cannot run (library calls, sorts, custom fusions).
Measured on a 2-core AMD EPYC, 2 CPU devices (``docs/speed.md``): the same bits on
every env in lockstep and on lanes, and 5-41% more learner-steps per second on
most rows of ``fqjax bench``. Only the CPU backend reads the option.
"""
from __future__ import annotations

import functools
import os

#: The option, per program (``jax.jit(..., compiler_options=...)``).
_NO_YNN = {"xla_cpu_experimental_ynn_fusion_type": ""}


@functools.lru_cache(maxsize=None)
def compiler_options() -> dict:
    """The options for fqjax's programs: YNNPACK fusions off where this XLA knows
    the option (a jaxlib without it has no YNNPACK fusions either), else none.
    Call it when compiling, not at import: it starts JAX's backend."""
    import jax
    import jax.numpy as jnp
    try:
        jax.jit(lambda x: x + 1, compiler_options=_NO_YNN).lower(jnp.zeros(1)).compile()
    except Exception:   # noqa: BLE001 - an XLA without the option rejects it by name
        return {}
    return dict(_NO_YNN)


#: The XLA:CPU option (a backend extra option) and the value ``import fqjax`` gives it:
#: high enough that any loop XLA can compile into one kernel is.
SMALL_LOOP_OPTION = "xla_cpu_small_while_loop_byte_threshold"
SMALL_LOOP_BYTES = 1_000_000_000
#: ``FQJAX_SMALL_LOOPS=0`` in the environment keeps XLA's own threshold.
SMALL_LOOP_ENV = "FQJAX_SMALL_LOOPS"

#: What :func:`configure_small_loops` did: "set", "user" (XLA_FLAGS already gives
#: backend extra options: left alone), "off" (``FQJAX_SMALL_LOOPS=0``), "threads"
#: (fewer CPU devices than cores: XLA's threads within a device are worth more),
#: "late" (JAX had started), "absent" (no JAX), or None (not run).
SMALL_LOOPS = None


def configure_small_loops(cpu_devices: int | None, cores: int) -> str:
    """Adds ``--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=
    SMALL_LOOP_BYTES`` to ``XLA_FLAGS`` if JAX's backend has not started (XLA reads
    its flags then) and each CPU device has at most one core (``cpu_devices`` >=
    ``cores``; None: unknown, set), unless the user set backend extra options (XLA
    takes one value of the flag: a second would replace theirs) or
    ``FQJAX_SMALL_LOOPS=0``. A loop compiled into one kernel runs on one thread,
    so where a device has several cores XLA's own threading wins (one device on 2
    cores: 24% slower with the option). Results are the same bits either way; only
    the speed differs."""
    global SMALL_LOOPS
    flags = os.environ.get("XLA_FLAGS", "")
    if os.environ.get(SMALL_LOOP_ENV, "1").strip() == "0":
        SMALL_LOOPS = "off"
    elif "xla_backend_extra_options" in flags:
        SMALL_LOOPS = "user"
    elif cpu_devices is not None and cpu_devices < cores:
        SMALL_LOOPS = "threads"
    else:
        try:
            from jax._src import xla_bridge
        except ImportError:
            SMALL_LOOPS = "absent"
            return SMALL_LOOPS
        if xla_bridge.backends_are_initialized():
            SMALL_LOOPS = "late"
        else:
            option = f"--xla_backend_extra_options={SMALL_LOOP_OPTION}={SMALL_LOOP_BYTES}"
            os.environ["XLA_FLAGS"] = f"{flags} {option}".strip()
            SMALL_LOOPS = "set"
    return SMALL_LOOPS


@functools.lru_cache(maxsize=None)
def small_loops_active() -> bool:
    """Whether this process's XLA compiles a loop of 4 KB per iteration into one
    kernel (``fqjax bench`` reports it). Starts JAX's backend."""
    import jax
    import jax.numpy as jnp

    def loop(x):
        return jax.lax.fori_loop(0, 3, lambda i, y: y * 0.5 + 1.0, x)
    try:
        text = jax.jit(loop).lower(jnp.zeros((32, 32), jnp.float32)).compile().as_text()
    except Exception:   # noqa: BLE001 - a backend without HLO text
        return False
    return "xla_cpu_small_call" in text
