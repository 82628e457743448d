"""Fuzzy SARSA(lambda) credit assignment (design.md §2; Eqs. 5, 6, 7, 12).

Written for one transition of one learner. The tables (q, traces) may be the full
``f32[rules, actions]`` arrays with a one-hot winner mask, or just the winners'
column ``f32[rules]`` (mask 1): within a trial only the winners' entries change,
so both give the same numbers.
"""
from __future__ import annotations

import jax.numpy as jnp


def td_step(r_t, q_t, q_tp1, terminal_tp1, alpha, gamma):
    """Eq. (12): ``dQ = alpha (r_t + gamma Q(s_{t+1}) - Q(s_t))``.

    Q(s_{t+1}) counts as 0 when s_{t+1} is terminal; a time-limit truncation is
    not terminal, so it bootstraps.
    """
    bootstrap = jnp.where(terminal_tp1, 0.0, q_tp1)
    return alpha * (r_t + gamma * bootstrap - q_t)


def gradient_share(dq_total, phi_t):
    """Eq. (5): rule m's share of the update, ``dq_m = dQ phi_m(s_t)``."""
    return dq_total * phi_t


def replace_traces(e_tm1, phi_t, credit_mask, gamma, lambda_):
    """Eq. (6), fuzzy replacing traces.

    Entries credited at t (an active rule's winner) are set to phi_m(s_t); every
    other entry, the other actions of an active rule included, decays by
    gamma lambda. ``phi_t`` must broadcast against ``e_tm1``.
    """
    return jnp.where(credit_mask, phi_t, gamma * lambda_ * e_tm1)


def update_q(q, e_t, dq_total, beta, q_max):
    """Eq. (7): ``q_m^k <- q_m^k + beta dQ e(m, k)``, clipped to [-q_max, q_max].

    (Eq. 7 read with e = phi, design.md §2; the clip is a documented divergence guard.)
    """
    return jnp.clip(q + beta * dq_total * e_t, -q_max, q_max)
