"""The environment protocol: what fqjax's learner and trainer call.

An environment is a stateless object holding a few static facts and pure
functions, in the style of gymnax and brax: whatever changes during a trial lives
in an explicit *state* pytree, and every number that configures the task lives in
an explicit *params* pytree (a ``flax.struct`` dataclass), passed last, so that a
batch of learners can differ in any of them. fqjax never imports an environment
module; it calls these members (see "Writing an environment" in the README, and
``tests/test_user_env.py`` for a complete one written from this page alone).

Randomness is handed in, never drawn from a global: each function that may be
random gets a ``key`` (raw ``u32[2]`` key data, as ``jax.random`` accepts), and an
env that prefers standard normals drawn for it says how many (``noise_size``,
``reset_noise_size``) and gets them as ``noise`` (``f32[size]``, drawn from the
same ``key`` stream by the trainer; ``f32[0]`` when the size is 0). Use one or
the other.

Batching: fqjax runs thousands of learners with the learner axis *last*. An env
whose ``reset``/``step``/``payoff``/``success`` accept trailing batch axes on every
argument (``batched = True``, as chase-ball does for speed) is called directly;
otherwise (the default) fqjax ``vmap``\\ s them over the trailing axes, so an env
author writes every function for one environment. The start functions
(``random_start``, ``test_start``) are always written for one environment.
"""
from __future__ import annotations

from typing import Any, Protocol, Sequence, runtime_checkable

from fqjax.env import actions

#: Members an environment must have (the protocol below); checked by check_env.
REQUIRED = ("name", "obs_names", "command_names", "max_steps", "params", "obs_bounds",
            "check_params", "random_start", "test_start", "num_test_starts", "reset", "step",
            "payoff", "success")
#: What an env with continuous actions has in place of ``command_names``.
CONTINUOUS = ("action_names", "action_bounds")


@runtime_checkable
class Environment(Protocol):
    """The interface of an fqjax environment (attributes, then pure functions).

    Attributes:
      name: the env's name (``make_env(name)`` rebuilds a registered one).
      obs_names: names of the observation's inputs; the observation is
        ``f32[len(obs_names)]`` and the FCS has one fuzzy partition per input.
      command_names: names of the discrete commands; a command is an index into it.
        An env with continuous actions has instead ``action_names`` (one name per
        action dimension) and ``action_bounds(params) -> ((low, high), ...)`` (finite,
        per dimension); its ``step`` takes an action ``f32[dims]``, and the
        learner's commands are points of that space (``Config.actions``,
        :mod:`fqjax.env.actions`).
      max_steps: the trial length in steps (static). Reaching it is a time-limit
        *truncation*: SARSA bootstraps there; only ``terminal`` ends without one.
      params: the default numeric params (a pytree; each leaf a number or bool).
      num_test_starts: how many start states the greedy test uses (and the
        ``Config(start="paper")`` schedule cycles through, trial t using
        ``test_start(t % num_test_starts)``).
      noise_size, reset_noise_size: standard normals per step / per reset the
        trainer draws for the env (optional, default 0).
      batched: ``reset``/``step``/``payoff``/``success`` take trailing batch axes
        (optional, default False: fqjax vmaps them).
      absorbing: stepping a terminal state leaves it unchanged with reward 0
        (optional, default False: fqjax freezes a finished learner's env state
        with ``where``).
      spec: ``dict`` of ``make_env`` arguments that rebuild this env, recorded in
        results and FCS files (optional).
      reward_range: ``(low, high)`` of the per-step reward (optional: the
        ``optimistic`` mode's derived q_init and q guard read it, else the reward
        range random commands show; the gymnax adapter declares it).
      default_centers: recommended partitions, one tuple of centres per input
        (optional: ``fqjax.default_config`` uses them; chase-ball's).
      recommended_params: ``{selection: {Params field: value}}`` the env
        recommends (optional: ``default_params`` puts them over the derived
        numbers; chase-ball's ``optimistic`` numbers).

    Functions (``key`` first, ``params`` last; see the module docstring for keys,
    noise and batching):
      obs_bounds(params) -> ((low, high), ...) per input: the declared range, for
        :func:`fqjax.default_config`'s partitions (``inf`` for unbounded inputs).
      check_params(params) -> None: host-side checks of the env's numbers (each leaf
        a scalar or ``f32[N]``); raise ``ValueError`` naming ``env.FIELD``, the value
        and what is allowed. fqjax has already checked that every leaf is a finite
        number (or a bool where the default is a bool) of a valid shape.
      random_start(key, params) -> start: a random start state spec (any pytree).
      test_start(index, key, params) -> start: the index-th start of the greedy
        test (``index`` a traced int; ``key`` for envs whose test starts are random).
      reset(start, key, noise, params) -> (state, obs f32[inputs]).
      step(state, command, key, noise, params) -> (state, obs, reward f32[],
        terminal bool[]): one control step on command index ``command`` (i32[]), or
        on the action ``f32[dims]`` for an env with continuous actions.
      payoff(state, params) -> f32[] in [0, 1]: the trial's normalised payoff,
        from its final state (1 = the best possible trial).
      success(state, params) -> bool[]: the trial achieved the task.
      step_blend(state, weights, key, noise, params) (optional): a step on the
        convex mix ``weights f32[commands]`` of the commands (``inference="blend"``).
    """

    name: str
    obs_names: Sequence[str]
    command_names: Sequence[str]
    max_steps: int
    params: Any
    num_test_starts: int

    def obs_bounds(self, params) -> Sequence[tuple[float, float]]: ...

    def check_params(self, params) -> None: ...

    def random_start(self, key, params): ...

    def test_start(self, index, key, params): ...

    def reset(self, start, key, noise, params): ...

    def step(self, state, command, key, noise, params): ...

    def payoff(self, state, params): ...

    def success(self, state, params): ...


def check_env(env) -> None:
    """Checks that ``env`` has the protocol's members, with an error naming the first
    one missing or malformed (host-side, before anything compiles)."""
    continuous = hasattr(env, "action_bounds")
    required = [m for m in REQUIRED if m != "command_names"] + list(CONTINUOUS) \
        if continuous else REQUIRED
    missing = [m for m in required if not hasattr(env, m)]
    if missing:
        raise TypeError(f"env {type(env).__name__} lacks {missing}: an fqjax environment "
                        "needs the members of fqjax.env.Environment (README, 'Writing an "
                        "environment')")
    for attr in ("obs_names", "action_names" if continuous else "command_names"):
        names = tuple(getattr(env, attr))
        if not names or not all(isinstance(n, str) and n for n in names):
            raise ValueError(f"env.{attr} must be a non-empty sequence of names, got {names!r}")
        if len(set(names)) != len(names):
            raise ValueError(f"env.{attr} has repeated names: {names!r}")
    for attr in ("max_steps", "num_test_starts"):
        value = getattr(env, attr)
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"env.{attr} must be a positive int, got {value!r}")
    for attr in ("noise_size", "reset_noise_size"):
        value = getattr(env, attr, 0)
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise ValueError(f"env.{attr} must be an int >= 0, got {value!r}")



def check_fits(env, config) -> None:
    """The env fits ``config`` (a :class:`fqjax.Config`): inputs, commands, start
    schedule, blend (host-side, before anything compiles)."""
    check_env(env)
    actions.check_points(env, config)
    if not actions.is_continuous(env) and len(env.command_names) != config.num_actions:
        raise ValueError(f"the env has {len(env.command_names)} commands "
                         f"{tuple(env.command_names)}, but Config.num_actions = "
                         f"{config.num_actions} (fqjax.default_config(env) sets it)")
    if len(env.obs_names) != config.num_inputs:
        raise ValueError(f"the env has {len(env.obs_names)} inputs {tuple(env.obs_names)}, "
                         f"but Config.centers has {config.num_inputs} rows "
                         "(fqjax.default_config(env) builds its partitions)")
    if config.inference == "blend" and not (hasattr(env, "step_blend")
                                            or actions.is_continuous(env)):
        raise ValueError(f"Config.inference='blend' needs env.step_blend (a step on a mix of "
                         f"commands); {type(env).__name__} has none")
    own = getattr(env, "start", None)
    if own is not None and own != config.start:
        raise ValueError(f"the trainer takes its start schedule from Config.start "
                         f"({config.start!r}), but the env was built with start={own!r}: "
                         f"use Config(start={own!r}) or an env with start={config.start!r}")
