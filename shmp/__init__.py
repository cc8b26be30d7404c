"""shmp: superpixel hierarchical matching pursuit for tool-part affordances.

The pipeline, stage by stage (each a module or package):

``data`` -> ``geometry`` -> ``superpixels`` -> ``hmp`` (on ``sparse``) ->
``classify`` -> ``crf`` -> ``metrics``; ``model`` ties them into the
:class:`~shmp.model.SHMP` estimator, and ``outputs`` writes what a robot
reads (label PNG, overlay, probabilities, PLY, parts JSON).

``from shmp import SHMP`` loads the estimator on first use, so that
``import shmp`` (and ``shmp --help``) stays light.

References
----------
.. [1] A. Myers, C. L. Teo, C. Fermuller, Y. Aloimonos. "Affordance Detection of
   Tool Parts from Geometric Features." ICRA 2015.
"""

from shmp.core.version import __version__

__all__ = ["SHMP", "__version__"]


def __getattr__(name):
    # PEP 562: the estimator (and scikit-learn, numba, ... behind it) is imported on first use
    if name == "SHMP":
        from shmp.model import SHMP

        return SHMP
    raise AttributeError(f"module 'shmp' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | {"SHMP"})
