"""The image, probability and point-cloud files that ``shmp predict`` writes per frame.

* ``<stem>_label.png``: uint8 single-channel PNG of label ids (0..7).
* ``<stem>_overlay.png``: the labels in :data:`LABEL_COLORS` blended over the
  RGB image, with a legend of the labels present.
* ``<stem>_proba.npz``: ``proba`` (H, W, 8) float16 (or float32) class
  probabilities and ``label_names``-free numeric content, readable with
  ``np.load(..., allow_pickle=False)``.
* ``<stem>.ply``: labelled 3D points in metres (camera frame), binary little
  endian, vertex properties ``x y z`` (float32), ``red green blue`` and
  ``label`` (uint8); Open3D, MeshLab and CloudCompare read it.
* ``<stem>_parts.json``: the parts of :func:`shmp.geometry.extract_parts`
  (:func:`shmp.outputs.parts.write_parts_json`).

A model with a material stream (the two-stream CNN of thesis chapter 4,
:class:`shmp.cnn.CNNMaterialDetector`) adds (:data:`MATERIAL_SUFFIXES`):

* ``<stem>_material.png``: the material map in :data:`MATERIAL_COLORS`
  (RGB, ``none`` black), with a legend of the materials present;
* ``<stem>_material_ids.png``: uint8 single-channel PNG of the material ids
  (0 none, 1 ceramic .. 9 wood: :data:`shmp.core.labels.MATERIAL_NAMES`),
  the layout of a dataset's ``_material.png``.

Each writer builds the file's bytes in memory and hands them to
:func:`shmp.io.umd.atomic_write_bytes` (temporary file + rename), so a kill
never leaves a half-written output.
"""

from __future__ import annotations

import io
from pathlib import Path

import cv2
import numpy as np

from shmp.core.errors import ConfigError, ShmpError
from shmp.core.labels import LABEL_COLORS, LABEL_NAMES, MATERIAL_COLORS, MATERIAL_NAMES, N_CLASSES, N_MATERIAL_CLASSES
from shmp.io.umd import atomic_write_bytes

__all__ = [
    "LABEL_COLORS",
    "OUTPUT_SUFFIXES",
    "MATERIAL_SUFFIXES",
    "MATERIAL_COLORS",
    "colorize_materials",
    "write_material_png",
    "write_material_ids_png",
    "colorize_labels",
    "overlay_labels",
    "write_label_png",
    "write_overlay_png",
    "write_proba_npz",
    "write_ply",
]

#: Output file name suffixes per frame stem.
OUTPUT_SUFFIXES = {
    "label": "_label.png",
    "overlay": "_overlay.png",
    "proba": "_proba.npz",
    "ply": ".ply",
    "parts": "_parts.json",
}
#: The material maps' suffixes (written only for a model with a material stream).
MATERIAL_SUFFIXES = {
    "material": "_material.png",
    "material_ids": "_material_ids.png",
}


def _png_bytes(img: np.ndarray, path) -> bytes:
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise ShmpError(f"{path}: PNG encoding failed")
    return buf.tobytes()


def _check_labels(labels) -> np.ndarray:
    labels = np.asarray(labels)
    if labels.ndim != 2:
        raise ConfigError(f"labels must be HxW, got shape {labels.shape}")
    if labels.size and (labels.min() < 0 or labels.max() >= N_CLASSES):
        raise ConfigError(f"labels must lie in 0..{N_CLASSES - 1}")
    return labels.astype(np.uint8, copy=False)


def colorize_labels(labels) -> np.ndarray:
    """RGB image (uint8 HxWx3) of a label map in :data:`LABEL_COLORS`."""
    return LABEL_COLORS[_check_labels(labels)]


def overlay_labels(rgb, labels, alpha: float = 0.55, legend: bool = True,
                   dim_background: float = 0.0) -> np.ndarray:
    """Blend the label colours over ``rgb``; background pixels keep the image.

    Parameters
    ----------
    rgb : ndarray of uint8, shape (H, W, 3)
    labels : ndarray of int, shape (H, W)
    alpha : float
        Opacity of the label colour over affordance pixels.
    legend : bool
        Draw a legend box (colour swatch and name of each label present) in
        the top-left corner when the image is at least 96 px wide.
    dim_background : float
        Fraction by which background pixels are darkened (0 keeps them), so
        the labelled parts stand out.

    Returns
    -------
    ndarray of uint8, shape (H, W, 3)
    """
    labels = _check_labels(labels)
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8 or rgb.shape != labels.shape + (3,):
        raise ConfigError(f"rgb must be uint8 of shape {labels.shape + (3,)}, got {rgb.dtype} {rgb.shape}")
    if not (0 <= alpha <= 1 and 0 <= dim_background <= 1):
        raise ConfigError("alpha and dim_background must lie in [0, 1]")
    out = rgb.astype(np.float32)
    fg = labels > 0
    out[fg] = (1 - alpha) * out[fg] + alpha * LABEL_COLORS[labels[fg]]
    out[~fg] *= 1 - dim_background
    out = np.clip(np.rint(out), 0, 255).astype(np.uint8)
    if legend:
        _draw_legend(out, [int(k) for k in np.unique(labels) if k > 0], LABEL_COLORS, LABEL_NAMES, (95, 130))
    return out


def _draw_legend(out, present, colors, names, widths) -> None:
    """Draw, in place, a legend of the ids ``present`` (their ``colors`` and ``names``) in the top-left corner
    of ``out`` (uint8 HxWx3) on a dimmed box ``widths`` (small image, from 320 px wide) px wide, when the
    image is at least 96 px wide and the box fits its height."""
    h, w = out.shape[:2]
    if not present or w < 96:
        return
    scale = 0.35 if w < 320 else 0.5
    row = 11 if w < 320 else 16
    box_w, box_h = int(widths[0] if w < 320 else widths[1]), row * len(present) + 4
    if box_h >= h:
        return
    out[:box_h, :box_w] = (0.4 * out[:box_h, :box_w].astype(np.float32)).astype(np.uint8)
    for i, k in enumerate(present):
        y0 = 2 + i * row
        c = tuple(int(v) for v in colors[k])
        cv2.rectangle(out, (3, y0 + 1), (3 + row - 4, y0 + row - 3), c, thickness=-1)
        cv2.putText(out, names[k], (row + 2, y0 + row - 3), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1,
                    cv2.LINE_AA)


def write_label_png(path, labels) -> Path:
    """Write label ids as a single-channel uint8 PNG."""
    path = Path(path)
    atomic_write_bytes(path, _png_bytes(_check_labels(labels), path))
    return path


def write_overlay_png(path, rgb, labels, alpha: float = 0.55) -> Path:
    """Write :func:`overlay_labels` as an RGB PNG."""
    path = Path(path)
    img = overlay_labels(rgb, labels, alpha)
    atomic_write_bytes(path, _png_bytes(cv2.cvtColor(img, cv2.COLOR_RGB2BGR), path))
    return path


def write_proba_npz(path, proba, dtype=np.float16) -> Path:
    """Write ``proba`` (H, W, 8) as ``np.savez_compressed`` member ``proba``.

    Also stores ``classes`` (int 0..7), so a reader needs no label table.
    """
    path = Path(path)
    proba = np.asarray(proba)
    if proba.ndim != 3 or proba.shape[2] != N_CLASSES:
        raise ConfigError(f"proba must be HxWx{N_CLASSES}, got {proba.shape}")
    bio = io.BytesIO()
    np.savez_compressed(bio, proba=proba.astype(dtype), classes=np.arange(N_CLASSES, dtype=np.uint8))
    atomic_write_bytes(path, bio.getvalue())
    return path


_PLY_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                       ("red", "u1"), ("green", "u1"), ("blue", "u1"), ("label", "u1")])


def write_ply(path, points, colors, labels, binary: bool = True) -> Path:
    """Write labelled 3D points as a PLY point cloud.

    Parameters
    ----------
    path : path-like
    points : ndarray, shape (N, 3) or (H, W, 3)
        Metres, camera frame; rows with a non-finite coordinate are dropped.
    colors : ndarray of uint8, shape (N, 3) or (H, W, 3)
        RGB colour per point.
    labels : ndarray of int, shape (N,) or (H, W)
    binary : bool
        ``binary_little_endian 1.0`` (default) or ``ascii 1.0``.

    Returns
    -------
    Path
    """
    path = Path(path)
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    col = np.asarray(colors, dtype=np.uint8).reshape(-1, 3)
    lab = np.asarray(labels).reshape(-1)
    if not (len(pts) == len(col) == len(lab)):
        raise ConfigError(f"points, colors and labels disagree in length: {len(pts)}, {len(col)}, {len(lab)}")
    keep = np.all(np.isfinite(pts), axis=1)
    v = np.empty(int(keep.sum()), dtype=_PLY_DTYPE)
    v["x"], v["y"], v["z"] = pts[keep, 0], pts[keep, 1], pts[keep, 2]
    v["red"], v["green"], v["blue"] = col[keep, 0], col[keep, 1], col[keep, 2]
    v["label"] = lab[keep].astype(np.uint8)
    fmt = "binary_little_endian" if binary else "ascii"
    header = (
        f"ply\nformat {fmt} 1.0\ncomment shmp labelled point cloud, metres, camera frame "
        f"(x right, y down, z forward)\nelement vertex {len(v)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        "property uchar label\nend_header\n"
    ).encode("ascii")
    if binary:
        body = v.tobytes()
    else:
        lines = [f"{r['x']:.5f} {r['y']:.5f} {r['z']:.5f} {r['red']} {r['green']} {r['blue']} {r['label']}"
                 for r in v]
        body = ("\n".join(lines) + ("\n" if lines else "")).encode("ascii")
    atomic_write_bytes(path, header + body)
    return path


def _check_materials(materials) -> np.ndarray:
    materials = np.asarray(materials)
    if materials.ndim != 2:
        raise ConfigError(f"materials must be HxW, got shape {materials.shape}")
    if materials.size and (materials.min() < 0 or materials.max() >= N_MATERIAL_CLASSES):
        raise ConfigError(f"material ids must lie in 0..{N_MATERIAL_CLASSES - 1}")
    return materials.astype(np.uint8, copy=False)


def colorize_materials(materials, legend: bool = True) -> np.ndarray:
    """RGB image (uint8 HxWx3) of a material map in :data:`MATERIAL_COLORS`, with a legend of the materials
    present (not ``none``) in the top-left corner when the image is at least 96 px wide."""
    materials = _check_materials(materials)
    out = np.ascontiguousarray(MATERIAL_COLORS[materials])
    if legend:
        _draw_legend(out, [int(k) for k in np.unique(materials) if k > 0], MATERIAL_COLORS, MATERIAL_NAMES,
                     (80, 110))
    return out


def write_material_png(path, materials) -> Path:
    """Write the colour-coded material map (:func:`colorize_materials`) as an RGB PNG."""
    path = Path(path)
    img = colorize_materials(materials)
    atomic_write_bytes(path, _png_bytes(np.ascontiguousarray(img[..., ::-1]), path))
    return path


def write_material_ids_png(path, materials) -> Path:
    """Write material ids (uint8 HxW, 0..9) as a single-channel PNG (a dataset's ``_material.png`` layout)."""
    path = Path(path)
    atomic_write_bytes(path, _png_bytes(_check_materials(materials), path))
    return path
