"""Random damage to every file fqjax reads: sweep files, FCS files, chunk files.

Each must give its named error type (never another exception, a crash or a hang).
"""
import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fqjax.portable import deploy
from fqjax.studies import tables as results
from fqjax.studies import sweeps as sw

GOOD_SWEEP = """[sweep]
seeds = 4
seed = 1
chunk = 2
[config]
selection = "paper"
blocks = 2
[params]
nu = 1.0
[params.env]
fov = 0.5
[[grid]]
p_mut = [0.1, 0.2]
"env.camera" = [true, false]
[[random]]
n = 2
gamma = {low = 0.5, high = 0.9}
"""
KEYS = ["seeds", "seed", "chunk", "name", "selection", "blocks", "centers", "membership",
        "nu", "alpha", "p_mut", "env.camera", "env.fov", "env.dt", "bogus", "n", "low",
        "high", "log"]
VALUES = st.one_of(st.integers(-5, 5), st.floats(allow_nan=True, allow_infinity=True),
                   st.booleans(), st.text(max_size=4),
                   st.lists(st.one_of(st.floats(-2, 2), st.text(max_size=2)), max_size=3),
                   st.fixed_dictionaries({"low": st.floats(-2, 2), "high": st.floats(-2, 2)}))


def _toml_value(v):
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return {"nan": "nan", "inf": "inf", "-inf": "-inf"}.get(repr(v), repr(v))
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(v)


@settings(max_examples=300, deadline=None)
@given(table=st.sampled_from(["[sweep]", "[config]", "[params]", "[params.env]", "[[grid]]",
                              "[[random]]"]),
       key=st.sampled_from(KEYS), value=VALUES)
def test_random_bad_sweep_entries_give_sweep_errors(table, key, value):
    text = f"{table}\n\"{key}\" = {_toml_value(value)}\n"
    try:
        spec = sw.parse(text)
    except sw.SweepError:
        return
    # What parses must be a sweep that could run, and must do what the entry says.
    assert spec.configs and spec.seeds >= 1 and spec.chunk >= 1
    _check_valid(spec)
    _, _, config, params = spec.configs[0]
    if table == "[sweep]":
        assert getattr(spec, key) == value
    elif table == "[config]":
        got = getattr(config, key)
        assert got == (tuple(tuple(r) for r in value) if key == "centers" else value)
    elif table == "[params]" and key.startswith("env."):
        assert np.asarray(getattr(params.env, key[4:])).item() == value
    elif table == "[params]":
        assert np.float32(getattr(params, key)) == np.float32(value)
    elif table == "[params.env]":
        assert np.asarray(getattr(params.env, key)).item() == value
    elif table == "[[grid]]":
        axis = [point[key] for _, point, _, _ in spec.configs]
        assert set(map(repr, axis)) == set(map(repr, value))
    elif table == "[[random]]":
        assert key == "n" and len(spec.configs) == value


def _check_valid(spec):
    """Every configuration of a parsed sweep passes the trainer's own checks."""
    import fqjax
    for _, _, config, params in spec.configs:
        assert isinstance(config, fqjax.Config)
        fqjax.validate_params(params, env=spec.env)


@settings(max_examples=200, deadline=None)
@given(cut=st.integers(0, len(GOOD_SWEEP)), junk=st.text(max_size=6))
def test_randomly_damaged_sweep_files_give_sweep_errors(cut, junk):
    text = GOOD_SWEEP[:cut] + junk + GOOD_SWEEP[cut + len(junk):]
    try:
        spec = sw.parse(text)
    except sw.SweepError:
        return
    _check_valid(spec)      # what parses is a sweep that could run
    if text == GOOD_SWEEP:  # no damage: the same sweep
        assert len(spec.configs) == 6


@pytest.fixture(scope="module")
def fcs_text(tmp_path_factory):
    rng = np.random.default_rng(0)
    path = tmp_path_factory.mktemp("fcs") / "fcs.json"
    deg = np.pi / 9
    d = deploy.to_dict([[20.0, 60.0, 120.0], [-deg, 0.0, deg], [-deg, 0.0, deg]], "triangle",
                       "product", 0.2, {"inference": "vote"}, rng.integers(0, 6, 27),
                       rng.normal(size=(27, 6)), rng.random((27, 6)), rng.random((27, 6)),
                       rng.integers(0, 99, 27))
    deploy.save(path, d)
    return path.read_text()


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_randomly_damaged_fcs_files_give_fcs_errors(tmp_path, fcs_text, data):
    pos = data.draw(st.integers(0, len(fcs_text) - 1))
    kind = data.draw(st.sampled_from(["truncate", "replace", "delete"]))
    if kind == "truncate":
        text = fcs_text[:pos]
    elif kind == "replace":
        text = fcs_text[:pos] + data.draw(st.sampled_from(list('0123456789-.e"{}[],: x'))) \
            + fcs_text[pos + 1:]
    else:
        text = fcs_text[:pos] + fcs_text[pos + 1:]
    path = tmp_path / "damaged.json"
    path.write_text(text)
    try:
        fcs = deploy.load(path)
    except deploy.FCSFileError:
        return
    # A change that still loads must still be a valid controller.
    if fcs.inference != "blend":
        cmd = deploy.Controller(fcs).command(np.array([50.0, 0.1, -0.2], np.float32))
        assert 0 <= int(cmd) < 6


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_randomly_damaged_chunks_are_detected(tmp_path, data):
    cols, points = ["nu"], {0: {"nu": 1.0}}
    learners = [(0, 0), (0, 1)]
    path = tmp_path / "chunk.csv"
    results.write_chunk(path, cols, points, learners, np.full((2, 3), 0.25, np.float32),
                        np.zeros((2, 3), np.float32), np.array([0, 1]))
    text = path.read_text()
    pos = data.draw(st.integers(0, len(text) - 1))
    new = data.draw(st.sampled_from(list("0123456789,.\n x")))
    damaged = text[:pos] + new + text[pos + 1:]
    path.write_text(damaged)
    if damaged == text:
        assert len(results.read_chunk(path, cols, 6)) == 7
        return
    with pytest.raises(results.ResultsError, match="corrupt or truncated"):
        results.read_chunk(path, cols, 6)
