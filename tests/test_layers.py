"""The package's layers (docs/design.md): read every module's imports with ``ast``
(function-level ones too) and check that none goes up a layer, none closes a cycle,
and no ``_private`` name is imported from another module."""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "fqjax"

#: Bottom to top; a module may import modules of its own layer or below.
LAYERS = [
    ("base", ["fqjax.core", "fqjax.files", "fqjax.plotting", "fqjax.version", "fqjax.testing",
              "fqjax.xla_options"]),
    ("portable", ["fqjax.portable"]),
    # the spec, in three layers: the Config / Params data and the random streams; the
    # env protocol and what reads an env (registry, partitions, derived settings, params
    # checked against an env); the defaults derived from both
    ("config", ["fqjax.config", "fqjax.keys"]),
    ("env", ["fqjax.env"]),
    ("defaults", ["fqjax.defaults"]),
    ("learner", ["fqjax.learner"]),
    ("results", ["fqjax.results"]),
    ("population", ["fqjax.population"]),
    ("studies", ["fqjax.studies"]),
    ("app", ["fqjax.app", "fqjax.log"]),
    ("api", ["fqjax", "fqjax.deploy", "fqjax.__main__"]),   # the root: the public names
]


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {_module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def layer(module: str) -> int:
    """The layer index of a fqjax module (the longest matching prefix)."""
    best, rank = -1, None
    for i, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best:
                best, rank = len(prefix), i
    assert rank is not None, f"{module} is in no layer: add it to LAYERS"
    return rank


def imports(module: str):
    """[(imported fqjax module, names imported from it, line)] of ``module``, at any
    depth of its code. ``from fqjax.x import y`` counts as importing ``fqjax.x.y``
    when that is a module, else ``fqjax.x``; a package's ``__init__`` is not counted
    as imported by its own submodules' imports."""
    tree = ast.parse(MODULES[module].read_text())
    package = module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name == "fqjax" or a.name.startswith("fqjax."):
                    out.append((a.name, [], node.lineno))
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[:len(package.split(".")) - node.level + 1]
                                + ([base] if base else []))
            if not (base == "fqjax" or base.startswith("fqjax.")):
                continue
            plain = []
            for a in node.names:
                sub = f"{base}.{a.name}"
                if sub in MODULES:
                    out.append((sub, [], node.lineno))
                else:
                    plain.append(a.name)
            if plain:
                out.append((base, plain, node.lineno))
    return out


def test_every_module_is_in_a_layer():
    for m in MODULES:
        layer(m)


def test_no_import_goes_up_a_layer():
    """Catches e.g. ``fqjax.core.fuzzy`` importing ``fqjax.config`` (the equations above
    the spec), ``fqjax.config`` importing ``fqjax.env`` in a function, or a study
    importing the report."""
    bad = []
    for m in MODULES:
        for target, _, line in imports(m):
            if target in MODULES and layer(target) > layer(m):
                bad.append(f"{MODULES[m].relative_to(ROOT.parent)}:{line}: {m} "
                           f"({LAYERS[layer(m)][0]}) imports {target} ({LAYERS[layer(target)][0]})")
    assert not bad, "\n".join(bad)


def test_config_sits_below_env():
    """Config and Params are data that the env layer builds on (``MAX_RULES``, an env
    checked against a Config), and the defaults build on both; so nothing in the config
    layer imports ``fqjax.env``, not even inside a function.

    Catches: ``config.validate_params`` resolving its env with a function-level
    ``from fqjax.env.registry import resolve`` (``fqjax.env.validate`` does that)."""
    assert layer("fqjax.config") < layer("fqjax.env.registry") < layer("fqjax.defaults")
    assert layer("fqjax.config") == layer("fqjax.keys")
    bad = [f"{MODULES[m].relative_to(ROOT.parent)}:{line}: {m} imports {target}"
           for m in MODULES if layer(m) == layer("fqjax.config")
           for target, _, line in imports(m)
           if target == "fqjax.env" or target.startswith("fqjax.env.")
           or target == "fqjax.defaults"]
    assert not bad, "\n".join(bad)


def test_no_import_cycle():
    """Catches a cycle hidden in function-level imports (e.g. the trainer importing the
    greedy test, which imported the trainer's Result)."""
    graph = {m: {t for t, _, _ in imports(m) if t in MODULES and t != m} for m in MODULES}
    state, stack, cycles = {}, [], []

    def visit(m):
        state[m] = "open"
        stack.append(m)
        for t in sorted(graph[m]):
            if state.get(t) == "open":
                cycles.append(stack[stack.index(t):] + [t])
            elif t not in state:
                visit(t)
        stack.pop()
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m)
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_no_private_name_is_imported_from_another_module():
    """Catches ``from fqjax.learner import _act`` and the like: a name another module
    needs is public (and documented) where it is defined."""
    bad = [f"{MODULES[m].relative_to(ROOT.parent)}:{line}: {m} imports {n} from {target}"
           for m in MODULES for target, names, line in imports(m)
           for n in names if n.startswith("_") and not n.startswith("__")]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("package", sorted(m for m in MODULES
                                           if MODULES[m].name == "__init__.py"))
def test_each_package_says_what_it_holds(package):
    doc = ast.get_docstring(ast.parse(MODULES[package].read_text()))
    assert doc and len(doc) > 80, f"{package}/__init__.py needs a docstring: what the layer " \
                                  "holds and what it may import"


#: Functions allowed past the limit, with the measured reason (none today).
LONG_FUNCTIONS: dict = {}


def test_functions_do_one_job():
    """No function in fqjax/ is over 60 lines, its docstring not counted (a function
    doing several jobs is split by phase).

    Catches: a 171-line ``_train`` mixing set-up, training, statistics, files and
    figures."""
    long = []
    for m, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(
                    getattr(body[0], "value", None), ast.Constant) and isinstance(
                    body[0].value.value, str):
                body = body[1:]
            n = body[-1].end_lineno - body[0].lineno + 1 if body else 0
            if n > 60 and f"{m}.{node.name}" not in LONG_FUNCTIONS:
                long.append(f"{path.relative_to(ROOT.parent)}:{node.lineno} {node.name}: "
                            f"{n} lines")
    assert not long, "\n".join(long)


# -- the study scripts (sweeps/): the public API only --------------------------------------

SWEEP_SCRIPTS = sorted((ROOT.parent / "sweeps").glob("*.py"))


def _public_names() -> set:
    """fqjax's public names: the keys of ``_EXPORTS`` in fqjax/__init__.py (read, not
    imported), and ``__version__``."""
    tree = ast.parse((ROOT / "__init__.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "_EXPORTS"
                                                for t in node.targets):
            return {k.value for k in node.value.keys} | {"__version__"}
    raise AssertionError("fqjax/__init__.py defines no _EXPORTS")


def _script_imports(path):
    """[(node, module, [names])] of every import in a script, at any depth."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(node, a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level:
            out.append((node, node.module or "", [a.name for a in node.names]))
    return out


def function_lines(node) -> int:
    """A function's length in lines, its docstring not counted (the rule of
    :func:`test_functions_do_one_job`)."""
    body = node.body
    if body and isinstance(body[0], ast.Expr) and isinstance(
            getattr(body[0], "value", None), ast.Constant) and isinstance(body[0].value.value, str):
        body = body[1:]
    return body[-1].end_lineno - body[0].lineno + 1 if body else 0


def test_sweep_scripts_import_only_fqjax_public_names():
    """A script imports ``fqjax`` or ``from fqjax import X`` with X public (in
    ``_EXPORTS``), and from the envs package ``fqjax_envs`` no ``_private`` name;
    nothing of fqjax's submodules (``fqjax.app``, ``fqjax.core`` ...).

    Catches: ``from fqjax.app.bench import broadcast_params``, ``from fqjax.env
    import derived``, ``from fqjax import files`` (a submodule, not a public name)."""
    public, bad = _public_names(), []
    for path in SWEEP_SCRIPTS:
        for node, module, names in _script_imports(path):
            where = f"sweeps/{path.name}:{node.lineno}"
            if module.startswith("fqjax."):
                bad.append(f"{where}: imports {module} (a submodule of fqjax)")
            elif module == "fqjax":
                bad += [f"{where}: from fqjax import {n} (not in fqjax._EXPORTS)"
                        for n in names if n not in public]
            elif module.split(".")[0] == "fqjax_envs":
                bad += [f"{where}: imports {n} from {module} (private)"
                        for n in names + module.split(".") if n.startswith("_")]
    assert not bad, "\n".join(bad)


def _bound_to(tree, roots) -> set:
    """The names a script binds to modules or objects of ``roots`` (``import fqjax``,
    ``from fqjax import train``, ``import fqjax_envs as envs``)."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {(a.asname or a.name).split(".")[0] for a in node.names
                      if a.name.split(".")[0] in roots}
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] in roots:
            names |= {a.asname or a.name for a in node.names}
    return names


def _attribute_root(node):
    while isinstance(node, (ast.Attribute, ast.Subscript)):
        node = node.value
    return node.id if isinstance(node, ast.Name) else None


def _patches(path) -> list:
    """Where a script assigns to, or ``setattr``s, an attribute of anything it imported
    from fqjax or fqjax_envs, or changes ``sys.path``."""
    tree = ast.parse(path.read_text())
    bound, bad = _bound_to(tree, {"fqjax", "fqjax_envs"}), []
    for node in ast.walk(tree):
        targets = getattr(node, "targets", None) or [getattr(node, "target", None)]
        if not isinstance(node, (ast.Assign, ast.AugAssign, ast.AnnAssign, ast.Delete)):
            targets = []
        for t in (e for t in targets for e in (t.elts if isinstance(t, ast.Tuple) else [t])):
            if isinstance(t, (ast.Attribute, ast.Subscript)) and _attribute_root(t) in bound:
                bad.append(f"sweeps/{path.name}:{node.lineno}: assigns {ast.unparse(t)}")
            if isinstance(t, ast.Attribute) and ast.unparse(t) == "sys.path":
                bad.append(f"sweeps/{path.name}:{node.lineno}: sets sys.path")
        if isinstance(node, ast.Call):
            f = ast.unparse(node.func)
            if f in ("setattr", "delattr") and node.args and _attribute_root(node.args[0]) in bound:
                bad.append(f"sweeps/{path.name}:{node.lineno}: {ast.unparse(node)}")
            if f.startswith("sys.path."):
                bad.append(f"sweeps/{path.name}:{node.lineno}: {f}(...)")
    return bad


def test_sweep_scripts_patch_nothing_of_fqjax_and_leave_the_path_alone():
    """No script assigns to (or ``setattr``s) an attribute of anything it imported from
    fqjax or fqjax_envs (a study that needs another rule passes it as an argument, or
    the rule becomes a parameter of the library), and none changes ``sys.path`` (a
    script imports a neighbour as ``python sweeps/NAME.py`` does: its folder is first
    on the path; tests/ is never on it).

    Catches: ``defaults.derived_quantiles = ...``, ``schedules.at_trial = decayed``,
    ``setattr(derived, name, value)``, ``sys.path.insert(0, ".../tests")``."""
    bad = [line for path in SWEEP_SCRIPTS for line in _patches(path)]
    assert not bad, "\n".join(bad)


def test_sweep_scripts_take_no_private_name_from_each_other():
    """What a script shares with another is a public name of it (e.g.
    ``chase_ball_settings.settings``), never a ``_helper``.

    Catches: ``from unbounded_ranges import _env``."""
    stems = {p.stem for p in SWEEP_SCRIPTS}
    bad = []
    for path in SWEEP_SCRIPTS:
        tree = ast.parse(path.read_text())
        imported = {(a.asname or a.name) for node in ast.walk(tree) if isinstance(node, ast.Import)
                    for a in node.names if a.name in stems}
        for node, module, names in _script_imports(path):
            if module in stems:
                bad += [f"sweeps/{path.name}:{node.lineno}: imports {n} from {module}"
                        for n in names if n.startswith("_")]
        bad += [f"sweeps/{path.name}:{node.lineno}: uses {ast.unparse(node)}"
                for node in ast.walk(tree) if isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name) and node.value.id in imported
                and node.attr.startswith("_")]
    assert not bad, "\n".join(bad)


def test_sweep_functions_do_one_job():
    """No function of a script is over 60 lines, its docstring not counted (as in
    fqjax/: a study's main split by phase, set-up, runs, files, figure).

    Catches: a 91-line ``make_run`` building the tile coder, the learner, the test
    and the run in one."""
    long = [f"sweeps/{path.name}:{node.lineno} {node.name}: {function_lines(node)} lines"
            for path in SWEEP_SCRIPTS for node in ast.walk(ast.parse(path.read_text()))
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
            and function_lines(node) > 60]
    assert not long, "\n".join(long)
