"""A trial of fuzzy SARSA(lambda) with the GA, for one learner: begin, step, end.

``run_trial`` plays one trial from a start state of any environment (the protocol
of :mod:`fqjax.env`) and learns on-line, composing the equation modules of
:mod:`fqjax.core`: fuzzy inference (Eq. 2, 3), SARSA(lambda) (Eqs. 5, 6, 7, 12),
accuracy and fitness (Eqs. 9, 10) and the GA (Section III). ``run_trial`` =
``draw_trial`` (the trial's random numbers, from the learner's key) + ``trial``
= :func:`begin` (the GA picks the winners, the env resets) + :func:`step` until
the trial ends + :func:`end` (the winners' columns written back, payoff and
success).

Everything is written for one learner, and also accepts every array with trailing
batch axes (``q: f32[rules, actions, N]``, params leaves ``f32[N]``), which is how
the trainer steps N learners with the learner axis last and contiguous; ``vmap``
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

from fqjax import keys
from fqjax.core import fcs, ga, sarsa
from fqjax.core import fitness as accuracy_fitness
from fqjax.core.fuzzy import firing_strengths
from fqjax.env import calls
from fqjax.learner.randoms import TrialRandoms, draw_trial, step_noise, step_uniforms
from fqjax.learner.state import LearnerState


class TrialOutput(NamedTuple):
    payoff: jax.Array   # f32[]  normalised trial payoff in [0, 1]
    success: jax.Array  # bool[] the trial achieved the task (chase-ball: behind the ball)
    steps: jax.Array    # i32[]  environment steps the trial took
    winners: jax.Array  # i32[rules] the FCS used (chosen at the trial's start)


class Tables(NamedTuple):
    q: Any   # f32[rules] (winner columns) or f32[rules, actions]
    dq: Any
    f: Any
    e: Any   # eligibility traces, same shape


class Carry(NamedTuple):
    """What changes from step to step of a trial."""

    tables: Tables
    winners: Any         # i32[rules] (ga_period="step"; None within a fixed-winner trial)
    onehot: Any          # f32[rules, actions] mask of the winners (likewise)
    phi: jax.Array       # f32[rules] phi(s_t)
    env_state: Any
    fired: jax.Array     # i32[rules] steps each rule was active in this trial
    steps: jax.Array     # i32[] steps taken this trial
    done: jax.Array      # bool[]


class Context(NamedTuple):
    """What a trial fixes at its start (and the randoms its steps draw from)."""

    winners: jax.Array    # i32[rules] the winners chosen at the start
    onehot: jax.Array     # f32[rules, actions] their mask
    qmax_other: Any       # f32[rules] max q over the non-winner actions (trial mode)
    rand: TrialRandoms


def act(phi, winners, onehot, env, env_state, env_params, key, noise, config):
    """The FCS's command in s_t (the fuzzy vote, or max / blend) and the env's answer
    (state, obs, reward, terminal); ``key`` and ``noise`` are the step's. With
    continuous actions (``config.actions``) the env steps on the command's point, or
    on the blend of the winners' points (:func:`fqjax.core.fcs.mix_points`)."""
    batch_ndim = phi.ndim - 1
    if config.inference == "blend":
        weights = fcs.blend_weights(phi, onehot)
        none = jnp.full(phi.shape[1:], -1, jnp.int32)
        if config.actions is not None:
            action = fcs.mix_points(weights, config.actions)
            return none, calls.step(env, env_state, action, key, noise, env_params, batch_ndim)
        out = calls.step_blend(env, env_state, weights, key, noise, env_params, batch_ndim)
        return none, out
    if config.inference == "max":
        a = fcs.max_rule(phi, winners)
    else:
        a = fcs.vote(phi, onehot)
    if config.actions is not None:
        action = fcs.mix_points(fcs.one_hot(a[None], config.num_actions)[0], config.actions)
        return a, calls.step(env, env_state, action, key, noise, env_params, batch_ndim)
    return a, calls.step(env, env_state, a, key, noise, env_params, batch_ndim)


def learn(tables: Tables, mask, expand, phi_t, q_t, q_tp1, r_t, terminal,
          credit, live, params, config) -> Tables:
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
    kappa = accuracy_fitness.accuracy(x, params,
                                      "power" if config.accuracy == "power" else "exp")  # Eq. (9)
    rate = params.chi * phi_b if config.fitness_update == "weighted" else params.chi
    f = jnp.where(credit_b, accuracy_fitness.update_fitness(tables.f, kappa, rate),
                  tables.f)  # Eq. (10)
    dq = jnp.where(credit_b, dq_new, tables.dq)
    return Tables(q=q, dq=dq, f=f, e=e)


def _expand(config):
    """Rule-indexed values to the tables' shape (columns: as they are)."""
    if config.ga_period == "step":
        return lambda x: x[:, None]
    return lambda x: x


def begin(rand: TrialRandoms, state: LearnerState, start, params, config, env):
    """A trial's start: the GA (or egreedy's choice) picks the winners, the env resets
    from ``start``, traces at 0; returns (Context, Carry)."""
    n_act = state.q.shape[1]
    per_step = config.ga_period == "step"
    batch_ndim = rand.k_noise.ndim - 1       # trailing batch axes (0 for one learner)
    winners = ga.select_winners(rand.u_ga, state.q, state.fitness, params, config)
    onehot = fcs.one_hot(winners, n_act)
    env_state, obs = calls.reset(env, start, rand.k_reset, rand.reset_noise, params.env,
                                 batch_ndim)
    phi0 = firing_strengths(obs, config)
    if per_step:
        tables = Tables(q=state.q, dq=state.dq, f=state.fitness, e=jnp.zeros_like(state.q))
        qmax_other = None
    else:
        col = lambda t: fcs.winner_values(t, onehot)  # noqa: E731
        tables = Tables(q=col(state.q), dq=col(state.dq), f=col(state.fitness),
                        e=jnp.zeros_like(phi0))
        # max over the non-winner actions, fixed during the trial (for target="q").
        qmax_other = jnp.max(jnp.where(onehot > 0, -jnp.inf, state.q), axis=1)
    carry = Carry(tables=tables, winners=winners if per_step else None,
                  onehot=onehot if per_step else None, phi=phi0,
                  env_state=env_state, fired=jnp.zeros(state.fired.shape, jnp.int32),
                  steps=jnp.zeros(phi0.shape[1:], jnp.int32),
                  done=jnp.zeros(phi0.shape[1:], bool))
    return Context(winners=winners, onehot=onehot, qmax_other=qmax_other, rand=rand), carry


def _env_step(ctx: Context, t, c: Carry, w_t, onehot_t, params, config, env):
    """The command and the env's answer in step t, inside a ``cond`` on "some
    learner of the batch is live". The ``cond`` stays for XLA's sake even where the
    loop already ends with the last live learner: it bounds XLA's fusion, so the
    step's geometry is computed once, not re-derived inside every consumer
    (without it a 4096-learner chase-ball block took 1.64 instead of 0.40 s, the
    same bits). Under a user's vmap the predicate is batched and it is a select."""
    any_live = jnp.any(~c.done)
    noise_t = step_noise(ctx.rand.k_noise, t, env)  # outside: it enters the cond as a buffer

    def live():
        key_t = keys.step_key(ctx.rand.k_noise, t)
        return act(c.phi, w_t, onehot_t, env, c.env_state, params.env, key_t, noise_t, config)

    def skip():
        batch = c.done.shape
        return (jnp.full(batch, -1, jnp.int32),
                (c.env_state, jnp.zeros((len(env.obs_names),) + batch, jnp.float32),
                 jnp.zeros(batch, jnp.float32), c.done))

    a_t, (env_state, obs, r_t, terminal) = jax.lax.cond(any_live, live, skip)
    return any_live, a_t, env_state, obs, jnp.asarray(r_t, jnp.float32), \
        jnp.asarray(terminal, bool)


def step(ctx: Context, t, c: Carry, ga_uniforms: Callable, params, config, env) -> Carry:
    """Step t of the trial: act, observe, learn. A learner whose trial has ended is
    frozen: the tables by masking the update, the winners by ``where``, the env by
    its absorbing terminal state (or by ``where`` for an env without one; a
    ``where`` over the whole carry cost 15% of a step)."""
    per_step = config.ga_period == "step"
    w_t, onehot_t = (c.winners, c.onehot) if per_step else (ctx.winners, ctx.onehot)
    live = ~c.done
    any_live, a_t, env_state, obs, r_t, terminal = _env_step(ctx, t, c, w_t, onehot_t,
                                                             params, config, env)
    phi_tp1 = firing_strengths(obs, config)
    if per_step:
        mask = onehot_t > 0
        w_tp1 = ga.select_winners(ga_uniforms(t), c.tables.q, c.tables.f, params, config)
        onehot_tp1 = fcs.one_hot(w_tp1, onehot_t.shape[1])
        q_w = fcs.winner_values(c.tables.q, onehot_t)
        if config.target == "q":
            q_next = jnp.max(c.tables.q, axis=1)
        else:
            q_next = fcs.winner_values(c.tables.q, onehot_tp1)
    else:
        mask = True
        w_tp1 = onehot_tp1 = None
        q_w = c.tables.q
        q_next = jnp.maximum(ctx.qmax_other, q_w) if config.target == "q" else q_w
    q_t = fcs.q_value(c.phi, q_w)  # Eq. (3)
    q_tp1 = fcs.q_value(phi_tp1, q_next)
    active = (c.phi > params.phi_min) & live
    credit = active & (w_t == a_t) if config.credit == "action_set" else active
    tables = jax.lax.cond(
        any_live, lambda: learn(c.tables, mask, _expand(config), c.phi, q_t, q_tp1, r_t,
                                terminal, credit, live, params, config), lambda: c.tables)
    keep = lambda old, nw: jnp.where(c.done, old, nw)  # noqa: E731
    absorbing = getattr(env, "absorbing", False)
    return Carry(tables=tables, winners=keep(c.winners, w_tp1) if per_step else None,
                 onehot=keep(c.onehot, onehot_tp1) if per_step else None, phi=phi_tp1,
                 env_state=env_state if absorbing else jax.tree.map(keep, c.env_state,
                                                                    env_state),
                 fired=c.fired + active.astype(jnp.int32),
                 steps=c.steps + live.astype(jnp.int32), done=c.done | terminal)


def end(ctx: Context, c: Carry, state: LearnerState, params, config, env):
    """A trial's end: the winners' columns written back into the tables (trial mode),
    the fire counts added, payoff and success from the final env state; returns
    (LearnerState, TrialOutput)."""
    batch_ndim = ctx.rand.k_noise.ndim - 1
    tb = c.tables
    if config.ga_period == "step":
        q, dq, f = tb.q, tb.dq, tb.f
        final_winners = c.winners
    else:
        put = lambda full, column: jnp.where(ctx.onehot > 0, column[:, None], full)  # noqa: E731
        q, dq, f = put(state.q, tb.q), put(state.dq, tb.dq), put(state.fitness, tb.f)
        final_winners = ctx.winners
    es = c.env_state
    out = TrialOutput(payoff=calls.payoff(env, es, params.env, batch_ndim),
                      success=calls.success(env, es, params.env, batch_ndim), steps=c.steps,
                      winners=ctx.winners)
    # Stored as u8 (the state fits 2 KB); the trial itself works in i32.
    return LearnerState(q=q, dq=dq, fitness=f, winners=final_winners.astype(state.winners.dtype),
                        fired=state.fired + c.fired.astype(state.fired.dtype)), out


def trial(rand: TrialRandoms, ga_uniforms: Callable, state: LearnerState, start, params,
          config, env):
    """Plays and learns one trial from ``start`` (a start state of ``env``); returns
    (LearnerState, TrialOutput).

    ``ga_uniforms(t)`` gives the GA uniforms of step t (used with
    ``ga_period="step"``). The trial runs up to ``env.max_steps`` steps (the time
    limit, a truncation); once the environment is terminal the learner is frozen,
    so every learner in a batch runs the same loop, which ends as soon as all of
    them are done (a step with no live learner changes nothing, so the result is
    the same bits as running all env.max_steps steps; on CartPole most early
    trials end within 20 of its 500 steps).
    """
    ctx, carry = begin(rand, state, start, params, config, env)
    _, carry = jax.lax.while_loop(
        lambda loop: (loop[0] < env.max_steps) & jnp.any(~loop[1].done),
        lambda loop: (loop[0] + 1, step(ctx, loop[0], loop[1], ga_uniforms, params, config, env)),
        (jnp.int32(0), carry))
    return end(ctx, carry, state, params, config, env)


def trial_start(rand: TrialRandoms, t, params, config, env):
    """Trial t's start state: the env's test starts in turn (``start="paper"``:
    chase-ball's two poses alternating) or a random one (``start="random"``)."""
    batch_ndim = rand.k_start.ndim - 1
    if config.start == "random":
        return calls.random_start(env, rand.k_start, params.env, batch_ndim)
    return calls.test_start(env, t % env.num_test_starts, rand.k_start, params.env, batch_ndim)


def run_trial(key, state: LearnerState, start, params, config, env):
    """One trial of one learner from its trial ``key`` and a ``start`` state of the
    env (e.g. a chase-ball pose f32[3]); see :func:`trial`. ``key`` may be raw key
    data or a typed key (``jax.random.key``)."""
    key = keys.raw_key(key)
    rand = draw_trial(key, config, env)
    k_ga = keys.trial_keys(key)[0]
    return trial(rand, lambda t: step_uniforms(k_ga, t, config), state, start, params,
                 config, env)
