"""The encoder's input: one dict of raw feature maps (kind -> H x W x C) per frame.

The raw per-pixel features of thesis section 2.7.1 (:data:`shmp.core.features.RAW_FEATURE_KINDS`),
as :func:`shmp.geometry.raw_feature_maps` computes them; a :class:`shmp.io.Frame`
is accepted in place of its maps.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from shmp.core.errors import ConfigError
from shmp.core.features import RAW_FEATURE_KINDS
from shmp.geometry import raw_feature_maps
from shmp.io import Frame

__all__ = ["as_maps", "get_map", "resolve_kinds", "check_segments", "frame_inputs"]


def as_maps(item, kinds):
    """A frame's dict of maps (computing those of ``kinds`` from a Frame if needed)."""
    if isinstance(item, Mapping):
        return item

    if isinstance(item, Frame):
        return raw_feature_maps(item, kinds)
    raise ConfigError(f"expected a dict of raw feature maps (or a Frame), got {type(item).__name__}")


def get_map(maps, kind, channels=None):
    """Map ``kind`` of ``maps`` as a C-contiguous (H, W, C) float32 array.

    A 2-D map gets one channel; non-finite values become 0.

    Raises
    ------
    ConfigError
        The kind is missing, the map is not numeric HxW[xC], or it has other
        than ``channels`` channels (when given).
    """
    if kind not in maps:
        raise ConfigError(f"raw feature map {kind!r} missing (maps given: {sorted(maps)})")
    a = np.asarray(maps[kind])
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3 or not np.issubdtype(a.dtype, np.number):
        raise ConfigError(f"raw feature map {kind!r} must be a numeric HxW or HxWxC array, got shape {a.shape}")
    if channels is not None and a.shape[2] != channels:
        raise ConfigError(f"raw feature map {kind!r} has {a.shape[2]} channels, the encoder was fit on {channels}")
    a = np.ascontiguousarray(a, dtype=np.float32)
    if not np.isfinite(a).all():
        a = np.nan_to_num(a, nan=0.0, posinf=0.0, neginf=0.0)
    return a


def resolve_kinds(kinds, first_maps) -> tuple[str, ...]:
    """The kinds to code, in output order.

    ``kinds`` as given (a name or a sequence of distinct names); None: every
    kind of the first frame's maps, those of :data:`~shmp.core.features.RAW_FEATURE_KINDS`
    first in that order, then any others sorted.
    """
    if kinds is not None:
        names = [kinds] if isinstance(kinds, str) else list(kinds)
        if not names or len(set(names)) != len(names):
            raise ConfigError(f"kinds must be distinct raw feature kinds, got {kinds!r}")
        return tuple(str(k) for k in names)
    known = [k for k in RAW_FEATURE_KINDS if k in first_maps]
    return tuple(known + sorted(k for k in first_maps if k not in known))


def check_segments(segments):
    """A superpixel label image as (H, W) int64 labels >= 0.

    Raises
    ------
    ConfigError
        Not a non-empty 2-D integer array, or a negative label.
    """
    seg = np.asarray(segments)
    if seg.ndim != 2 or not np.issubdtype(seg.dtype, np.integer):
        raise ConfigError(f"segments must be a 2-D integer label image, got {seg.dtype} {seg.shape}")
    if seg.size == 0 or seg.min() < 0:
        raise ConfigError("segments must be non-empty with labels >= 0")
    return seg.astype(np.int64, copy=False)


def frame_inputs(maps, kinds, channels, shape):
    """kind -> :func:`get_map` of one frame, each checked to be of size ``shape`` (H, W)."""
    inputs = {}
    for k in kinds:
        inp = get_map(maps, k, channels[k])
        if inp.shape[:2] != shape:
            raise ConfigError(f"map {k!r} is {inp.shape[:2]} but segments are {shape}")
        inputs[k] = inp
    return inputs
