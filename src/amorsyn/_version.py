"""The package version, defined once (pyproject.toml reads it; the package and its records import it)."""

__version__ = "0.1.0"
