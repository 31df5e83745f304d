"""The package version, kept in the bottom layer so that any layer may print it."""

__all__ = ["__version__"]

__version__ = "0.1.0"
