"""Which estimator reads a model file: a registry each method registers its reader with.

Every model file names its method in the ``model`` metadata field
(:mod:`shmp.io.modelfile`). A method's package registers a reader for that
name when it is imported (:mod:`shmp.model` registers ``"SHMP"``,
:mod:`shmp.srf` ``"SRF"``, :mod:`shmp.cnn` ``"CNN"``), and
:func:`load_estimator` hands each file to its reader. :mod:`shmp.outputs`
imports every method's package, so through it (``shmp predict``,
``shmp evaluate``, the experiments) every method's files load.
"""

from __future__ import annotations

from collections.abc import Callable

from shmp.core.errors import ModelFileError
from shmp.io.modelfile import load_model

__all__ = ["register_method", "registered_methods", "load_estimator"]

#: ``model`` field -> reader(arrays, meta, path) -> fitted estimator.
_READERS: dict[str, Callable] = {}


def register_method(name: str, reader: Callable) -> None:
    """Make :func:`load_estimator` read files whose ``model`` field is ``name`` with ``reader``.

    ``reader(arrays, meta, path)`` returns the fitted estimator, or raises
    :class:`~shmp.core.errors.ModelFileError` naming ``path``.
    """
    _READERS[name] = reader


def registered_methods() -> tuple[str, ...]:
    """The ``model`` names that :func:`load_estimator` reads now, in registration order."""
    return tuple(_READERS)


def load_estimator(path):
    """The fitted estimator of a model file, whichever the method.

    Parameters
    ----------
    path : path-like
        A model file from ``shmp train`` or an estimator's ``save``.

    Returns
    -------
    estimator
        :class:`~shmp.model.SHMP`, :class:`~shmp.srf.SRFDetector` or
        :class:`~shmp.cnn.CNNDetector`, by the file's ``model`` field.

    Raises
    ------
    ModelFileError
        As :func:`shmp.io.modelfile.load_model`; for a method no imported
        package registered; or as the method's reader, for inconsistent content.
    """
    arrays, meta = load_model(path)
    name = meta.get("model")
    reader = _READERS.get(name) if isinstance(name, str) else None
    if reader is None:
        known = ", ".join(registered_methods()) or "none"
        raise ModelFileError(path, f"holds a {name!r} model, which no imported method reads (registered: {known})")
    return reader(arrays, meta, path)
