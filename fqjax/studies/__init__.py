"""Built on results: declarative sweeps (``sweeps``), their chunk files and tables
(``results``), seed studies (``seeds``), intervals and comparisons (``stats``), their
figures (``plots``), and hyperparameter searches on Optuna (``tune``; its configurations
handed out once across processes: ``claims``). Host-side; nothing here runs under jit.
"""
