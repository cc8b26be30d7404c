"""Augmentation of labelled RGB-D frames, with labels, ranks, depth and intrinsics kept consistent.

A few real frames go further in training with copies that a camera could
have seen: turned about the optical axis, mirrored, nearer or farther, under
other light. Every function here takes a :class:`~shmp.io.Frame` and
returns a new one whose pixels, ground truth and camera agree, so that
:func:`shmp.geometry.backproject` of the new frame gives the same 3D scene
(turned, mirrored or moved as stated).

- :func:`rotate90`: exact quarter turns (``np.rot90``; fx/fy and cx/cy swap);
- :func:`rotate`: any in-plane angle about the principal point (the camera's
  roll; the intrinsics stay the same);
- :func:`flip`: a mirror image (``cx -> W - 1 - cx``): the mirrored scene,
  a valid "other tool";
- :func:`scale`: the image resized by ``s``; by default the same camera sees
  the scene moved along its optical axis (the tool ``s`` times larger in
  pixels, its 3D shape unchanged), see :func:`scale`;
- :func:`color_jitter`: white balance, brightness, contrast, saturation and
  hue of the RGB image only;
- :func:`random_augment` and :func:`augment_frame`: random draws of all of
  these, ranges in :class:`Augmentation`, deterministic for a seed.

Resampling: label maps, ranks and depth take the *nearest* source pixel
(depth is never interpolated across a depth edge; missing depth stays NaN);
RGB is interpolated bilinearly (area-averaged when shrinking). Pixels with
no source (outside the original image) get missing depth, background labels,
rank 0 and black RGB.

An augmented frame keeps its source's tool name and frame number
(``frame.id.tool``), so it falls in the same cross-validation group as its
source and never leaks across folds.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import cv2
import numpy as np

from shmp.core.errors import ConfigError
from shmp.io.frame import Frame, FrameId, Intrinsics

__all__ = [
    "Augmentation",
    "rotate90",
    "rotate",
    "flip",
    "scale",
    "color_jitter",
    "random_augment",
    "augment_frame",
    "SCALE_MODES",
]

#: The ways :func:`scale` keeps the 3D scene consistent.
SCALE_MODES = ("distance", "resolution")

# ITU-R BT.601 luma and the YIQ chroma axes (hue turns rotate I, Q)
_LUMA = (0.299, 0.587, 0.114)
_YIQ = ((0.299, 0.587, 0.114), (0.595716, -0.274453, -0.321263), (0.211456, -0.522591, 0.311135))
_YIQ_INV = ((1.0, 0.9563, 0.6210), (1.0, -0.2721, -0.6474), (1.0, -1.1070, 1.7046))


def _new_id(frame: Frame) -> FrameId | None:
    """The source's tool and frame number, without file paths (the new frame has none)."""
    return None if frame.id is None else FrameId(frame.id.tool, frame.id.frame)


def _made(frame: Frame, rgb, depth, intrinsics, labels, ranks, materials=None) -> Frame:
    def u8(a):
        return None if a is None else np.ascontiguousarray(a, dtype=np.uint8)

    return Frame(np.ascontiguousarray(rgb, dtype=np.uint8), np.ascontiguousarray(depth, dtype=np.float32),
                 intrinsics, u8(labels), u8(ranks), _new_id(frame), u8(materials))


def _check_frame(frame) -> Frame:
    if not isinstance(frame, Frame):
        raise ConfigError(f"expected a shmp.io.Frame, got {type(frame).__name__}")
    return frame


# --------------------------------------------------------------------------- exact
def rotate90(frame: Frame, k: int = 1) -> Frame:
    """The frame turned by ``k`` quarter turns counter-clockwise (as displayed), exactly.

    Parameters
    ----------
    frame : Frame
    k : int
        Quarter turns; negative turns clockwise.

    Returns
    -------
    Frame
        ``W x H`` for odd ``k``. One counter-clockwise turn maps pixel
        ``(u, v)`` to ``(v, W - 1 - u)`` and the intrinsics to
        ``fx' = fy, fy' = fx, cx' = cy, cy' = W - 1 - cx``; every 3D point
        ``(X, Y, Z)`` becomes ``(Y, -X, Z)`` (a turn about the optical axis).
    """
    frame = _check_frame(frame)
    k = int(k) % 4
    K = frame.intrinsics
    out_k = K
    h, w = frame.shape
    for _ in range(k):
        out_k = Intrinsics(out_k.fy, out_k.fx, out_k.cy, (w - 1) - out_k.cx)
        h, w = w, h

    def r(a):
        return None if a is None else np.rot90(a, k, axes=(0, 1))

    return _made(frame, r(frame.rgb), r(frame.depth), out_k, r(frame.labels), r(frame.ranks), r(frame.materials))


def flip(frame: Frame, axis: str = "horizontal") -> Frame:
    """The mirror image of a frame (a mirrored scene: a valid "other tool").

    Parameters
    ----------
    frame : Frame
    axis : {"horizontal", "vertical"}
        ``"horizontal"`` swaps left and right (``cx' = W - 1 - cx``; 3D
        points ``(X, Y, Z) -> (-X, Y, Z)``); ``"vertical"`` swaps top and
        bottom (``cy' = H - 1 - cy``; ``Y -> -Y``).

    Returns
    -------
    Frame
    """
    frame = _check_frame(frame)
    K = frame.intrinsics
    h, w = frame.shape
    if axis == "horizontal":
        ax, out_k = 1, Intrinsics(K.fx, K.fy, (w - 1) - K.cx, K.cy)
    elif axis == "vertical":
        ax, out_k = 0, Intrinsics(K.fx, K.fy, K.cx, (h - 1) - K.cy)
    else:
        raise ConfigError(f"flip axis must be 'horizontal' or 'vertical', got {axis!r}")

    def f(a):
        return None if a is None else np.flip(a, axis=ax)

    return _made(frame, f(frame.rgb), f(frame.depth), out_k, f(frame.labels), f(frame.ranks), f(frame.materials))


# ------------------------------------------------------------------ resampling
def _resample(frame: Frame, src_u, src_v, depth_of=None):
    """Gather every map of ``frame`` at source coordinates ``(src_u, src_v)`` (float HxW).

    Labels, ranks, materials and depth: the nearest source pixel; RGB: bilinear. Target
    pixels whose nearest source lies outside the frame get no data.
    ``depth_of`` (callable) maps the gathered depth (e.g. a shift).
    """
    h, w = frame.shape
    iu = np.floor(src_u + 0.5).astype(np.int64)
    iv = np.floor(src_v + 0.5).astype(np.int64)
    inside = (iu >= 0) & (iu < w) & (iv >= 0) & (iv < h)
    iu_c, iv_c = np.clip(iu, 0, w - 1), np.clip(iv, 0, h - 1)

    def nearest(a, fill):
        out = a[iv_c, iu_c]
        out[~inside] = fill
        return out

    depth = nearest(frame.depth, np.nan)
    if depth_of is not None:
        depth = depth_of(depth)
    labels = None if frame.labels is None else nearest(frame.labels, 0)
    ranks = None if frame.ranks is None else nearest(frame.ranks, 0)
    materials = None if frame.materials is None else nearest(frame.materials, 0)
    rgb = cv2.remap(frame.rgb, src_u.astype(np.float32), src_v.astype(np.float32), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)
    rgb[~inside] = 0
    return rgb, depth, labels, ranks, materials


def rotate(frame: Frame, angle: float) -> Frame:
    """The frame turned by ``angle`` degrees about the principal point (the camera's roll).

    Parameters
    ----------
    frame : Frame
    angle : float
        Degrees, counter-clockwise as displayed (as OpenCV's
        ``getRotationMatrix2D``).

    Returns
    -------
    Frame
        Same size and the same intrinsics: the camera turned about its
        optical axis. Every 3D point ``P`` becomes ``Rz(-angle) P`` (``Rz``
        the rotation about the camera's z axis, x right, y down), i.e.
        ``(X cos a + Y sin a, -X sin a + Y cos a, Z)``; the rotation is done
        in normalised image coordinates, so it is exact for ``fx != fy``
        too. What turns out of the image is lost; the corners that turn in
        have no data (missing depth, background).
    """
    frame = _check_frame(frame)
    a = math.radians(float(angle))
    if not math.isfinite(a):
        raise ConfigError(f"rotation angle must be finite, got {angle!r}")
    K = frame.intrinsics
    h, w = frame.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    xn, yn = (u - K.cx) / K.fx, (v - K.cy) / K.fy  # target, normalised
    c, s = math.cos(a), math.sin(a)
    # target x' = Rz(-a) x  =>  source x = Rz(a) x'
    xs, ys = c * xn - s * yn, s * xn + c * yn
    rgb, depth, labels, ranks, materials = _resample(frame, K.cx + K.fx * xs, K.cy + K.fy * ys)
    return _made(frame, rgb, depth, K, labels, ranks, materials)


def _reference_depth(frame: Frame) -> float:
    """The tool's depth: median valid depth of labelled pixels (of all valid pixels without labels)."""
    d = frame.depth
    ok = np.isfinite(d)
    if frame.labels is not None and np.any(ok & (frame.labels > 0)):
        ok &= frame.labels > 0
    return float(np.median(d[ok])) if np.any(ok) else float("nan")


def scale(frame: Frame, factor: float, mode: str = "distance") -> Frame:
    """The frame resized by ``factor``, with depth and intrinsics consistent.

    Parameters
    ----------
    frame : Frame
    factor : float
        Size factor ``s > 0``: the new frame is ``round(s W) x round(s H)``
        (``sx = W' / W`` and ``sy = H' / H`` are the exact factors used;
        ``s = sqrt(sx sy)`` below).
    mode : {"distance", "resolution"}
        ``"distance"`` (default): the *same camera* (focal lengths kept)
        sees the scene moved along its optical axis by
        ``dz = Z_ref (1 / s - 1)``, where ``Z_ref`` is the tool's depth (the
        median depth of the labelled pixels): depth values are shifted by
        ``dz``, the principal point follows the resize
        (``cx' = (cx + 0.5) sx - 0.5``). The tool keeps its physical size
        and its 3D shape (points near ``Z_ref`` keep ``X, Y`` and move by
        ``dz`` in ``Z``; relief ``h`` off ``Z_ref`` changes ``X, Y`` by the
        factor ``(Z_ref + s h) / (Z_ref + h)``, under 2 % for a tool's
        relief at a metre), so the tool appears ``s`` times larger in pixels
        as it would nearer the camera. Depths pushed to ``<= 0`` become
        missing.
        ``"resolution"``: a camera of ``s`` times the resolution sees the
        same scene: the intrinsics scale by ``(sx, sy)``
        (:meth:`Intrinsics.scaled`), depth values are unchanged, and every
        3D point stays where it was.

    Returns
    -------
    Frame

    Notes
    -----
    Dividing the depth by ``s`` with the focal length kept is not offered:
    it makes the tool's relief ``s`` times flatter (or deeper) than its
    width, so its normals and curvature would disagree with its outline.
    """
    frame = _check_frame(frame)
    s = float(factor)
    if not (math.isfinite(s) and s > 0):
        raise ConfigError(f"scale factor must be a positive number, got {factor!r}")
    if mode not in SCALE_MODES:
        raise ConfigError(f"scale mode must be one of {', '.join(SCALE_MODES)}, got {mode!r}")
    K = frame.intrinsics
    h, w = frame.shape
    w2, h2 = max(1, round(w * s)), max(1, round(h * s))
    sx, sy = w2 / w, h2 / h
    cx, cy = (K.cx + 0.5) * sx - 0.5, (K.cy + 0.5) * sy - 0.5
    if mode == "resolution":
        out_k = Intrinsics(K.fx * sx, K.fy * sy, cx, cy)
        depth_of = None
    else:
        out_k = Intrinsics(K.fx, K.fy, cx, cy)
        z_ref = _reference_depth(frame)
        dz = 0.0 if not math.isfinite(z_ref) else z_ref * (1.0 / math.sqrt(sx * sy) - 1.0)

        def depth_of(d):
            d = (d.astype(np.float64) + dz).astype(np.float32)
            d[~(d > 0)] = np.nan
            return d

    v2, u2 = np.mgrid[0:h2, 0:w2].astype(np.float64)
    src_u, src_v = (u2 + 0.5) / sx - 0.5, (v2 + 0.5) / sy - 0.5
    _, depth, labels, ranks, materials = _resample(frame, src_u, src_v, depth_of)
    interp = cv2.INTER_AREA if sx * sy < 1 else cv2.INTER_LINEAR
    rgb = cv2.resize(frame.rgb, (w2, h2), interpolation=interp)
    return _made(frame, rgb, depth, out_k, labels, ranks, materials)


# ---------------------------------------------------------------------- colour
def _weighted(rgb, row):
    return rgb[..., 0] * row[0] + rgb[..., 1] * row[1] + rgb[..., 2] * row[2]


def color_jitter(frame: Frame, brightness: float = 1.0, contrast: float = 1.0, saturation: float = 1.0,
                 hue: float = 0.0, white_balance=(1.0, 1.0, 1.0)) -> Frame:
    """The frame under other light: its RGB changed, everything else as it was.

    Applied in this order on RGB in ``[0, 255]``, then rounded and clipped
    to uint8.

    Parameters
    ----------
    frame : Frame
    brightness : float
        Factor on every channel (1 keeps it).
    contrast : float
        Factor on the distance from the image's mean luma.
    saturation : float
        Factor on each pixel's distance from its own luma (0 = gray).
    hue : float
        Turn of the hue, as a fraction of a full turn (rotation of the YIQ
        chroma plane).
    white_balance : sequence of 3 float
        Gains on R, G and B.

    Returns
    -------
    Frame
    """
    frame = _check_frame(frame)
    vals = {"brightness": brightness, "contrast": contrast, "saturation": saturation}
    for name, v in vals.items():
        if not (math.isfinite(float(v)) and float(v) >= 0):
            raise ConfigError(f"{name} must be a number >= 0, got {v!r}")
    gains = np.asarray(white_balance, dtype=np.float32).reshape(-1)
    if gains.shape != (3,) or not np.all(np.isfinite(gains)) or np.any(gains < 0):
        raise ConfigError(f"white_balance must be three gains >= 0, got {white_balance!r}")
    if not math.isfinite(float(hue)):
        raise ConfigError(f"hue must be finite, got {hue!r}")
    x = frame.rgb.astype(np.float32) * gains * np.float32(brightness)
    luma = _weighted(x, _LUMA)
    x = (x - np.float32(luma.mean())) * np.float32(contrast) + np.float32(luma.mean())
    luma = _weighted(x, _LUMA)[..., None]
    x = luma + (x - luma) * np.float32(saturation)
    if float(hue) != 0.0:
        t = 2.0 * math.pi * float(hue)
        c, s = np.float32(math.cos(t)), np.float32(math.sin(t))
        y, i, q = (_weighted(x, row) for row in _YIQ)
        i, q = c * i - s * q, s * i + c * q
        yiq = np.stack([y, i, q], axis=-1)
        x = np.stack([_weighted(yiq, row) for row in _YIQ_INV], axis=-1)
    rgb = np.clip(np.rint(x), 0, 255).astype(np.uint8)
    return _made(frame, rgb, frame.depth.copy(), frame.intrinsics,
                 None if frame.labels is None else frame.labels.copy(),
                 None if frame.ranks is None else frame.ranks.copy(),
                 None if frame.materials is None else frame.materials.copy())


# ---------------------------------------------------------------------- random
@dataclass(frozen=True)
class Augmentation:
    """Ranges of the random draws of :func:`random_augment`.

    Parameters
    ----------
    rotation : float
        Largest in-plane turn, degrees: uniform in ``[-rotation, rotation]``.
    flip : float
        Probability of a horizontal mirror.
    scale : tuple (low, high)
        Size factor, log-uniform in ``[low, high]`` (1, 1 keeps the size).
    scale_mode : {"distance", "resolution"}
        See :func:`scale`.
    brightness, contrast, saturation : float
        Factors uniform in ``[1 - b, 1 + b]``.
    hue : float
        Hue turn uniform in ``[-hue, hue]`` (fraction of a full turn).
    white_balance : float
        Gain of each of R, G, B uniform in ``[1 - w, 1 + w]``.
    """

    rotation: float = 30.0
    flip: float = 0.5
    scale: tuple = (0.8, 1.25)
    scale_mode: str = "distance"
    brightness: float = 0.2
    contrast: float = 0.2
    saturation: float = 0.2
    hue: float = 0.03
    white_balance: float = 0.1

    def __post_init__(self):
        def num(v):
            return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) \
                and math.isfinite(float(v))

        for name in ("rotation", "brightness", "contrast", "saturation", "hue", "white_balance"):
            v = getattr(self, name)
            if not (num(v) and v >= 0):
                raise ConfigError(f"Augmentation.{name} must be a number >= 0, got {v!r}")
        for name in ("brightness", "contrast", "saturation", "white_balance"):
            if getattr(self, name) >= 1:
                raise ConfigError(f"Augmentation.{name} must be < 1 (factors stay positive), "
                                  f"got {getattr(self, name)!r}")
        if not (num(self.flip) and 0 <= self.flip <= 1):
            raise ConfigError(f"Augmentation.flip must be a probability in [0, 1], got {self.flip!r}")
        sc = self.scale
        if not (isinstance(sc, (tuple, list)) and len(sc) == 2 and all(num(v) and v > 0 for v in sc)
                and sc[0] <= sc[1]):
            raise ConfigError(f"Augmentation.scale must be (low, high) with 0 < low <= high, got {sc!r}")
        object.__setattr__(self, "scale", (float(sc[0]), float(sc[1])))
        if self.scale_mode not in SCALE_MODES:
            raise ConfigError(f"Augmentation.scale_mode must be one of {', '.join(SCALE_MODES)}, "
                              f"got {self.scale_mode!r}")

    def to_dict(self) -> dict:
        """Plain JSON-able values (for a model file's data manifest)."""
        d = asdict(self)
        d["scale"] = list(d["scale"])
        return d


def random_augment(frame: Frame, rng: np.random.Generator, config: Augmentation | None = None) -> Frame:
    """One random copy of a frame: scale, turn, mirror and light, drawn from ``rng``.

    Parameters
    ----------
    frame : Frame
    rng : numpy.random.Generator
    config : Augmentation, optional
        The ranges (default :class:`Augmentation()`).

    Returns
    -------
    Frame

    Notes
    -----
    The draws are made in a fixed order and always all of them (also when a
    range is 0), so the same generator state gives the same frame.
    """
    cfg = Augmentation() if config is None else config
    if not isinstance(cfg, Augmentation):
        raise ConfigError(f"config must be an Augmentation, got {type(cfg).__name__}")
    lo, hi = cfg.scale
    s = math.exp(rng.uniform(math.log(lo), math.log(hi)))
    angle = rng.uniform(-cfg.rotation, cfg.rotation)
    mirror = rng.uniform() < cfg.flip
    b, c, sat = (1.0 + rng.uniform(-r, r) for r in (cfg.brightness, cfg.contrast, cfg.saturation))
    hue = rng.uniform(-cfg.hue, cfg.hue)
    wb = 1.0 + rng.uniform(-cfg.white_balance, cfg.white_balance, size=3)
    out = frame
    if s != 1.0:
        out = scale(out, s, cfg.scale_mode)
    if angle != 0.0:
        out = rotate(out, angle)
    if mirror:
        out = flip(out, "horizontal")
    return color_jitter(out, b, c, sat, hue, tuple(float(g) for g in wb))


def augment_frame(frame: Frame, n: int, seed=0, config: Augmentation | None = None) -> list[Frame]:
    """``n`` random copies of a frame (:func:`random_augment`), deterministic for ``seed``.

    Parameters
    ----------
    frame : Frame
    n : int
        Copies (>= 0).
    seed : int, sequence of int, numpy.random.SeedSequence or numpy.random.Generator
        Seeds :func:`numpy.random.default_rng` (a Generator is used as is).
    config : Augmentation, optional

    Returns
    -------
    list of Frame
        Each with the source's tool and frame number.
    """
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 0:
        raise ConfigError(f"number of augmented copies must be an int >= 0, got {n!r}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    return [random_augment(frame, rng, config) for _ in range(int(n))]
