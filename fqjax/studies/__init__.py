"""Built on results: declarative sweeps (``sweeps``), their chunk files and tables
(``results``), seed studies (``seeds``), intervals and comparisons (``stats``) and
their figures (``plots``). Host-side; nothing here runs under jit.
"""
