"""The version of shmp, written into every model file."""

__version__ = "0.1.0"
