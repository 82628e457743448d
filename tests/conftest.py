import dataclasses
import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(__file__))  # tests/reference.py


def params_dict(params):
    """A Params (unbatched) as nested Python floats, for the NumPy reference."""
    out = {f.name: float(getattr(params, f.name)) for f in dataclasses.fields(params)
           if f.name != "env"}
    out["env"] = {f.name: (bool(getattr(params.env, f.name)) if f.name == "camera"
                           else float(getattr(params.env, f.name)))
                  for f in dataclasses.fields(params.env)}
    return out


@pytest.fixture(scope="session")
def small_config():
    import fqjax
    return fqjax.Config(blocks=2, trials_per_block=4)
