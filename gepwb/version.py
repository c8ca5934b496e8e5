"""Floor 1: the package version, importable without the package's lazy attributes."""

__version__ = "0.1.0"
