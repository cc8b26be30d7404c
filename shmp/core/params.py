"""Parameter checks of the estimators, one way: plain ints and finite numbers, and the check list they run.

scikit-learn style estimators store their parameters in ``__init__`` and
validate them once, at ``fit`` (and on load): each lists ``(name, ok, what)``
and :func:`check_params` raises the :class:`~shmp.core.errors.ConfigError`
of the first that fails, naming the parameter, what it must be and what it got.
"""

from __future__ import annotations

import math

import numpy as np

from shmp.core.errors import ConfigError

__all__ = ["is_int", "is_number", "check_params"]


def is_int(v, lo=None) -> bool:
    """``v`` is an int (numpy ints too, never a bool), at least ``lo`` when given."""
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool) and (lo is None or v >= lo)


def is_number(v) -> bool:
    """``v`` is a finite int or float (numpy ones too, never a bool)."""
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and math.isfinite(v)


def check_params(est, checks) -> None:
    """Raise :class:`ConfigError` for the first ``(name, ok, what)`` of ``checks`` whose ``ok`` is false."""
    for name, ok, what in checks:
        if not ok:
            raise ConfigError(f"{name} must be {what}, got {getattr(est, name)!r}")
