"""Optional test dependencies: skipped where missing, except where CI requires them.

``require("gymnax")`` is ``pytest.importorskip("gymnax")`` unless the environment
sets ``FQJAX_REQUIRE_GYMNAX=1`` (``.ci/run`` does): then a missing module raises,
so a CI machine without it fails instead of silently skipping its tests (as
``FQJAX_REQUIRE_BROWSER`` does for the report's browser test).
"""
import importlib
import os

import pytest


def require(module: str):
    """The imported ``module``; a skip if it is missing, an error if
    ``FQJAX_REQUIRE_<MODULE>=1`` (top-level name, upper case) is set."""
    var = "FQJAX_REQUIRE_" + module.split(".")[0].upper()
    if os.environ.get(var) == "1":    # CI: must run
        try:
            return importlib.import_module(module)
        except ImportError as e:
            raise RuntimeError(f"{var}=1 but {module} cannot be imported: {e}") from e
    return pytest.importorskip(module)
