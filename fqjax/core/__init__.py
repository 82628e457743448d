"""The paper's equations, as pure functions for one learner (trailing batch axes
allowed): fuzzy partitions and firing strengths (``fuzzy``, Eq. 2), the FCS's
action and Q value (``fcs``, Eq. 3), fuzzy SARSA(lambda) (``sarsa``, Eqs. 5-7, 12),
accuracy and fitness (``fitness``, Eqs. 9-10), the niching GA (``ga``, Section III),
and the random numbers they draw (``rng``). The bottom layer: they import JAX and
each other only (a ``config`` argument is any object with the fields used, e.g. a
:class:`fqjax.Config`), never an environment, the trainer, I/O or plotting.
"""
