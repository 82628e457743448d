"""The population layer: thousands of independent learners on the devices.

Modules: :mod:`~fqjax.population.train` (``fqjax.train``: chunks, the host loop,
continuation), :mod:`~fqjax.population.evaluate` (``fqjax.evaluate``),
:mod:`~fqjax.population.programs` (the compiled init / block / test programs),
:mod:`~fqjax.population.chunks` (a chunk of learners placed on the devices),
:mod:`~fqjax.population.lanes` and :mod:`~fqjax.population.queue` (``stepping="lanes"``:
per-learner trials on lanes refilled from a queue, device and host side),
:mod:`~fqjax.population.layout` (learner-last arrays, padding, chunks, sharding),
:mod:`~fqjax.population.params` (params broadcast per learner, ids, counts),
:mod:`~fqjax.population.devices` (one JAX CPU device per core). It imports the
results, learner and spec layers; never studies or apps.
"""
