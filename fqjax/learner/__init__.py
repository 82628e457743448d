"""The learner layer: one learner of accuracy-based fuzzy Q-learning, written for one
learner (trailing batch axes allowed), pure JAX.

Modules: :mod:`~fqjax.learner.state` (``LearnerState``, ``init``),
:mod:`~fqjax.learner.randoms` (a trial's random numbers from its key),
:mod:`~fqjax.learner.trial` (a trial: ``begin``, ``step``, ``end``; ``run_trial``),
:mod:`~fqjax.learner.schedules` (exploration over the protocol),
:mod:`~fqjax.learner.rollout` (the greedy test of an FCS),
:mod:`~fqjax.learner.protocol` (trial t of the protocol, the greedy test of a
learner, the best trial, ``make_train``). It imports the spec layers
(:mod:`fqjax.config` and :mod:`fqjax.keys`, :mod:`fqjax.env`, :mod:`fqjax.defaults`)
and :mod:`fqjax.core`; never results, the population trainer or the apps.
"""
