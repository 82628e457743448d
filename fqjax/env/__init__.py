"""The environment layer: the protocol an env implements, calling it on batches, and
environments by name.

Modules: :mod:`~fqjax.env.protocol` (``Environment``, ``check_env``,
``check_fits``), :mod:`~fqjax.env.actions` (continuous action spaces and the
commands' points in them), :mod:`~fqjax.env.calls` (an env's functions on learner-last
batches), :mod:`~fqjax.env.registry` (``make_env``, ``register_env``, ``resolve``,
``spec``), :mod:`~fqjax.env.partitions` (fuzzy partitions from an env's ranges),
:mod:`~fqjax.env.derived` (the ``optimistic`` mode's settings from an env's facts),
:mod:`~fqjax.env.validate` (``validate_params``: a Params checked against an env).
This layer (the middle of the spec: above :mod:`fqjax.config` and :mod:`fqjax.keys`,
below :mod:`fqjax.defaults`) imports only the layers below it (the config layer,
:mod:`fqjax.portable`, :mod:`fqjax.core` and the base modules) and the env package
``fqjax_envs`` on demand; never the defaults, the learner, the trainer or the apps.

``fqjax.env.Environment``, ``fqjax.env.make_env`` etc. are re-exported lazily
(nothing is imported with the package itself, so its modules can import each
other without cycles).
"""
from __future__ import annotations

import importlib

_EXPORTS = {"Environment": "protocol", "REQUIRED": "protocol", "check_env": "protocol",
            "check_fits": "protocol", "make_env": "registry", "register_env": "registry",
            "resolve": "registry", "spec": "registry", "BUILTIN": "registry"}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'fqjax.env' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"fqjax.env.{module}"), name)
    globals()[name] = value
    return value


def __dir__():
    return __all__
