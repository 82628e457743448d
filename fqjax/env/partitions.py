"""Fuzzy partitions for any environment (:func:`default_centers`; ``fqjax.default_config``
builds its Config on them).

The rule for each input i of ``env.obs_names``, with ``n`` sets:

1. If the env recommends partitions (``env.default_centers``, chase-ball's
   d = (20, 60, 120) cm and angles at +-20 degrees) with ``n`` sets for that
   input, they are used.
2. Otherwise, if the declared range ``env.obs_bounds(params)[i] = (low, high)`` is
   finite, the ``n`` centres are evenly spaced from ``low`` to ``high`` (the outer
   sets are shoulders, so values beyond the range keep full membership).
3. An unbounded input (an infinite bound, e.g. a velocity) takes its range from
   the data: the 2.5% and 97.5% quantiles of that input over ``probe_episodes``
   episodes of uniformly random commands from the env's random starts (key 0; a
   fixed, seeded sample, so the partition is the same every time). A bound the
   env does declare is kept; the quantile replaces only the missing one(s).
   (``optimistic``'s defaults narrow the quantiles to 25-75% where random play
   fails fast: ``fqjax.env.derived.derived_quantiles``.)

The rule base is always the full grid of the inputs' sets.
"""
from __future__ import annotations

import math
import weakref

import jax
import jax.numpy as jnp
import numpy as np

from fqjax.config import MAX_RULES
from fqjax.env import actions

#: Episodes of random commands behind the range of an unbounded input.
PROBE_EPISODES = 64
#: The quantiles of the probe's values that bound an unbounded input.
PROBE_QUANTILES = (0.025, 0.975)


def probe_episodes(env, episodes: int = PROBE_EPISODES, seed: int = 0, params=None):
    """``episodes`` episodes of uniformly random commands (for continuous actions: points
    uniform within the bounds) from the env's random starts (key ``seed``), as read-only NumPy arrays: (first observations ``f32[E, inputs]``,
    observations after each step ``f32[E, T, inputs]``, rewards ``f32[E, T]``,
    terminal ``bool[E, T]``, and ``ended bool[E, T]``: the episode had already ended
    before step t). Kept per env object and numbers: a sweep asks for every
    configuration's defaults, and the probe compiles the env's episode."""
    params = env.params if params is None else params
    leaves, tree = jax.tree.flatten(params)
    key = (episodes, seed, str(tree), tuple(np.asarray(x).tobytes() for x in leaves))
    try:
        cache = _PROBES.setdefault(env, {})
    except TypeError:                       # an env not weakly referable, or unhashable
        cache = {}
    if key not in cache:
        cache[key] = _probe(env, episodes, seed, params)
    return cache[key]


_PROBES: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _random_command(env, params):
    """A function of a key giving a uniformly random command: an index of
    ``env.command_names``, or for an env with continuous actions a point drawn
    uniformly within ``env.action_bounds``."""
    if not actions.is_continuous(env):
        k = len(env.command_names)
        return lambda key: jax.random.randint(key, (), 0, k)
    lo, hi = (np.asarray(b, np.float32) for b in zip(*actions.action_bounds(env, params)))
    return lambda key: jax.random.uniform(key, lo.shape, jnp.float32, lo, hi)


def _probe(env, episodes, seed, params):
    command = _random_command(env, params)
    n_noise = getattr(env, "noise_size", 0)
    n_reset = getattr(env, "reset_noise_size", 0)

    def episode(key):
        k_start, k_reset, k_run = jax.random.split(key, 3)
        start = env.random_start(k_start, params)
        state, obs = env.reset(start, k_reset, jax.random.normal(k_reset, (n_reset,)), params)

        def body(carry, key_t):
            state, done = carry
            k_a, k_step = jax.random.split(key_t)
            a = command(k_a)
            s2, obs, reward, terminal = env.step(state, a, k_step,
                                                 jax.random.normal(k_step, (n_noise,)), params)
            s2 = jax.tree.map(lambda o, n: jnp.where(done, o, n), state, s2)
            terminal = jnp.asarray(terminal, bool)
            return (s2, done | terminal), (jnp.asarray(obs, jnp.float32),
                                           jnp.asarray(reward, jnp.float32), terminal, done)

        _, steps = jax.lax.scan(body, (state, jnp.zeros((), bool)),
                                jax.random.split(k_run, env.max_steps))
        return (jnp.asarray(obs, jnp.float32), *steps)

    out = jax.jit(jax.vmap(episode))(jax.random.split(jax.random.PRNGKey(seed), episodes))
    out = tuple(np.array(x) for x in out)
    for x in out:
        x.setflags(write=False)
    return out


def probe_observations(env, episodes: int = PROBE_EPISODES, seed: int = 0, params=None):
    """``f32[samples, inputs]``: every observation of ``episodes`` episodes of
    uniformly random commands from the env's random starts (until terminal)."""
    obs0, obs_t, _, _, ended = probe_episodes(env, episodes, seed, params)
    obs = np.concatenate([obs0[:, None], obs_t], axis=1)
    done = np.concatenate([np.zeros((len(ended), 1), bool), ended], axis=1)
    return obs[~done]


def default_centers(env, sets_per_input=3, params=None, quantiles=PROBE_QUANTILES):
    """Per input, ``n`` ascending centres by the rule of this module's docstring.

    ``sets_per_input``: an int for every input, or one per input; ``quantiles``: the
    (low, high) probe quantiles that bound an unbounded input, or a function of no
    arguments that gives them (called only once the counts are checked and an
    unbounded input needs them: it may run the probe).
    """
    params = env.params if params is None else params
    names = tuple(env.obs_names)
    if isinstance(sets_per_input, int) and not isinstance(sets_per_input, bool):
        counts = (sets_per_input,) * len(names)
    else:
        counts = tuple(sets_per_input)
    if len(counts) != len(names) or not all(isinstance(c, int) and not isinstance(c, bool)
                                            and c >= 2 for c in counts):
        raise ValueError(f"sets_per_input must be an int >= 2 or one per input "
                         f"({len(names)}: {names}), got {sets_per_input!r}")
    if math.prod(counts) > MAX_RULES:
        raise ValueError(f"{' x '.join(map(str, counts))} sets give {math.prod(counts):,} rules; "
                         f"at most {MAX_RULES:,} are supported")
    recommended = getattr(env, "default_centers", None)
    bounds = [tuple(float(v) for v in b) for b in env.obs_bounds(params)]
    if len(bounds) != len(names):
        raise ValueError(f"env.obs_bounds gives {len(bounds)} ranges for {len(names)} inputs")
    probe = None
    centers = []
    for i, (n, (lo, hi)) in enumerate(zip(counts, bounds)):
        if recommended is not None and len(recommended[i]) == n:
            centers.append(tuple(float(c) for c in recommended[i]))
            continue
        if not (math.isfinite(lo) and math.isfinite(hi)):
            if probe is None:
                probe = probe_observations(env, params=params)
                quantiles = quantiles() if callable(quantiles) else quantiles
            q_lo, q_hi = np.quantile(probe[:, i], quantiles)
            lo = lo if math.isfinite(lo) else float(q_lo)
            hi = hi if math.isfinite(hi) else float(q_hi)
        if not hi > lo:
            raise ValueError(f"input {names[i]!r}: its range [{lo}, {hi}] is empty; give "
                             "Config(centers=...) explicitly")
        centers.append(tuple(float(np.float32(c)) for c in np.linspace(lo, hi, n)))
    return tuple(centers)
