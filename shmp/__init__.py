"""shmp: tool-part affordances in RGB-D images (Myers' thesis: S-HMP, structured random forests, the CNN).

The pipeline, stage by stage, each one package (``docs/architecture.md``):
``io`` -> ``geometry`` -> ``superpixels`` -> ``hmp`` (on ``sparse``) ->
``classify`` -> ``crf`` -> ``evaluation``; ``model`` ties them into the
:class:`~shmp.model.SHMP` estimator, ``srf`` and ``cnn`` are the other two
methods, ``outputs`` writes what a robot reads (label PNG, overlay,
probabilities, PLY, parts JSON), ``experiments`` runs the thesis's tables
and ``cli`` is the ``shmp`` command.

The names below load on first use (PEP 562), so that ``import shmp`` (and
``shmp --help``) stays light:

- :class:`SHMP`, :class:`SRFDetector`, :class:`CNNDetector`: the three methods;
- :func:`load_estimator`: the fitted estimator of a model file, whichever the method;
- :func:`read_frame`: one RGB-D frame from its files;
- :func:`predict_batch`: label every frame of folders and write every output.

References
----------
.. [1] A. Myers, C. L. Teo, C. Fermuller, Y. Aloimonos. "Affordance Detection of
   Tool Parts from Geometric Features." ICRA 2015.
"""

from importlib import import_module

from shmp.core.version import __version__

#: Public name -> the module it lives in (``load_estimator`` through :mod:`shmp.outputs`, which
#: imports every method's package, so that every method's files load).
_LAZY = {
    "SHMP": "shmp.model",
    "SRFDetector": "shmp.srf",
    "CNNDetector": "shmp.cnn",
    "load_estimator": "shmp.outputs",
    "predict_batch": "shmp.outputs",
    "read_frame": "shmp.io",
}

__all__ = [*_LAZY, "__version__"]


def __getattr__(name):
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'shmp' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
