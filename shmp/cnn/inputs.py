"""The input stack of the affordance CNN: the raw geometric maps of thesis section 3.3, concatenated.

"In order to train the network using the different geometric features
described in Section 3.3, we concatenate the desired feature maps into a
tensor which is then input to the first convolution layer. For each of the
features, we center and normalize the data using each channel's mean and
standard deviation, computed on all pixels in the training data" (section
3.5).

Kinds (:data:`INPUT_KINDS`, the names of :func:`shmp.geometry.raw_feature_maps`)
and the feature sets of Table 3.5 (:data:`FEATURE_SETS`):

* ``depth`` (Depth, 1 channel): the cleaned (smoothed and interpolated)
  depth of :func:`shmp.geometry.clean_depth`, de-meaned over the network's
  receptive field (:data:`DEMEAN_WINDOW` pixels, the CNN's analogue of the
  thesis's patch mean), metres;
* ``normal`` (SNorm, 3): surface normals;
* ``curvature`` (PCurv, 2): ``tanh`` of the principal curvatures;
* ``sicv`` (SI+CV, 2): shape index and ``tanh`` of the curvedness.

Missing depth is filled by :func:`shmp.geometry.raw_feature_maps` (nearest
measured pixel), so the stack is finite everywhere.

Resolution: a frame is resampled (:func:`shmp.io.augment.scale`, mode
``"resolution"``: the same scene, a camera of other resolution) so that its
focal length is :data:`WORKING_FOCAL` pixels, 7/16 of the Primesense 570.3
px: a 640 x 480 frame becomes 280 x 210, the input size of Table 3.1.
Frames of any size and crop are seen at the same pixel density.

The material stream of the two-stream network (thesis section 4.3) takes
RGB: ``rgb=True`` appends the three colour channels (``rgb / 255``) after
the geometric ones, standardised as they are (per-channel mean and standard
deviation over the training pixels).
"""

from __future__ import annotations

import cv2
import numpy as np

from shmp.core.errors import ConfigError, FrameError
from shmp.geometry import RAW_FEATURE_CHANNELS, raw_feature_maps
from shmp.io.augment import scale as scale_frame
from shmp.io.frame import Frame

__all__ = ["INPUT_KINDS", "FEATURE_SETS", "WORKING_FOCAL", "DEMEAN_WINDOW", "resolve_kinds", "input_channels",
           "working_scale", "working_frame", "input_stack", "channel_stats", "standardize", "RGB_CHANNELS"]

#: The geometric kinds of section 3.3, in stacking order.
INPUT_KINDS = ("depth", "normal", "curvature", "sicv")
#: The feature sets of Table 3.5 by name (``"all"`` is the last row).
FEATURE_SETS = {
    "depth": ("depth",),
    "depth+snorm": ("depth", "normal"),
    "depth+snorm+pcurv": ("depth", "normal", "curvature"),
    "all": INPUT_KINDS,
}
_ALIASES = {"snorm": "normal", "pcurv": "curvature", "si+cv": "sicv", "si/cv": "sicv"}
#: Focal length (pixels) of the network's input: 7/16 of the Primesense 570.3 px (640 x 480 -> 280 x 210).
WORKING_FOCAL = 570.3 * 7 / 16
#: Channels the material stream's RGB adds to the input stack.
RGB_CHANNELS = 3
#: Side (pixels at the working resolution) of the box the depth is de-meaned over: the receptive field of Table 3.1.
DEMEAN_WINDOW = 51


def resolve_kinds(features) -> tuple[str, ...]:
    """The kinds of a feature set: a name of :data:`FEATURE_SETS` or a sequence of kinds.

    Kinds may be written as the thesis names them (``"SNorm"``, ``"PCurv"``,
    ``"SI+CV"``); the result is in :data:`INPUT_KINDS` order, without repeats.

    Raises
    ------
    ConfigError
        An unknown set or kind, or an empty selection.
    """
    if isinstance(features, str):
        key = features.strip().lower().replace(" ", "")
        if key in FEATURE_SETS:
            return FEATURE_SETS[key]
        features = key.split("+") if key not in _ALIASES and key not in INPUT_KINDS else [key]
    try:
        names = [str(f).strip().lower() for f in features]
    except TypeError:
        raise ConfigError(f"features must be a feature set name or a sequence of kinds, got {features!r}") from None
    names = [_ALIASES.get(n, n) for n in names]
    bad = [n for n in names if n not in INPUT_KINDS]
    if bad or not names:
        raise ConfigError(f"unknown CNN input kind(s) {bad or names!r}; choose from {INPUT_KINDS} "
                          f"or a feature set of {tuple(FEATURE_SETS)}")
    return tuple(k for k in INPUT_KINDS if k in names)


def input_channels(kinds, rgb: bool = False) -> int:
    """Channels of the stack of ``kinds`` (8 for all four), plus :data:`RGB_CHANNELS` with ``rgb``."""
    return sum(RAW_FEATURE_CHANNELS[k] for k in kinds) + (RGB_CHANNELS if rgb else 0)


def working_scale(frame: Frame, focal: float = WORKING_FOCAL) -> float:
    """The resize factor that brings ``frame`` to the working resolution (focal length ``focal``)."""
    k = frame.intrinsics
    return float(focal / np.sqrt(k.fx * k.fy))


def working_frame(frame: Frame, focal: float = WORKING_FOCAL) -> Frame:
    """``frame`` resampled to the working resolution (itself when already there, within 0.1 %)."""
    if not isinstance(frame, Frame):
        raise FrameError(None, f"the CNN needs a shmp.io.Frame, got {type(frame).__name__}")
    s = working_scale(frame, focal)
    if abs(s - 1.0) < 1e-3:
        return frame
    return scale_frame(frame, s, mode="resolution")


def input_stack(frame: Frame, kinds=INPUT_KINDS, rgb: bool = False) -> np.ndarray:
    """The raw maps of ``kinds`` of a frame at its own resolution, stacked: float32 (C, H, W), finite.

    Parameters
    ----------
    frame : Frame
        Already at the working resolution (:func:`working_frame`) for the network.
    kinds : sequence of str
        A selection of :data:`INPUT_KINDS` (:func:`resolve_kinds`).
    rgb : bool, default False
        Append the frame's RGB divided by 255 (the material stream's input,
        thesis section 4.3).

    Returns
    -------
    ndarray of float32, shape (C, H, W)
        The channels in :data:`INPUT_KINDS` order (then R, G, B), not yet standardised.
    """
    kinds = resolve_kinds(kinds)
    maps = raw_feature_maps(frame, kinds)
    chans = []
    for k in kinds:
        m = maps[k]
        if k == "depth":
            d = m[..., 0].astype(np.float32)
            local = cv2.blur(d, (DEMEAN_WINDOW, DEMEAN_WINDOW), borderType=cv2.BORDER_REFLECT)
            m = (d - local)[..., None]
        chans.append(np.moveaxis(m, 2, 0))
    if rgb:
        chans.append(np.moveaxis(frame.rgb, 2, 0).astype(np.float32) / 255.0)
    return np.ascontiguousarray(np.concatenate(chans, axis=0), dtype=np.float32)


def channel_stats(stacks) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation of every channel over all pixels of ``stacks`` (float64 sums).

    Parameters
    ----------
    stacks : iterable of ndarray, shape (C, H, W)

    Returns
    -------
    mean, std : ndarray of float32, shape (C,)
        ``std`` is at least 1e-6 (a constant channel is only centred).
    """
    n, s, ss = 0, None, None
    for x in stacks:
        x = np.asarray(x, dtype=np.float64).reshape(x.shape[0], -1)
        s = x.sum(axis=1) if s is None else s + x.sum(axis=1)
        ss = (x * x).sum(axis=1) if ss is None else ss + (x * x).sum(axis=1)
        n += x.shape[1]
    if n == 0:
        raise ConfigError("no pixels to compute the input statistics from")
    mean = s / n
    std = np.sqrt(np.maximum(ss / n - mean * mean, 0.0))
    return mean.astype(np.float32), np.maximum(std, 1e-6).astype(np.float32)


def standardize(stack: np.ndarray, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
    """``(stack - mean) / std`` per channel, float32 (C, H, W)."""
    mean = np.asarray(mean, dtype=np.float32).reshape(-1, 1, 1)
    std = np.asarray(std, dtype=np.float32).reshape(-1, 1, 1)
    if stack.shape[0] != mean.shape[0]:
        raise ConfigError(f"the stack has {stack.shape[0]} channels, the statistics {mean.shape[0]}")
    return ((stack - mean) / std).astype(np.float32)
