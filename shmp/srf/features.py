"""The SRF's per-patch features (thesis section 3.3) and its label patches.

Channels (per pixel, from the shared raw-feature stage
:func:`shmp.geometry.raw_feature_maps`, never recomputed here):

* ``depth`` (6 channels): the cleaned depth minus its mean over the N x N
  patch around the pixel (section 3.3.1: "we remove the mean from the
  patch"), the depth-gradient magnitude and the magnitude split into four
  orientation bins (HoG-Depth, section 3.3.1: "we compute gradients on the
  depth image and quantize them into four orientations");
* ``normal`` (3): surface normals (3.3.2);
* ``curvature`` (2): ``tanh``-scaled principal curvatures (3.3.3);
* ``sicv`` (2): shape index and ``tanh``-scaled curvedness (3.3.4, eq. 3.1).

Patch features, after Dollar and Zitnick's structured edge forests: every
channel is averaged over cells of ``shrink x shrink`` pixels; a patch of
``N x N`` pixels is ``n = N / shrink`` cells on a side, and its features
are (a) the ``n * n`` cell values of every channel ("pooled" channels) and
(b) the differences of every pair of the ``g x g`` grid cells of every
channel ("self-similarity"), ``g * g * (g * g - 1) / 2`` per channel. With
N = 16, shrink 2, g = 4 and the 13 channels: 13 * (64 + 120) = 2392
features. The pooled values carry the local shape at 2 px resolution; the
pairwise differences are invariant to a channel's offset over the patch
(the viewpoint-robustness the thesis asks of depth and normals), which is
why both are kept rather than only one.

Labels: the label map is averaged to the same cells as one fraction per
class (0 background, 1..7 the affordances), stored as uint8 pixel counts
(``0..shrink**2``); a label patch is the ``(8, n, n)`` block at a patch
position, what a leaf stores the mean of.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import uniform_filter

from shmp.core.errors import ConfigError
from shmp.core.features import resolve_features
from shmp.core.labels import N_CLASSES
from shmp.geometry import raw_feature_maps

__all__ = [
    "SRF_CHANNELS",
    "SRF_FEATURE_KINDS",
    "channel_maps",
    "feature_table",
    "frame_cells",
    "grid_means",
    "label_cells",
    "n_features",
    "pool_cells",
]

#: The raw feature kinds of section 3.3, in the thesis's order.
SRF_FEATURE_KINDS = ("depth", "normal", "curvature", "sicv")
#: Channels each kind contributes to the SRF's maps (``depth``: de-meaned
#: depth, gradient magnitude, four HoG-Depth orientations).
SRF_CHANNELS = {"depth": 6, "normal": 3, "curvature": 2, "sicv": 2}


def resolve_srf_kinds(features) -> tuple[str, ...]:
    """The SRF kinds of a ``features`` parameter, in the thesis's order.

    ``"all"`` (or ``"chapter3"``) is the four kinds of section 3.3; any other
    name or list goes through :func:`shmp.core.features.resolve_features` (e.g.
    ``"geometry"``, ``"depth,normal"``) and must name kinds of
    :data:`SRF_FEATURE_KINDS`.

    Raises
    ------
    ConfigError
        An unknown kind, or one the SRF does not use (``rgb``, ``gray``).
    """

    if isinstance(features, str) and features.strip().lower() in ("all", "chapter3"):
        return SRF_FEATURE_KINDS
    kinds = resolve_features(features)
    bad = [k for k in kinds if k not in SRF_CHANNELS]
    if bad:
        raise ConfigError(f"features: the SRF uses kinds from {SRF_FEATURE_KINDS} (or 'all'), got {features!r}")
    return tuple(k for k in SRF_FEATURE_KINDS if k in kinds)


def feature_table(n_channels: int, n: int, g: int) -> np.ndarray:
    """The (d, 6) int32 table ``(kind, c, y1, x1, y2, x2)`` of the patch features.

    Kind 0: cell ``(y1, x1)`` of channel ``c`` (``n * n`` per channel); kind
    1: grid cell ``(y1, x1)`` minus grid cell ``(y2, x2)`` (offsets in cells;
    ``g * g * (g * g - 1) / 2`` pairs per channel). See
    :mod:`shmp.srf._kernels` for how a row is evaluated.
    """
    gc = n // g
    rows = []
    for c in range(n_channels):
        for y in range(n):
            for x in range(n):
                rows.append((0, c, y, x, 0, 0))
    cells = [(a * gc, b * gc) for a in range(g) for b in range(g)]
    for c in range(n_channels):
        for p in range(len(cells)):
            for q in range(p + 1, len(cells)):
                rows.append((1, c) + cells[p] + cells[q])
    return np.ascontiguousarray(rows, dtype=np.int32)


def n_features(n_channels: int, n: int, g: int) -> int:
    """Patch feature dimension: ``n_channels * (n * n + g*g*(g*g-1)/2)``."""
    return n_channels * (n * n + g * g * (g * g - 1) // 2)


def channel_maps(maps: dict, kinds, patch_size: int) -> np.ndarray:
    """The (H, W, C) float32 channels of ``kinds`` from :func:`raw_feature_maps` output.

    ``depth`` becomes six channels (module docstring); the other kinds are
    taken as they are.
    """
    out = []
    for k in kinds:
        if k == "depth":
            d = maps["depth"][..., 0].astype(np.float32)
            out.append(d - uniform_filter(d, size=patch_size, mode="nearest"))
            gy, gx = np.gradient(d)
            mag = np.hypot(gx, gy).astype(np.float32)
            out.append(mag)
            ang = np.mod(np.arctan2(gy, gx), np.pi)  # orientation, not direction
            b = np.minimum((ang / (np.pi / 4)).astype(np.int64), 3)
            for q in range(4):
                out.append(np.where(b == q, mag, np.float32(0.0)))
        else:
            m = maps[k]
            out.extend(m[..., c] for c in range(m.shape[2]))
    return np.ascontiguousarray(np.stack(out, axis=-1), dtype=np.float32)


def _pad_to(a: np.ndarray, s: int) -> np.ndarray:
    """Edge-pad the first two axes of ``a`` up to multiples of ``s``."""
    h, w = a.shape[:2]
    ph, pw = (-h) % s, (-w) % s
    if ph or pw:
        a = np.pad(a, ((0, ph), (0, pw)) + ((0, 0),) * (a.ndim - 2), mode="edge")
    return a


def pool_cells(ch: np.ndarray, shrink: int, n: int) -> np.ndarray:
    """Channels (H, W, C) -> cell means (C, Hc + n, Wc + n), edge-padded by n//2 cells before and n - n//2 after.

    The padded cell ``(i, j)`` is the top-left of the patch centred on the
    unpadded cell ``(i, j)``.
    """
    a = _pad_to(ch, shrink)
    h, w, c = a.shape
    cells = a.reshape(h // shrink, shrink, w // shrink, shrink, c).mean(axis=(1, 3), dtype=np.float64)
    r = n // 2
    cells = np.pad(cells, ((r, n - r), (r, n - r), (0, 0)), mode="edge")
    return np.ascontiguousarray(cells.transpose(2, 0, 1), dtype=np.float32)


def grid_means(pooled: np.ndarray, gc: int) -> np.ndarray:
    """Means of ``gc x gc`` cells starting at every cell: (C, Hp - gc + 1, Wp - gc + 1) float32."""
    c, hp, wp = pooled.shape
    s = np.zeros((c, hp + 1, wp + 1))
    s[:, 1:, 1:] = pooled.astype(np.float64).cumsum(1).cumsum(2)
    g = s[:, gc:, gc:] - s[:, :-gc, gc:] - s[:, gc:, :-gc] + s[:, :-gc, :-gc]
    return np.ascontiguousarray(g / (gc * gc), dtype=np.float32)


def label_cells(labels: np.ndarray, shrink: int, n: int) -> np.ndarray:
    """Per-class pixel counts of every cell: (8, Hc + n, Wc + n) uint8, padded like :func:`pool_cells`."""
    lab = _pad_to(labels, shrink)
    h, w = lab.shape
    onehot = (lab[None] == np.arange(N_CLASSES, dtype=lab.dtype)[:, None, None])
    cells = onehot.reshape(N_CLASSES, h // shrink, shrink, w // shrink, shrink).sum(axis=(2, 4))
    r = n // 2
    cells = np.pad(cells, ((0, 0), (r, n - r), (r, n - r)), mode="edge")
    return np.ascontiguousarray(cells, dtype=np.uint8)


def frame_cells(frame, kinds, patch_size: int, shrink: int, g: int, *, points=None, normals=None):
    """``(pooled, grid, (Hc, Wc))`` of a frame: its channels at cell resolution, padded.

    Calls :func:`shmp.geometry.raw_feature_maps` once for the kinds
    (``points`` / ``normals``: precomputed geometry passed on to it).
    """

    maps = raw_feature_maps(frame, kinds=tuple(kinds), points=points, normals=normals)
    ch = channel_maps(maps, kinds, patch_size)
    n = patch_size // shrink
    pooled = pool_cells(ch, shrink, n)
    h, w = frame.shape
    return pooled, grid_means(pooled, n // g), (-(-h // shrink), -(-w // shrink))
