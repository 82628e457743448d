"""One ABFQL learner: its state, and a trial of fuzzy SARSA(lambda) with the GA.

``init`` builds a :class:`LearnerState`; ``run_trial`` plays one trial from a
start state of any environment (the protocol of :mod:`fqjax.env`) and learns
on-line, composing the equation modules of :mod:`fqjax.core`:
fuzzy inference (Eq. 2, 3), SARSA(lambda) (Eqs. 5, 6, 7, 12), accuracy and
fitness (Eqs. 9, 10) and the GA (Section III).

Everything is written for one learner. ``run_trial`` = ``draw_trial`` (the
trial's random numbers, from the learner's key) + ``trial`` (the rest, pure
arithmetic). ``trial`` also accepts every array with trailing batch axes
(``q: f32[rules, actions, N]``, params leaves ``f32[N]``), which is how the
trainer steps N learners with the learner axis last and contiguous; ``vmap``
over ``run_trial`` gives the same numbers.

Within a trial with ``ga_period="trial"`` the winners are fixed, so only the
winners' column of each table can change: the trial works on those columns
(f32[rules]) and writes them back at the end, exactly as if it had updated the
full f32[rules, actions] tables (the other entries would receive 0 updates).
With ``ga_period="step"`` the full tables are updated every step.
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from fqjax import env as envcall
from fqjax import keys
from fqjax.config import Config
from fqjax.core import fcs, ga, rng, sarsa
from fqjax.core import fitness as acc
from fqjax.core.fuzzy import firing_strengths
from fqjax.keys import TAG_INIT, TAG_START, TAG_TEST, TAG_TRIAL  # noqa: F401 (re-exported)


@struct.dataclass
class LearnerState:
    """What a learner keeps between trials (traces are cleared at every trial)."""

    q: jax.Array        # f32[rules, actions]  q_m^k
    dq: jax.Array       # f32[rules, actions]  latest (or averaged) Delta q_m^k (Eq. 5)
    fitness: jax.Array  # f32[rules, actions]  accuracy fitness f_m^k (Eq. 10)
    winners: jax.Array  # u8[rules]            the FCS in use: w_m (i32 inside a trial)
    fired: jax.Array    # u16 or i32[rules]    steps on which rule m was active


class TrialOutput(NamedTuple):
    payoff: jax.Array   # f32[]  normalised trial payoff in [0, 1]
    success: jax.Array  # bool[] the trial achieved the task (chase-ball: behind the ball)
    steps: jax.Array    # i32[]  environment steps the trial took
    winners: jax.Array  # i32[rules] the FCS used (chosen at the trial's start)


class TrialRandoms(NamedTuple):
    """A trial's random numbers (drawn per learner from its trial key)."""

    u_ga: jax.Array         # f32[3, rules]            GA uniforms at the trial start
    reset_noise: jax.Array  # f32[env.reset_noise_size] normals for the env's reset
    k_reset: jax.Array      # u32[2] the env's reset key (reset_noise is drawn from it)
    k_noise: jax.Array      # u32[2] key of the per-step noise and step keys (step_noise)
    k_start: jax.Array      # u32[2] key of the trial's start state


def fired_dtype(total_steps: int):
    """The smallest exact counter for ``fired``: u16 if no rule can fire more than
    ``total_steps`` <= 65535 times (the paper protocol: 30000), else i32."""
    return jnp.uint16 if total_steps <= jnp.iinfo(jnp.uint16).max else jnp.int32


def init(key, params, config: Config, fired=jnp.int32) -> LearnerState:
    """A fresh learner: q = q_init, Delta q = 0, f = f_init, random winners.

    ``fired``: dtype of the fire counts (the trainer picks :func:`fired_dtype`
    of its protocol: u16 for the paper protocol).
    """
    shape = (config.num_rules, config.num_actions)
    q = jnp.full(shape, params.q_init, jnp.float32)
    winners = jax.random.randint(jax.random.fold_in(key, keys.TAG_INIT), shape[:1], 0, shape[1])
    return LearnerState(q=q, dq=jnp.zeros(shape, jnp.float32),
                        fitness=jnp.full(shape, params.f_init, jnp.float32),
                        winners=winners.astype(jnp.uint8),
                        fired=jnp.zeros(shape[:1], fired))


trial_keys = keys.trial_keys


def _normals(key, n: int, offset=0):
    """``n`` standard normals per key (``f32[n, B...]``); none when n is 0."""
    if n == 0:
        return jnp.zeros((0,) + key.shape[1:], jnp.float32)
    return rng.normal(key, (n,), offset=offset)


def draw_trial(key, config: Config, env) -> TrialRandoms:
    """Every random number a trial needs, from the learner's trial key.

    ``key`` is raw key data ``u32[2]``, or ``u32[2, B...]`` for a batch (the
    numbers then carry the same trailing batch axes). Drawn with
    :mod:`fqjax.core.rng`: the bits of ``jax.random`` (``split``, ``uniform``,
    ``normal``), in a form XLA fuses and vectorises over the batch.
    """
    k_ga, k_reset, k_noise = keys.trial_keys(key)
    return TrialRandoms(
        u_ga=ga.draw_uniforms(k_ga, config.num_rules),
        reset_noise=_normals(k_reset, getattr(env, "reset_noise_size", 0)),
        k_reset=k_reset, k_noise=k_noise, k_start=keys.start_key(key))


def step_noise(k_noise, t, env):
    """Step t's noise ``f32[noise_size, B...]``: row t of
    ``jax.random.normal(k_noise, (env.max_steps, env.noise_size))``, drawn inside
    the step. (A whole trial's noise drawn up front enters the step loop through a
    dynamic slice, which keeps XLA:CPU from vectorising every loop it fuses into.)
    """
    n = getattr(env, "noise_size", 0)
    return _normals(k_noise, n, offset=t * n)


def step_uniforms(k_ga, t, config: Config):
    """GA uniforms of step t with ``ga_period="step"`` (winners for s_{t+1})."""
    return ga.draw_uniforms(keys.ga_step_key(k_ga, t), config.num_rules)


class _Tables(NamedTuple):
    q: Any   # f32[rules] (winner columns) or f32[rules, actions]
    dq: Any
    f: Any
    e: Any   # eligibility traces, same shape


class _Carry(NamedTuple):
    tables: _Tables
    winners: Any         # i32[rules] (ga_period="step"; None within a fixed-winner trial)
    onehot: Any          # f32[rules, actions] mask of the winners (likewise)
    phi: jax.Array       # f32[rules] phi(s_t)
    env_state: Any
    fired: jax.Array     # i32[rules] steps each rule was active in this trial
    steps: jax.Array     # i32[] steps taken this trial
    done: jax.Array      # bool[]


def _act(phi, winners, onehot, env, env_state, env_params, key, noise, config: Config):
    """The FCS's command in s_t (the fuzzy vote, or max / blend) and the env's answer
    (state, obs, reward, terminal); ``key`` and ``noise`` are the step's."""
    bnd = phi.ndim - 1
    if config.inference == "blend":
        weights = fcs.blend_weights(phi, onehot)
        out = envcall.step_blend(env, env_state, weights, key, noise, env_params, bnd)
        return jnp.full(phi.shape[1:], -1, jnp.int32), out
    if config.inference == "max":
        a = fcs.max_rule(phi, winners)
    else:
        a = fcs.vote(phi, onehot)
    return a, envcall.step(env, env_state, a, key, noise, env_params, bnd)


def _learn(tables: _Tables, mask, expand, phi_t, q_t, q_tp1, r_t, terminal,
           credit, live, params, config: Config) -> _Tables:
    """One fuzzy SARSA(lambda) + accuracy update, for columns or full tables.

    A learner whose trial has ended (``live`` false) keeps q, Delta q and f
    exactly; its traces are left to change (they are cleared at the next trial
    and never read again in this one)."""
    dq_total = sarsa.td_step(r_t, q_t, q_tp1, terminal, params.alpha, params.gamma)  # Eq. (12)
    credit_b = expand(credit) & mask
    phi_b = expand(phi_t)
    e = sarsa.replace_traces(tables.e, phi_b, credit_b, params.gamma, params.lambda_)  # Eq. (6)
    q = jnp.where(live, sarsa.update_q(tables.q, e, dq_total, params.beta, params.q_max),
                  tables.q)  # Eq. (7)
    share = sarsa.gradient_share(dq_total, phi_b)  # Eq. (5)
    if config.dq_estimate == "latest":
        dq_new = share
        x = share if config.accuracy == "signed" else jnp.abs(share)
    else:   # XCS: accuracy from the running average of the error (|share|, or signed)
        err = share if config.accuracy == "signed" else jnp.abs(share)
        dq_new = tables.dq + params.chi * (err - tables.dq)
        x = dq_new
    kappa = acc.accuracy(x, params, "power" if config.accuracy == "power" else "exp")  # Eq. (9)
    rate = params.chi * phi_b if config.fitness_update == "weighted" else params.chi
    f = jnp.where(credit_b, acc.update_fitness(tables.f, kappa, rate), tables.f)  # Eq. (10)
    dq = jnp.where(credit_b, dq_new, tables.dq)
    return _Tables(q=q, dq=dq, f=f, e=e)


def trial(rand: TrialRandoms, ga_uniforms: Callable, state: LearnerState, start, params,
          config: Config, env):
    """Plays and learns one trial from ``start`` (a start state of ``env``); returns
    (LearnerState, TrialOutput).

    ``ga_uniforms(t)`` gives the GA uniforms of step t (used with
    ``ga_period="step"``). The GA (or egreedy's choice) picks the winners at the
    start (``ga_period="trial"``), or before every step (``"step"``). Traces start
    at 0. The trial runs up to ``env.max_steps`` steps (the time limit, a
    truncation); once the environment is terminal the learner is frozen, so every
    learner in a batch runs the same loop, which ends when all of them are done.
    """
    n_act = state.q.shape[1]
    per_step = config.ga_period == "step"
    absorbing = getattr(env, "absorbing", False)
    bnd = rand.k_noise.ndim - 1       # trailing batch axes (0 for one learner)
    winners = ga.select_winners(rand.u_ga, state.q, state.fitness, params, config)
    onehot = fcs.one_hot(winners, n_act)
    env_state, obs = envcall.reset(env, start, rand.k_reset, rand.reset_noise, params.env, bnd)
    phi0 = firing_strengths(obs, config)
    n_obs = len(env.obs_names)

    if per_step:
        tables = _Tables(q=state.q, dq=state.dq, f=state.fitness, e=jnp.zeros_like(state.q))
        expand = lambda x: x[:, None]  # noqa: E731
        qmax_other = None
    else:
        col = lambda t: fcs.winner_values(t, onehot)  # noqa: E731
        tables = _Tables(q=col(state.q), dq=col(state.dq), f=col(state.fitness),
                         e=jnp.zeros_like(phi0))
        expand = lambda x: x  # noqa: E731
        # max over the non-winner actions, fixed during the trial (for target="q").
        qmax_other = jnp.max(jnp.where(onehot > 0, -jnp.inf, state.q), axis=1)

    def body(tc):
        t, c = tc
        # Trial mode: the winners are fixed, so they stay out of the carry.
        w_t, onehot_t = (c.winners, c.onehot) if per_step else (winners, onehot)
        live = ~c.done
        # The loop below ends once every learner of the batch is done, so here some
        # learner is live (under a user's vmap the predicate is batched and the
        # `cond`s become selects). The `cond`s stay for XLA's sake: they bound its
        # fusion, so the step's geometry is computed once, not re-derived inside
        # every consumer (without them a 4096-learner chase-ball block took 1.64
        # instead of 0.40 s, the same bits).
        any_live = jnp.any(live)
        noise_t = step_noise(rand.k_noise, t, env)  # outside: it enters the cond as a buffer

        def act():
            key_t = keys.step_key(rand.k_noise, t)
            return _act(c.phi, w_t, onehot_t, env, c.env_state, params.env, key_t, noise_t,
                        config)

        def skip():
            batch = c.done.shape
            return (jnp.full(batch, -1, jnp.int32),
                    (c.env_state, jnp.zeros((n_obs,) + batch, jnp.float32),
                     jnp.zeros(batch, jnp.float32), c.done))

        a_t, (env_state, obs, r_t, terminal) = jax.lax.cond(any_live, act, skip)
        terminal = jnp.asarray(terminal, bool)
        r_t = jnp.asarray(r_t, jnp.float32)
        phi_tp1 = firing_strengths(obs, config)
        if per_step:
            mask = onehot_t > 0
            w_tp1 = ga.select_winners(ga_uniforms(t), c.tables.q, c.tables.f, params, config)
            onehot_tp1 = fcs.one_hot(w_tp1, n_act)
            q_w = fcs.winner_values(c.tables.q, onehot_t)
            if config.target == "q":
                q_next = jnp.max(c.tables.q, axis=1)
            else:
                q_next = fcs.winner_values(c.tables.q, onehot_tp1)
        else:
            mask = True
            w_tp1 = onehot_tp1 = None
            q_w = c.tables.q
            q_next = jnp.maximum(qmax_other, q_w) if config.target == "q" else q_w
        q_t = fcs.q_value(c.phi, q_w)  # Eq. (3)
        q_tp1 = fcs.q_value(phi_tp1, q_next)
        # Once a learner's trial has ended it is frozen: the tables by masking the
        # update, the winners by `where`, the environment by its absorbing
        # terminal state (or by `where` for an env without one). A `where` over
        # the whole carry cost 15% of a step.
        active = (c.phi > params.phi_min) & live
        credit = active & (w_t == a_t) if config.credit == "action_set" else active
        tables = jax.lax.cond(
            any_live, lambda: _learn(c.tables, mask, expand, c.phi, q_t, q_tp1, r_t, terminal,
                                     credit, live, params, config), lambda: c.tables)
        keep = lambda old, nw: jnp.where(c.done, old, nw)  # noqa: E731
        new = _Carry(tables=tables, winners=keep(c.winners, w_tp1) if per_step else None,
                     onehot=keep(c.onehot, onehot_tp1) if per_step else None, phi=phi_tp1,
                     env_state=env_state if absorbing
                     else jax.tree.map(keep, c.env_state, env_state),
                     fired=c.fired + active.astype(jnp.int32),
                     steps=c.steps + live.astype(jnp.int32), done=c.done | terminal)
        return t + 1, new

    carry = _Carry(tables=tables, winners=winners if per_step else None,
                   onehot=onehot if per_step else None, phi=phi0,
                   env_state=env_state, fired=jnp.zeros(state.fired.shape, jnp.int32),
                   steps=jnp.zeros(phi0.shape[1:], jnp.int32),
                   done=jnp.zeros(phi0.shape[1:], bool))
    # The loop stops at the time limit or as soon as every learner of the batch has
    # finished (a step with no live learner changes nothing, so the result is the
    # same bits as running all env.max_steps steps; on CartPole most early trials
    # end within 20 of its 500 steps).
    _, carry = jax.lax.while_loop(
        lambda tc: (tc[0] < env.max_steps) & jnp.any(~tc[1].done), body,
        (jnp.int32(0), carry))
    tb = carry.tables
    if per_step:
        q, dq, f = tb.q, tb.dq, tb.f
        final_winners = carry.winners
    else:
        put = lambda full, column: jnp.where(onehot > 0, column[:, None], full)  # noqa: E731
        q, dq, f = put(state.q, tb.q), put(state.dq, tb.dq), put(state.fitness, tb.f)
        final_winners = winners
    es = carry.env_state
    out = TrialOutput(payoff=envcall.payoff(env, es, params.env, bnd),
                      success=envcall.success(env, es, params.env, bnd), steps=carry.steps,
                      winners=winners)
    # Stored as u8 (the state fits 2 KB); the trial itself works in i32.
    return LearnerState(q=q, dq=dq, fitness=f, winners=final_winners.astype(state.winners.dtype),
                        fired=state.fired + carry.fired.astype(state.fired.dtype)), out


def trial_start(rand: TrialRandoms, t, params, config: Config, env):
    """Trial t's start state: the env's test starts in turn (``start="paper"``:
    chase-ball's two poses alternating) or a random one (``start="random"``)."""
    bnd = rand.k_start.ndim - 1
    if config.start == "random":
        return envcall.random_start(env, rand.k_start, params.env, bnd)
    return envcall.test_start(env, t % env.num_test_starts, rand.k_start, params.env, bnd)


def run_trial(key, state: LearnerState, start, params, config: Config, env):
    """One trial of one learner from its trial ``key`` and a ``start`` state of the
    env (e.g. a chase-ball pose f32[3]); see :func:`trial`. ``key`` may be raw key
    data or a typed key (``jax.random.key``)."""
    key = as_raw_key(key)
    rand = draw_trial(key, config, env)
    k_ga = keys.trial_keys(key)[0]
    return trial(rand, lambda t: step_uniforms(k_ga, t, config), state, start, params,
                 config, env)


def as_raw_key(key):
    """Raw ``u32[2]`` key data from a raw or typed (``jax.random.key``) key."""
    key = jnp.asarray(key) if not isinstance(key, jax.Array) else key
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jax.random.key_data(key)
    return key
