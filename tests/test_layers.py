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
    ("spec", ["fqjax.config", "fqjax.keys", "fqjax.defaults", "fqjax.env"]),
    ("learner", ["fqjax.learner"]),
    ("results", ["fqjax.results"]),
    ("population", ["fqjax.population"]),
    ("studies", ["fqjax.studies"]),
    ("app", ["fqjax.app"]),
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
    the spec), or a study importing the report."""
    bad = []
    for m in MODULES:
        for target, _, line in imports(m):
            if target in MODULES and layer(target) > layer(m):
                bad.append(f"{MODULES[m].relative_to(ROOT.parent)}:{line}: {m} "
                           f"({LAYERS[layer(m)][0]}) imports {target} ({LAYERS[layer(target)][0]})")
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
