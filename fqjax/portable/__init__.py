"""Learned FCSs outside JAX: portable files and NumPy inference (``deploy``), rule
tables, population summaries and the fuzzylite export (``rules``). NumPy only.
"""
