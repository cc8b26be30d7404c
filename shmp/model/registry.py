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

import importlib.util
from collections.abc import Callable
from pathlib import Path

from shmp.core.errors import ModelFileError
from shmp.io.modelfile import load_model
from shmp.resources import CNN_MODEL, SHMP_MODEL

__all__ = ["register_method", "registered_methods", "load_estimator", "default_model_path"]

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


def default_model_path() -> Path:
    """The shipped model that ``shmp predict`` and :func:`shmp.outputs.predict_batch` use without a model.

    The affordance CNN (``shmp.resources.CNN_MODEL``: synthetic frames, then
    fine-tuned and calibrated on the 47 shipped real frames; ``make
    default-cnn``) when PyTorch is installed (``pip install 'shmp[cnn]'``),
    else the S-HMP model (``shmp.resources.SHMP_MODEL``; ``make
    default-model``), which needs nothing beyond the core dependencies.

    Raises
    ------
    ModelFileError
        The chosen file is not installed.
    """
    path = CNN_MODEL if importlib.util.find_spec("torch") is not None and CNN_MODEL.is_file() else SHMP_MODEL
    if not path.is_file():
        raise ModelFileError(path, "the shipped model is not installed; build it with `make default-model` "
                                   "(S-HMP) or `make default-cnn` (the CNN), or pass --model")
    return path
