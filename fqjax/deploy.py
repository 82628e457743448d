"""``fqjax.deploy`` is :mod:`fqjax.portable.deploy` (NumPy only: no JAX needed)."""
import sys

from fqjax.portable import deploy as _deploy

sys.modules[__name__] = _deploy
