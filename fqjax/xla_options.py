"""XLA compile options that keep results independent of the batch size.

XLA:CPU (jaxlib 0.9) hands reductions above a size threshold to YNNPACK, which
sums in another order than XLA's own loops: summing 81 rules' values over 512
learners rounds differently from summing them over 256 (measured: ``jnp.sum(x,
axis=0)`` of ``f32[81, N]`` differs in the last bits for N >= 512; for 729 rules
from N = 256; 27 rules never). The trainer's results then depended on the chunk
size, and a last bit sometimes tipped a decision (2 of 1024 CartPole-v1 learners
over the protocol; docs/speed.md). Compiled with YNNPACK's fusions off, every
reduction sums in XLA's order whatever the batch, which is the order small
batches always had.
"""
from __future__ import annotations

import functools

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
