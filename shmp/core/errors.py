"""The one exception family of shmp.

Every error that bad input can cause is a :class:`ShmpError`; its message
names the file (when there is one) and what is wrong with it.

Every class round-trips through :mod:`pickle` with its type, message and
attributes (:meth:`DataError.__reduce__`), so an error raised in a worker
process or on a Dask worker reaches the caller as the same named error.
"""

from __future__ import annotations

import os

__all__ = [
    "MissingDependencyError",
    "ShmpError",
    "DataError",
    "FrameError",
    "ModelFileError",
    "ConfigError",
]


class ShmpError(Exception):
    """Base class of every error shmp raises on purpose."""


class ConfigError(ShmpError, ValueError):
    """A parameter or option has an invalid value."""


class DataError(ShmpError):
    """A file or folder of input data is missing, unreadable or inconsistent.

    Parameters
    ----------
    path : str or os.PathLike or None
        The offending file or folder.
    problem : str
        What is wrong, in words a user can act on.
    """

    def __init__(self, path, problem: str):
        self.path = None if path is None else os.fspath(path)
        self.problem = problem
        msg = problem if self.path is None else f"{self.path}: {problem}"
        super().__init__(msg)

    def __reduce__(self):
        # rebuilt from (path, problem), not from the message alone (``args``):
        # the default would call ``type(self)(message)`` and fail in the unpickling process
        return (type(self), (self.path, self.problem), self.__dict__.copy())


class FrameError(DataError):
    """One RGB-D frame cannot be read or its parts disagree."""


class ModelFileError(DataError):
    """A model file is missing, altered, or of another format version."""


class MissingDependencyError(ShmpError, ImportError):
    """An optional dependency of the requested method is not installed (e.g. PyTorch, for ``shmp[cnn]``)."""
