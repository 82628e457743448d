"""Test oracles: a plain-NumPy learner (``reference``) that the JAX learner is checked
against step by step. Imports nothing of fqjax (the base layer)."""
