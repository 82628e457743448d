"""Accuracy-based fitness (design.md §3; Eqs. 9, 10)."""
from __future__ import annotations

import jax.numpy as jnp


def accuracy(abs_dq, params, kind: str = "exp"):
    """Eq. (9): accuracy kappa of an individual from its update share ``x``.

    ``exp`` (the paper, with sharpness nu; the paper has nu = 1):
    ``kappa = eta exp(-nu (x - dq0))`` if ``x > dq0`` else ``eta``.
    ``power`` (Wilson 1995): ``kappa = eta (x / dq0)^(-nu)`` if ``x > dq0`` else
    ``eta``. ``signed``: ``exp`` on the signed share (the caller passes dq_m), so
    only positive surprises are penalised. ``abs_dq`` is |dq_m| for ``exp`` and
    ``power``. Always finite and in [0, eta].
    """
    x = jnp.asarray(abs_dq, jnp.float32)
    over = x > params.dq0
    if kind == "power":
        ratio = x / jnp.where(over, jnp.maximum(params.dq0, jnp.finfo(jnp.float32).tiny), 1.0)
        kappa = params.eta * jnp.power(jnp.where(over, ratio, 1.0), -params.nu)
    else:
        kappa = params.eta * jnp.exp(-params.nu * jnp.where(over, x - params.dq0, 0.0))
    return jnp.where(over, kappa, params.eta)


def update_fitness(f, kappa, rate):
    """Eq. (10), Widrow-Hoff: ``f <- f + chi (kappa - f)``; ``rate`` is chi (or chi phi)."""
    return f + rate * (kappa - f)
