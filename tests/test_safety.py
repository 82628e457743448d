"""Bad input gives a clear error; valid extreme params never produce NaN or inf."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fqjax

from fqjax.config import _RANGES

FIELDS = sorted(_RANGES)
COMMON_BAD = st.one_of(st.just(float("nan")), st.just(float("inf")), st.just(-float("inf")),
                       st.text(max_size=3), st.none(), st.booleans(),
                       st.lists(st.floats(0, 1), min_size=2, max_size=5))


def out_of_range(lo, hi, lo_open, hi_open):
    """Values just outside [lo, hi] (or equal to an open end), and far outside."""
    options = []
    if math.isfinite(lo):
        options += [st.floats(lo - 1e9, lo - 1e-6)] + ([st.just(lo)] if lo_open else [])
    if math.isfinite(hi):
        options += [st.floats(hi + 1e-6, hi + 1e9)] + ([st.just(hi)] if hi_open else [])
    return st.one_of(*options) if options else st.nothing()


@st.composite
def bad_learner_value(draw):
    field = draw(st.sampled_from(FIELDS))
    return field, draw(st.one_of(COMMON_BAD, out_of_range(*_RANGES[field])))


@settings(max_examples=300, deadline=None)
@given(case=bad_learner_value())
def test_random_bad_params_give_a_clear_error(case):
    field, value = case
    params = fqjax.default_params().replace(**{field: value})
    with pytest.raises((ValueError, TypeError)) as err:
        fqjax.validate_params(params, num_learners=7)
    assert f"params.{field}" in str(err.value), (field, value, str(err.value))


# Chase-ball's numbers (envs/chase_ball.py): (low, high, low_open, high_open); the
# ball's and goal's coordinates must lie on the pitch; camera is a bool.
INF = math.inf
ENV_RANGES = {
    **{f: (0.0, INF, True, True) for f in ("field_width", "field_height", "dt", "d_near")},
    **{f: (0.0, INF, False, True) for f in (
        "v_forward", "v_diagonal", "w_diagonal", "w_turn", "motion_noise", "heading_noise",
        "sense_noise_d", "sense_noise_angle", "memory_noise_growth", "behind_offset",
        "success_bonus")},
    **{f: (0.0, math.pi, True, False) for f in ("fov", "behind_ball_angle",
                                                 "behind_goal_angle")},
    "ball_x": (0.0, 300.0, False, False), "goal_x": (0.0, 300.0, False, False),
    "ball_y": (0.0, 200.0, False, False), "goal_y": (0.0, 200.0, False, False),
}


def test_every_env_field_has_a_range_here():
    import dataclasses

    from fqjax_envs import EnvParams
    assert set(ENV_RANGES) | {"camera"} == {f.name for f in dataclasses.fields(EnvParams)}


@st.composite
def bad_env_value(draw):
    field = draw(st.sampled_from(sorted(ENV_RANGES) + ["camera"]))
    if field == "camera":   # a bool field: numbers (even 0 / 1), text, None are refused
        return field, draw(st.one_of(st.floats(allow_nan=True), st.integers(-3, 3),
                                     st.text(max_size=3), st.none()))
    return field, draw(st.one_of(COMMON_BAD, out_of_range(*ENV_RANGES[field])))


@settings(max_examples=300, deadline=None)
@given(case=bad_env_value())
def test_random_bad_env_params_give_a_clear_error_before_compiling(case):
    field, value = case
    p = fqjax.default_params()
    p = p.replace(env=p.env.replace(**{field: value}))
    with pytest.raises((ValueError, TypeError)) as err:
        fqjax.validate_params(p, num_learners=7)
    assert f"params.env.{field}" in str(err.value), (field, value, str(err.value))


def test_bad_env_params_stop_train_before_it_compiles():
    from fqjax.population.programs import _compiled_programs
    before = _compiled_programs.cache_info().currsize
    p = fqjax.default_params()
    config = fqjax.Config(blocks=1, trials_per_block=7)   # a structure not compiled before
    for field, value in (("dt", True), ("ball_x", 1e6), ("fov", float("nan"))):
        with pytest.raises((ValueError, TypeError), match=f"params.env.{field}"):
            fqjax.train(0, config, p.replace(env=p.env.replace(**{field: value})), 3)
    assert _compiled_programs.cache_info().currsize == before


@settings(max_examples=60, deadline=None)
@given(name=st.sampled_from(sorted(fqjax.MODES)), value=st.text(max_size=8))
def test_random_bad_modes_give_a_clear_error(name, value):
    if value in fqjax.MODES[name]:
        return
    with pytest.raises(ValueError, match=f"Config.{name} must be one of"):
        fqjax.Config(**{name: value})


EXTREMES = [
    dict(alpha=1.0, beta=1.0, gamma=1.0, lambda_=1.0),          # largest steps, no decay
    dict(alpha=1e-7, beta=1e-7, chi=1e-7),
    dict(nu=1e6, dq0=0.0, eta=1e6, f_init=0.0),                 # zero-fitness rows
    dict(nu=0.0, dq0=1e6, chi=1.0, p_mut=1.0, epsilon=1.0),
    dict(q_init=-1e-3, q_max=1e-3, phi_min=0.99),               # nothing active
]


@pytest.mark.parametrize("extra", EXTREMES)
@pytest.mark.parametrize("selection, accuracy", [("paper", "exp"), ("xcs", "power"),
                                                 ("egreedy", "signed")])
def test_extreme_valid_params_stay_finite(extra, selection, accuracy):
    config = fqjax.Config(blocks=1, trials_per_block=3, selection=selection, accuracy=accuracy)
    p = fqjax.default_params().replace(**extra)
    noisy = p.env.replace(motion_noise=2.0, heading_noise=3.0, sense_noise_d=3.0,
                          sense_noise_angle=3.0, memory_noise_growth=10.0)
    r = fqjax.train(0, config, p.replace(env=noisy), num_learners=4)
    for leaf in (r.state.q, r.state.dq, r.state.fitness, r.payoff):
        assert np.all(np.isfinite(leaf))
    assert np.all((r.payoff >= 0) & (r.payoff <= 1))
    assert np.all(np.abs(r.state.q) <= float(p.q_max) + 1e-6)


def test_q_init_must_lie_inside_the_q_guard():
    with pytest.raises(ValueError, match=r"params.q_init = -50.0 is outside \[-q_max, q_max\]"):
        fqjax.validate_params(fqjax.default_params().replace(q_init=-50.0, q_max=1.0))


@pytest.mark.slow
def test_long_run_has_no_nan():
    """>= 1e8 padded learner-steps (4096 learners x 300 trials x 100 steps) with
    hard-but-valid params, then a NaN/inf check of the whole final state."""
    p = fqjax.default_params().replace(alpha=1.0, beta=1.0, gamma=1.0, lambda_=1.0, nu=1e4,
                                       dq0=0.0, chi=1.0)
    p = p.replace(env=p.env.replace(sense_noise_angle=1.0, memory_noise_growth=5.0))
    for selection in ("paper", "egreedy"):
        r = fqjax.train(0, fqjax.Config(selection=selection), p, num_learners=4096)
        assert 4096 * r.payoff.shape[1] * 100 >= 1e8
        for leaf in (r.state.q, r.state.dq, r.state.fitness, r.payoff):
            assert np.all(np.isfinite(leaf)), selection


N_PROP = 16
VALID = {   # field: (low, high) inside its valid range, extremes included
    "alpha": (1e-7, 1.0), "beta": (1e-7, 1.0), "gamma": (0.0, 1.0), "lambda_": (0.0, 1.0),
    "chi": (1e-7, 1.0), "eta": (1e-6, 1e6), "nu": (0.0, 1e6), "dq0": (0.0, 1e6),
    "p_mut": (0.0, 1.0), "epsilon": (0.0, 1.0), "xcs_eps": (1e-6, 1e3), "f_init": (0.0, 1e6),
    "phi_min": (0.0, 0.99), "q_max": (1e-3, 1e6),
}


@settings(max_examples=12, deadline=None)
@given(data=st.data(), selection=st.sampled_from(["paper", "xcs", "egreedy"]))
def test_random_valid_params_stay_finite(data, selection):
    """16 learners, each with its own random valid params (all fields at once)."""
    f32 = lambda x: float(np.float32(x))  # noqa: E731
    draw = {k: np.asarray(data.draw(st.lists(st.floats(f32(lo), f32(hi), width=32),
                                             min_size=N_PROP,
                                             max_size=N_PROP), label=k), np.float32)
            for k, (lo, hi) in VALID.items()}
    frac = np.asarray(data.draw(st.lists(st.floats(-1, 1, width=32), min_size=N_PROP,
                                         max_size=N_PROP), label="q_init"), np.float32)
    draw["q_init"] = frac * draw["q_max"]
    p = fqjax.default_params().replace(**draw)
    p = p.replace(env=p.env.replace(sense_noise_angle=1.0, memory_noise_growth=5.0))
    config = fqjax.Config(blocks=1, trials_per_block=2, selection=selection)
    r = fqjax.train(0, config, p, num_learners=N_PROP)
    for leaf in (r.state.q, r.state.dq, r.state.fitness, r.payoff):
        assert np.all(np.isfinite(leaf))
    assert np.all(np.abs(r.state.q) <= draw["q_max"][:, None, None] * (1 + 1e-6))
