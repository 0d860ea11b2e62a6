"""The package version, one place for `morphorod --version` and `morphorod_core.__version__`."""

__version__ = "0.1.0"
