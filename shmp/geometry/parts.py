"""Parts a robot can act on: connected regions of one affordance, in 3D.

:func:`extract_parts` turns a pixel labelling into :class:`Part` records:
pixel mask, 3D centroid, principal axes and extents in metres (PCA of the
region's 3D points), mean surface normal, image and surface area, and a
confidence. This is the "collection of part surfaces with their predicted
affordances and 3D location, which can be used by a robot for manipulation"
of section 2.1 of the thesis. :func:`shmp.outputs.write_parts_json` writes
them as the ``<stem>_parts.json`` of ``shmp predict``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from shmp.core.errors import ConfigError
from shmp.core.labels import BACKGROUND, LABEL_NAMES, N_CLASSES
from shmp.io.frame import Intrinsics

__all__ = ["Part", "extract_parts"]


@dataclass(eq=False)
class Part:
    """One connected region of one affordance.

    Attributes
    ----------
    label : int
        Affordance id (1..7).
    name : str
        Affordance name.
    mask : ndarray of bool, shape (H, W)
    bbox : tuple of int
        ``(row0, col0, row1, col1)``, end exclusive.
    n_pixels : int
        Area in pixels.
    n_points : int
        Pixels with a valid 3D point.
    centroid : ndarray, shape (3,)
        Mean 3D point in metres (camera frame); NaN when no pixel has depth.
    axes : ndarray, shape (3, 3)
        Principal axes (rows, unit vectors, by decreasing variance) of the
        region's 3D points; ``axes[0]`` is the principal axis.
    extent : ndarray, shape (3,)
        Length of the region along each axis in metres: the spread between
        the 2nd and 98th percentiles of the projections (robust to stray
        depth pixels).
    mean_normal : ndarray, shape (3,)
        Unit mean of the surface normals (NaN when none).
    area_m2 : float
        Surface area: each pixel covers ``(Z / fx) (Z / fy) / |cos theta|``
        square metres, theta the angle between the normal and the viewing ray
        (``|cos theta|`` clipped at 0.2 to bound grazing pixels).
    confidence : float
        Mean probability of the part's label over its pixels.
    """

    label: int
    name: str
    mask: np.ndarray
    bbox: tuple
    n_pixels: int
    n_points: int
    centroid: np.ndarray
    axes: np.ndarray
    extent: np.ndarray
    mean_normal: np.ndarray
    area_m2: float
    confidence: float

    @property
    def principal_axis(self) -> np.ndarray:
        return self.axes[0]

    def to_dict(self, include_mask: bool = False) -> dict:
        """JSON-ready dict (NaN written as None).

        The mask is summarised by ``bbox`` (the label PNG holds it pixel by
        pixel); ``include_mask=True`` adds its pixel rows and columns.
        """

        def fl(a):
            a = np.asarray(a, dtype=float)
            if a.ndim == 0:
                return None if not np.isfinite(a) else round(float(a), 6)
            return [fl(x) for x in a]

        d = {
            "label": int(self.label),
            "name": self.name,
            "bbox": [int(v) for v in self.bbox],
            "n_pixels": int(self.n_pixels),
            "n_points": int(self.n_points),
            "centroid_m": fl(self.centroid),
            "principal_axis": fl(self.axes[0]),
            "axes": fl(self.axes),
            "extent_m": fl(self.extent),
            "mean_normal": fl(self.mean_normal),
            "area_m2": fl(self.area_m2),
            "confidence": fl(self.confidence),
        }
        if include_mask:
            rows, cols = np.nonzero(self.mask)
            d["mask_rows"], d["mask_cols"] = rows.tolist(), cols.tolist()
        return d


def extract_parts(labels, points, normals=None, proba=None, intrinsics: Intrinsics | None = None,
                  min_pixels: int = 20, connectivity: int = 2) -> list[Part]:
    """Connected regions of each affordance with their 3D geometry.

    Parameters
    ----------
    labels : ndarray of int, shape (H, W)
        Pixel labels, 0 background.
    points : ndarray of float, shape (H, W, 3)
        3D points in metres, NaN where depth is missing.
    normals : ndarray of float, shape (H, W, 3), optional
        Unit surface normals (NaN missing).
    proba : ndarray of float, shape (H, W, 8), optional
        Class probabilities; the confidence is their mean over the part (NaN
        without them).
    intrinsics : Intrinsics, optional
        Needed for the surface area (NaN without it).
    min_pixels : int
        Regions smaller than this are dropped.
    connectivity : {1, 2}
        4- or 8-connectivity of :func:`scipy.ndimage.label`.

    Returns
    -------
    list of Part
        Sorted by label, then by decreasing size.
    """
    labels = np.asarray(labels)
    if labels.ndim != 2:
        raise ConfigError(f"labels must be HxW, got shape {labels.shape}")
    h, w = labels.shape
    points = np.asarray(points, dtype=np.float64)
    if points.shape != (h, w, 3):
        raise ConfigError(f"points must be {h}x{w}x3, got {points.shape}")
    if normals is not None:
        normals = np.asarray(normals, dtype=np.float64)
        if normals.shape != (h, w, 3):
            raise ConfigError(f"normals must be {h}x{w}x3, got {normals.shape}")
    if proba is not None:
        proba = np.asarray(proba)
        if proba.shape != (h, w, N_CLASSES):
            raise ConfigError(f"proba must be {h}x{w}x{N_CLASSES}, got {proba.shape}")
    if connectivity not in (1, 2):
        raise ConfigError("connectivity must be 1 or 2")
    structure = ndimage.generate_binary_structure(2, connectivity)
    parts: list[Part] = []
    for k in range(N_CLASSES):
        if k == BACKGROUND:
            continue
        cc, n = ndimage.label(labels == k, structure=structure)
        if n == 0:
            continue
        sizes = np.bincount(cc.ravel(), minlength=n + 1)
        slices = ndimage.find_objects(cc)
        order = sorted(range(1, n + 1), key=lambda i: (-sizes[i], i))
        for i in order:
            if sizes[i] < min_pixels:
                continue
            sl = slices[i - 1]
            mask = np.zeros((h, w), dtype=bool)
            mask[sl] = cc[sl] == i
            parts.append(_describe(k, mask, sl, points, normals, proba, intrinsics))
    return parts


def _describe(k, mask, sl, points, normals, proba, intrinsics) -> Part:
    P = points[mask]
    good = np.all(np.isfinite(P), axis=1)
    P = P[good]
    nan3 = np.full(3, np.nan)
    if len(P):
        centroid = P.mean(axis=0)
    else:
        centroid = nan3.copy()
    if len(P) >= 3:
        Q = P - centroid
        _, _, vt = np.linalg.svd(Q, full_matrices=False)
        axes = vt
        # a deterministic sign: largest-magnitude component positive
        for r in range(axes.shape[0]):
            j = int(np.argmax(np.abs(axes[r])))
            if axes[r, j] < 0:
                axes[r] = -axes[r]
        if axes.shape[0] < 3:
            axes = np.vstack([axes, np.full((3 - axes.shape[0], 3), np.nan)])
        proj = Q @ axes.T
        lo, hi = np.nanpercentile(proj, [2, 98], axis=0)
        extent = hi - lo
    else:
        axes = np.full((3, 3), np.nan)
        extent = nan3.copy()
    mean_normal = nan3.copy()
    area = np.nan
    if normals is not None:
        N = normals[mask]
        ok = np.all(np.isfinite(N), axis=1)
        if ok.any():
            m = N[ok].mean(axis=0)
            nm = np.linalg.norm(m)
            if nm > 0:
                mean_normal = m / nm
    if intrinsics is not None and len(P):
        Z = P[:, 2]
        px = (Z / intrinsics.fx) * (Z / intrinsics.fy)
        cos = np.ones_like(Z)
        if normals is not None:
            N = normals[mask][good]
            ray = P / np.linalg.norm(P, axis=1, keepdims=True)
            c = np.abs(np.sum(N * ray, axis=1))
            cos = np.where(np.isfinite(c), c, 1.0)
        area = float(np.sum(px / np.clip(cos, 0.2, 1.0)))
    conf = float(proba[..., k][mask].astype(np.float64).mean()) if proba is not None else float("nan")
    bbox = (sl[0].start, sl[1].start, sl[0].stop, sl[1].stop)
    return Part(k, LABEL_NAMES[k], mask, bbox, int(mask.sum()), int(len(P)), centroid, axes, extent,
                mean_normal, area, conf)
