"""Input validation shared by the modules of :mod:`shmp.geometry`.

Each check raises the shmp error a user's bad input deserves and returns
the contiguous array of known dtype the kernels expect.
"""

from __future__ import annotations

import numpy as np

from shmp.core.errors import ConfigError, FrameError

__all__ = ["check_depth", "check_points", "check_window", "check_range_tol"]


def _desc(a):
    """``"float32 array of shape (4, 4)"`` or the type name, for error messages."""
    if isinstance(a, np.ndarray):
        return f"{a.dtype} array of shape {a.shape}"
    return type(a).__name__


def check_depth(depth, name="depth"):
    """A float HxW depth map of positive metres / NaN, as contiguous float32."""
    if not isinstance(depth, np.ndarray) or depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating):
        raise FrameError(None, f"{name} must be a float HxW array in metres, got {_desc(depth)}")
    if np.any(np.isinf(depth)) or np.any(depth[np.isfinite(depth)] <= 0):
        raise FrameError(None, f"{name} must be positive metres with NaN for missing (found <= 0 or inf)")
    return np.ascontiguousarray(depth, dtype=np.float32)


def check_points(points, name="points"):
    """A float HxWx3 map (points or normals), as contiguous float32."""
    if not isinstance(points, np.ndarray) or points.ndim != 3 or points.shape[2] != 3 \
            or not np.issubdtype(points.dtype, np.floating):
        raise FrameError(None, f"{name} must be a float HxWx3 array, got {_desc(points)}")
    return np.ascontiguousarray(points, dtype=np.float32)


def check_window(window, name="window"):
    """Half side ``window // 2`` of an odd window side ``>= 3``."""
    if not isinstance(window, (int, np.integer)) or window < 3 or window % 2 == 0:
        raise ConfigError(f"{name} must be an odd integer >= 3, got {window!r}")
    return int(window) // 2


def check_range_tol(range_tol):
    """The relative range gate of normals and curvatures, > 0."""
    if not (range_tol > 0):
        raise ConfigError(f"range_tol must be positive, got {range_tol!r}")
    return float(range_tol)
