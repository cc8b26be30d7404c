"""Part geometry of real and generated tools: each part's length, width, height and area in the board's plane.

:func:`part_geometry` measures the labelled parts of one frame against the
support board's plane (:func:`board_plane`); :func:`part_rows` and
:func:`part_table` compare real frames with generated ones, category by
category (``python -m shmp.synthetic.qa.calibration --parts``);
:func:`part_ranges_from_frames` turns the measurements of labelled real frames
into the generator's part ranges by a fixed rule (:data:`RANGE_RULE`).

"""

from __future__ import annotations

import cv2
import numpy as np

from shmp.core.labels import AFFORDANCES
from shmp.geometry.depth import backproject
from shmp.io.frame import Frame, category_of
from shmp.synthetic.ranges import DIMENSIONS, PartRanges

__all__ = ["PART_KEYS", "RANGE_RULE", "board_plane", "part_geometry", "part_ranges_from_frames", "part_rows",
           "part_table"]


#: The figures of :func:`part_geometry` (one row per frame and affordance region).
PART_KEYS = ("length_cm", "width_cm", "height_mm", "area_cm2", "length_to_grasp", "area_to_grasp")


def board_plane(points, labels, inner: int = 5, outer: int = 20):
    """Plane fitted to the board around the tool: unit normal (towards the camera) and offset.

    The valid 3D points in a ring ``inner`` to ``outer`` px around the
    labelled pixels get a total-least-squares plane (SVD), re-fitted twice
    without the points more than 3 robust standard deviations off it.

    Parameters
    ----------
    points : ndarray, shape (H, W, 3)
        Camera-frame points (:func:`~shmp.geometry.depth.backproject`), NaN where missing.
    labels : ndarray of int, shape (H, W)

    Returns
    -------
    (n, d) or None
        ``n . X + d`` is the height (m) of point ``X`` above the board, ``n``
        pointing towards the camera (``n_z < 0``). None when the ring has
        fewer than 30 valid points.
    """
    lab = (np.asarray(labels) > 0).astype(np.uint8)
    ko, ki = 2 * outer + 1, 2 * inner + 1
    ring = (cv2.dilate(lab, np.ones((ko, ko), np.uint8)) > 0) & ~(cv2.dilate(lab, np.ones((ki, ki), np.uint8)) > 0)
    ok = ring & np.isfinite(points).all(-1)
    X = points[ok].astype(np.float64)
    if len(X) < 30:
        return None
    keep = np.ones(len(X), bool)
    for _ in range(3):
        c = X[keep].mean(0)
        n = np.linalg.svd(X[keep] - c, full_matrices=False)[2][-1]
        r = (X - c) @ n
        keep = np.abs(r) < 3 * (1.4826 * np.median(np.abs(r[keep])) + 1e-4)
    if n[2] > 0:
        n = -n
    return n, float(-n @ c)


def part_geometry(frame: Frame, min_pixels: int = 20) -> list[dict]:
    """Metric size of each affordance region of a frame: length, width, height, area.

    The labelled pixels are back-projected with the frame's depth and
    intrinsics (:func:`~shmp.geometry.depth.backproject`); the board is the
    plane of :func:`board_plane`. Per label ``1..7`` (``frame.labels``) with
    at least ``min_pixels`` valid points:

    * ``length_cm``, ``width_cm``: extents along the first two principal
      axes of the 3D points, from the 5th to the 95th percentile, divided by
      0.9 (a uniform rectangle gives its side lengths);
    * ``height_mm``: the 95th percentile of the height above the board (how
      far the part stands up from the board it lies on);
    * ``area_cm2``: the area of the part's image projected onto the board
      plane, the sum over its pixels of ``Z^2 / (fx fy |cos a|)``, ``a`` the
      angle between the pixel's ray and the board normal (pixels without
      depth take the board's);
    * ``length_to_grasp``, ``area_to_grasp``: ``length_cm`` and ``area_cm2``
      over those of the frame's grasp region (label 1); NaN without one.

    Returns
    -------
    list of dict
        One row per region, with ``affordance`` (name) and ``label`` (id)
        and the :data:`PART_KEYS`. Empty when the frame has no labels or no
        board around the tool.
    """
    if frame.labels is None or not (frame.labels > 0).any():
        return []
    P = backproject(frame.depth, frame.intrinsics).astype(np.float64)
    plane = board_plane(P, frame.labels)
    if plane is None:
        return []
    n, d0 = plane
    K = frame.intrinsics
    H, W = frame.shape
    vv, uu = np.mgrid[:H, :W]
    ray = np.stack([(uu - K.cx) / K.fx, (vv - K.cy) / K.fy, np.ones((H, W))], -1)
    rn = ray @ n
    z_board = np.where(np.abs(rn) > 1e-9, -d0 / np.where(np.abs(rn) > 1e-9, rn, 1.0), np.nan)
    # |cos a| = |ray . n| / |ray|; a pixel's solid angle times range^2 over |cos a|: its area on a board-parallel plane
    z = np.where(np.isfinite(frame.depth), frame.depth, z_board)
    pix_area = z ** 2 / (K.fx * K.fy) * np.linalg.norm(ray, axis=-1) ** 3 / np.maximum(np.abs(rn), 1e-6)
    valid = np.isfinite(P).all(-1)
    rows = []
    for c in range(1, len(AFFORDANCES) + 1):
        m = frame.labels == c
        X = P[m & valid]
        if len(X) < min_pixels:
            continue
        h = X @ n + d0
        Y = X - X.mean(0)
        axes = np.linalg.svd(Y, full_matrices=False)[2]
        ext = []
        for a in axes[:2]:
            t = Y @ a
            lo, hi = np.percentile(t, [5, 95])
            ext.append((hi - lo) / 0.9)
        a_cm2 = float(np.nansum(pix_area[m]) * 1e4)
        rows.append({"affordance": AFFORDANCES[c - 1], "label": c, "length_cm": ext[0] * 100,
                     "width_cm": ext[1] * 100, "height_mm": float(np.percentile(h, 95) * 1000),
                     "area_cm2": a_cm2})
    grasp = next((r for r in rows if r["label"] == 1), None)
    for r in rows:
        r["length_to_grasp"] = r["length_cm"] / grasp["length_cm"] if grasp else float("nan")
        r["area_to_grasp"] = r["area_cm2"] / grasp["area_cm2"] if grasp else float("nan")
    return rows


def part_rows(frames) -> list[dict]:
    """:func:`part_geometry` of every frame, each row with the frame's ``tool`` and ``category``."""
    out = []
    for f in frames:
        for r in part_geometry(f):
            out.append({"tool": f.id.tool, "category": category_of(f.id.tool), **r})
    return out


def part_table(real_rows: list[dict], gen_rows: list[dict], keys=PART_KEYS) -> str:
    """Markdown table: per category and affordance, the real median / generated median of each figure.

    The last column is the largest relative difference ``gen / real - 1``
    over ``keys`` (the ratios to the grasp part included).
    """
    def groups(rows):
        g = {}
        for r in rows:
            g.setdefault((r["category"], r["label"]), []).append(r)
        return g

    R, G = groups(real_rows), groups(gen_rows)
    head = "| category | affordance | n real / gen | " + " | ".join(f"{k} real / gen" for k in keys) + " | worst |"
    lines = [head, "|" + " --- |" * (len(keys) + 4)]
    for key in sorted(set(R) | set(G)):
        r, g = R.get(key, []), G.get(key, [])
        cells, worst = [], 0.0
        for k in keys:
            mr = float(np.nanmedian([x[k] for x in r])) if r and np.isfinite([x[k] for x in r]).any() else np.nan
            mg = float(np.nanmedian([x[k] for x in g])) if g and np.isfinite([x[k] for x in g]).any() else np.nan
            if np.isfinite(mr) and np.isfinite(mg) and abs(mr) > 1e-9:
                rel = mg / mr - 1
                worst = rel if abs(rel) > abs(worst) else worst
            fmt = "{:.2f}" if "to_grasp" in k else "{:.1f}"
            cells.append(" / ".join("-" if not np.isfinite(x) else fmt.format(x) for x in (mr, mg)))
        name = AFFORDANCES[key[1] - 1]
        lines.append(f"| {key[0]} | {name} | {len(r)} / {len(g)} | " + " | ".join(cells) + f" | {worst:+.0%} |")
    return "\n".join(lines)


#: The rule of :func:`part_ranges_from_frames`: the relative margin on each side of the measured span, the
#: fewest frames of a category that set its ranges (fewer: the catalogue's ranges stay), and the factor off the
#: category's median beyond which a measurement is a failure (stray depth pixels) and left out.
RANGE_RULE = {"margin": 0.15, "min_frames": 2, "outlier": 2.0}

#: Figure of :func:`part_geometry` and its metres per unit, per dimension suffix of :data:`DIMENSIONS`.
_FIGURES = {"length": ("length_cm", 0.01), "width": ("width_cm", 0.01), "height": ("height_mm", 0.001)}


def part_ranges_from_frames(frames, margin: float = RANGE_RULE["margin"],
                            min_frames: int = RANGE_RULE["min_frames"], outlier: float = RANGE_RULE["outlier"],
                            rows=None) -> PartRanges:
    """The generator's part ranges computed from labelled real frames, by a fixed rule.

    For each category and each of its dimensions (:data:`DIMENSIONS`, e.g.
    the knife's ``"cut.length"``), the figure of :func:`part_geometry` that
    names it (``length_cm``, ``width_cm``, ``height_mm`` of the affordance
    part) is read on every frame of the category that has the part, turned
    into the builder's parameter (metres times the dimension's factor: a
    radius is half the measured diameter over
    :data:`~shmp.synthetic.ranges.DISC`); values more than a factor
    ``outlier`` off their median are measurement failures (a few stray depth
    pixels made one real knife's blade 77 cm long) and are left out; the
    range is the span of the others widened by ``margin`` on each side::

        (min(v) * (1 - margin), max(v) * (1 + margin))

    A category with fewer than ``min_frames`` frames that have the part
    keeps the catalogue's range (one tool is no category: the rule that
    generator 2.1.0 applied by hand, here without exception). The rule uses
    nothing but the given frames, so ranges computed from a fold's training
    frames never depend on its held-out ones.

    Parameters
    ----------
    frames : iterable of Frame
        Labelled frames (their tool names give the category).
    margin : float
        Relative widening of the measured span on each side (default 0.15).
    min_frames : int
        Fewest frames of a category that set its ranges (default 2).
    outlier : float
        Factor off the median beyond which a value is left out (default 2).
    rows : list of dict, optional
        Their :func:`part_rows`, if already measured (then ``frames`` only names them).

    Returns
    -------
    PartRanges
        With ``source`` saying the rule and the number of frames, and
        ``frames`` the stems used.
    """
    frames = list(frames)
    rows = part_rows(frames) if rows is None else rows
    by = {}
    for r in rows:
        by.setdefault((r["category"], r["affordance"]), []).append(r)
    out = {}
    for cat, dims in DIMENSIONS.items():
        for dim, (_, factor) in dims.items():
            aff, suffix = dim.split(".")
            key, unit = _FIGURES[suffix]
            vals = [r[key] for r in by.get((cat, aff), []) if np.isfinite(r[key])]
            if len({r["tool"] for r in by.get((cat, aff), [])}) < max(int(min_frames), 1) or not vals:
                continue
            v = np.asarray(vals, float) * unit * factor
            med = float(np.median(v))
            v = v[(v >= med / outlier) & (v <= med * outlier)]
            out.setdefault(cat, {})[dim] = (float(v.min() * (1 - margin)), float(v.max() * (1 + margin)))
    stems = tuple(sorted(f.id.stem for f in frames))
    return PartRanges(out, f"part_ranges_from_frames (margin {margin:g}, min_frames {int(min_frames)}, outlier "
                           f"{outlier:g}) on "
                           f"{len(stems)} labelled frames", stems)
