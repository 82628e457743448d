"""The results layer: what a run gives back and keeps.

Modules: :mod:`~fqjax.results.result` (``Result``, ``load_result``),
:mod:`~fqjax.results.files` (the ``.npz`` file format), :mod:`~fqjax.results.fcs`
(a learner's best FCS as a portable file), :mod:`~fqjax.results.representative`
(the learner a run is shown by), :mod:`~fqjax.results.rollout` (``fqjax.rollout``).
It imports the learner and spec layers and :mod:`fqjax.portable`; never the
population trainer, studies or apps.
"""
