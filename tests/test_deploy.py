"""Portable FCS files, NumPy-only inference and rule tables."""
import json
import math
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fqjax
from fqjax.core import fcs
from fqjax.portable import deploy, rules
from fqjax.results.fcs import fcs_dict
from fqjax.core.fuzzy import firing_strengths
from _optional import require

CONFIGS = [{}, {"membership": "trapezoid", "tnorm": "min"}, {"membership": "gaussian"},
           {"inference": "max"},
           {"centers": ((10.0, 40.0, 80.0, 160.0), (-0.6, -0.2, 0.0, 0.2, 0.6), (-0.5, 0.5))}]


def random_obs(n, seed=0):
    rng = np.random.default_rng(seed)
    return np.stack([rng.uniform(0, 360, n), rng.uniform(-math.pi, math.pi, n),
                     rng.uniform(-math.pi, math.pi, n)], axis=1).astype(np.float32)


@pytest.fixture(scope="module")
def trained():
    return fqjax.train(0, fqjax.Config(blocks=1, trials_per_block=2), num_learners=2)


@pytest.mark.parametrize("kw", CONFIGS)
def test_numpy_inference_matches_jax(tmp_path, kw):
    """Round trip through the file, then the same command as the JAX FCS for every
    one of 10,000 random observations (and the same firing strengths)."""
    config = fqjax.Config(blocks=1, trials_per_block=2, **kw)
    r = fqjax.train(0, config, num_learners=1)
    path = tmp_path / "fcs.json"
    fqjax.save_fcs(path, r, 0)
    ctrl = deploy.Controller(deploy.load(path))
    obs = random_obs(10000)
    w = jnp.asarray(r.best_fcs[0])
    onehot = fcs.one_hot(w, 6)

    def jax_command(o):
        phi = firing_strengths(o, config)
        return fcs.max_rule(phi, w) if config.inference == "max" else fcs.vote(phi, onehot)

    want = np.asarray(jax.jit(jax.vmap(jax_command))(jnp.asarray(obs)))
    got = ctrl.command(obs)
    np.testing.assert_array_equal(got, want)
    phi_jax = np.asarray(jax.vmap(lambda o: firing_strengths(o, config))(jnp.asarray(obs)))
    np.testing.assert_allclose(ctrl.firing_strengths(obs).T, phi_jax, atol=2e-7)
    assert ctrl.command(obs[0]) == int(want[0])


def test_file_round_trip_keeps_everything(tmp_path, trained):
    path = tmp_path / "fcs.json"
    fqjax.save_fcs(path, trained, 1)
    f = deploy.load(path)
    np.testing.assert_array_equal(f.winners, trained.best_fcs[1])
    np.testing.assert_array_equal(f.q, trained.state.q[1])
    np.testing.assert_array_equal(f.fitness, trained.state.fitness[1])
    np.testing.assert_array_equal(f.fired, trained.state.fired[1])
    assert f.config["selection"] == "paper" and f.meta["learner_id"] == 1


def _bad(tmp_path, trained, mutate):
    d = fcs_dict(trained, 0)
    d = json.loads(json.dumps(d))
    mutate(d)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(d))
    return path


@pytest.mark.parametrize("mutate, match", [
    (lambda d: d.update(version=99), "version 99 is not supported"),
    (lambda d: d.update(format="other"), "format must be"),
    (lambda d: d["rules"].pop("q"), r"rules.q is missing"),
    (lambda d: d["rules"].update(winners=[0] * 26), r"rules.winners has shape \(26,\)"),
    (lambda d: d["rules"].update(winners=[7] * 27), "command indices"),
    (lambda d: d["rules"].update(winners=[2.5] * 27), r"rules.winners must be whole numbers"),
    (lambda d: d["rules"].update(winners=[1e20] * 27), r"outside the range of int32"),
    (lambda d: d["rules"]["q"][0].__setitem__(0, 1e300), r"rules.q has values outside the range "
     r"of float32: \[1e\+300\]"),
    (lambda d: d["partitions"].update(membership="bell"), "membership 'bell' is unknown"),
    (lambda d: d["partitions"]["centers"][0].reverse(), "strictly ascending"),
    (lambda d: d["partitions"]["centers"][0].__setitem__(-1, 1e300),
     r"centers\[0\] has values outside the range of float32: \[1e\+300\]"),
    (lambda d: d["partitions"]["centers"][0].__setitem__(1, d["partitions"]["centers"][0][0]
                                                         + 1e-12),
     "strictly ascending in float32"),
])
def test_bad_files_are_rejected(tmp_path, trained, mutate, match):
    with pytest.raises(deploy.FCSFileError, match=match):
        deploy.load(_bad(tmp_path, trained, mutate))


def test_truncated_and_missing_files(tmp_path, trained):
    path = tmp_path / "fcs.json"
    fqjax.save_fcs(path, trained, 0)
    text = path.read_text()
    path.write_text(text[: len(text) // 2])
    with pytest.raises(deploy.FCSFileError, match="not valid JSON"):
        deploy.load(path)
    with pytest.raises(deploy.FCSFileError, match="No such file"):
        deploy.load(tmp_path / "absent.json")


def test_deploy_imports_without_jax(tmp_path, trained):
    path = tmp_path / "fcs.json"
    fqjax.save_fcs(path, trained, 0)
    code = textwrap.dedent(f"""
        import sys
        class Block:
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in ("jax", "jaxlib", "flax", "brax", "envs", "scipy"):
                    raise ImportError("blocked: " + name)
        sys.meta_path.insert(0, Block())
        import fqjax.portable.deploy as d
        c = d.Controller(d.load({str(path)!r}))
        print(c.command([40.0, 0.1, -0.2]))
        assert "jax" not in sys.modules
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().isdigit()


def test_rule_table_formats_and_sorting(trained):
    rows = trained.rule_table(0)
    assert len(rows) == 27 and rows[0]["if"].startswith("distance is NEAR AND ball_angle is RIGHT")
    assert all(r["then"] in deploy.COMMANDS and r["runner_up"] != r["then"] for r in rows)
    by_fired = trained.rule_table(0, sort="fired")
    assert [r["fired"] for r in by_fired] == sorted((r["fired"] for r in rows), reverse=True)
    text = rules.format_table(rows)
    assert text.count("\n") == 27 and " THEN " in text
    md = rules.format_table(rows, "md")
    assert md.splitlines()[0].startswith("| rule | if | then")
    csv = rules.format_table(rows, "csv")
    assert csv.splitlines()[0] == "rule,if,then,q,dq,fitness,fired,runner_up"
    with pytest.raises(ValueError, match="sort must be"):
        trained.rule_table(0, sort="bogus")


def test_population_summary(trained):
    counts = fqjax.population_summary(trained.best_fcs)
    assert counts.shape == (27, 6) and np.all(counts.sum(axis=1) == 2)


@pytest.mark.parametrize("kw", [{}, {"membership": "trapezoid", "tnorm": "min"}])
def test_fll_export_runs_in_pyfuzzylite_with_the_same_commands(tmp_path, kw):
    """pyfuzzylite, on the exported FLL, gives our command (argmax of its six
    outputs) for every one of 10,000 random observations."""
    fl = require("fuzzylite")
    config = fqjax.Config(blocks=1, trials_per_block=2, **kw)
    r = fqjax.train(3, config, num_learners=1)
    path = tmp_path / "fcs.json"
    fqjax.save_fcs(path, r, 0)
    fcs_file = deploy.load(path)
    engine = fl.FllImporter().from_string(rules.to_fll(fcs_file))
    obs = random_obs(10000, seed=1)
    for i, name in enumerate(deploy.INPUTS):
        engine.input_variable(name).value = obs[:, i].astype(np.float64)
    engine.process()
    outs = np.stack([np.asarray(engine.output_variable(c).value, np.float64)
                     for c in deploy.COMMANDS])
    np.testing.assert_array_equal(np.argmax(outs, axis=0), deploy.Controller(fcs_file).command(obs))


def test_fll_export_rejects_what_fll_cannot_express(trained):
    f = deploy.from_dict(fcs_dict(trained, 0))
    f.membership = "gaussian"
    with pytest.raises(ValueError, match="triangle and trapezoid"):
        rules.to_fll(f)
