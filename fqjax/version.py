"""The package version (one home: ``fqjax.__version__``, result and FCS files)."""
__version__ = "0.2.0"
