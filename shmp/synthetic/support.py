"""Cloth and towel supports: a folded height field that tools rest on, instead of the blue board.

Other labs lay their tools on a cloth or towel, often folded over a box
(``../shared/other_lab/``: a blue cloth folded over a plastic box, about
0.4 m from the camera). :func:`cloth_support` draws such a support from a
seeded generator: a height field ``z = h(x, y)`` in the support's own frame
(the table plane z = 0, centred on the turntable), either a towel lying on
the table (a few millimetres of folded layers) or a cloth draped over a box
(a plateau 6 to 14 cm high whose edges fall to the table), with random
folds (ridges 0.5 to 2.5 cm high) and soft wrinkles on top.
:func:`rest_on` lays a tool on it: the folds under the tool and around it
are pressed flat (the cloth gives under the tool's weight) and the tool is
lifted until its lowest point touches the pressed cloth, so that nothing
sinks into a fold or floats above it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from shmp.synthetic.mesh import Mesh, grid, rot_z

__all__ = ["Support", "cloth_support", "rest_on", "height_at", "turned", "SUPPORTS", "CLOTH_SPACING", "FOLD_HEIGHT",
           "PRESS_MARGIN", "PRESS_FALLOFF"]

#: The supports ``DataOptions.support`` names: the UMD captures' blue board and a folded cloth or towel.
SUPPORTS = ("board", "cloth")
#: Grid spacing of the cloth's height field, m.
CLOTH_SPACING = 0.005
#: Range of the height of one fold (ridge) above the cloth around it, m.
FOLD_HEIGHT = (0.005, 0.025)
#: Folds are pressed flat within this distance of a tool's outline (m) ...
PRESS_MARGIN = 0.006
#: ... and come back to their full height over this distance beyond it (m).
PRESS_FALLOFF = 0.03


@dataclass
class Support:
    """A cloth or towel height field lying on the table.

    Attributes
    ----------
    x, y : float64 (nx,), (ny,)
        Grid coordinates of the height field in the support's frame, m.
    base : float64 (nx, ny)
        Height of the cloth without its folds: the table (plus the cloth's
        thickness) or the plateau of the box it is draped over, falling to the
        table at the box's edges.
    folds : float64 (nx, ny)
        What the folds and wrinkles add to ``base`` (>= 0 on the ridges;
        pressed flat under the tools by :func:`rest_on`).
    R, t : ndarray (3, 3), (3,)
        Pose in the world: ``x_world = R @ x_support + t``.
    albedo : (r, g, b)
    pattern : tuple or None
        A ``Part.pattern`` row (stripes of a towel, mottling), or None.
    kind : {"table", "box"}
        A towel on the table or a cloth over a box.
    fold_heights : tuple of float
        The height of each ridge drawn, m (:data:`FOLD_HEIGHT`).
    """

    x: np.ndarray
    y: np.ndarray
    base: np.ndarray
    folds: np.ndarray
    R: np.ndarray
    t: np.ndarray
    albedo: tuple
    pattern: tuple | None
    kind: str
    fold_heights: tuple

    @property
    def height(self) -> np.ndarray:
        """The cloth's height field, m (``base + folds``)."""
        return self.base + self.folds

    @property
    def mesh(self) -> Mesh:
        """The height field as one smooth grid mesh (part 0), in the support's frame."""
        X, Y = np.meshgrid(self.x, self.y, indexing="ij")
        return grid(np.stack([X, Y, self.height], -1), 0)


def height_at(support: Support, xy) -> np.ndarray:
    """The cloth's height (m) at points ``xy`` (n, 2) of the support's frame, bilinear; the table's (0) outside."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    x, y, h = support.x, support.y, support.height
    fx = (xy[:, 0] - x[0]) / (x[1] - x[0])
    fy = (xy[:, 1] - y[0]) / (y[1] - y[0])
    inside = (fx >= 0) & (fx <= len(x) - 1) & (fy >= 0) & (fy <= len(y) - 1)
    i = np.clip(np.floor(fx).astype(int), 0, len(x) - 2)
    j = np.clip(np.floor(fy).astype(int), 0, len(y) - 2)
    a, b = np.clip(fx - i, 0, 1), np.clip(fy - j, 0, 1)
    z = ((1 - a) * (1 - b) * h[i, j] + a * (1 - b) * h[i + 1, j] + (1 - a) * b * h[i, j + 1]
         + a * b * h[i + 1, j + 1])
    return np.where(inside, z, 0.0)


def _smoothstep(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3 - 2 * t)


def cloth_support(rng, albedo=(0.08, 0.16, 0.45), pattern=None, kind: str | None = None) -> Support:
    """Draw a cloth or towel support (at the identity pose; :func:`rest_on` and the scenes place it).

    Parameters
    ----------
    rng : numpy Generator
        Every draw of the shape (kind, sizes, folds, wrinkles).
    albedo : (r, g, b)
    pattern : tuple or None
        ``Part.pattern`` row of the fabric.
    kind : {"table", "box"} or None
        None: drawn (even odds).

    Returns
    -------
    Support
        ``table``: a towel 0.5 to 0.6 m by 0.4 to 0.5 m, 3 to 8 mm thick
        (folded layers), its edges falling to the table over 1 cm. ``box``:
        a box 0.36 to 0.46 m by 0.28 to 0.36 m and 6 to 14 cm high under the
        cloth, which falls to the table over 3 to 5 cm beyond its edges.
        Both carry 2 to 5 folds (ridges of :data:`FOLD_HEIGHT`, 0.8 to 3 cm
        wide, 0.1 to 0.5 m long, of random direction) and 3 wrinkles
        (sinusoids of 1 to 3 mm, wavelengths 4 to 12 cm) where the cloth lies
        flat.
    """
    if kind is None:
        kind = "box" if rng.random() < 0.5 else "table"
    if kind == "box":
        bw, bd = rng.uniform(0.36, 0.46), rng.uniform(0.28, 0.36)
        top = rng.uniform(0.06, 0.14)
        drape = rng.uniform(0.03, 0.05)
    elif kind == "table":
        bw, bd = rng.uniform(0.5, 0.6), rng.uniform(0.4, 0.5)
        top = rng.uniform(0.003, 0.008)
        drape = 0.01
    else:
        raise ValueError(f"unknown cloth kind {kind!r}; choose table or box")
    hw, hd = bw / 2 + drape + 0.01, bd / 2 + drape + 0.01
    x = np.arange(-hw, hw + 1e-9, CLOTH_SPACING)
    y = np.arange(-hd, hd + 1e-9, CLOTH_SPACING)
    X, Y = np.meshgrid(x, y, indexing="ij")
    # distance outside the box's (rounded) outline: 0 inside
    ox = np.maximum(np.abs(X) - bw / 2, 0.0)
    oy = np.maximum(np.abs(Y) - bd / 2, 0.0)
    out = np.hypot(ox, oy)
    flat = 1.0 - _smoothstep(out / drape)  # 1 on the plateau, 0 on the table
    base = 0.002 + (top - 0.002) * flat
    folds = np.zeros_like(X)
    heights = []
    for _ in range(int(rng.integers(2, 6))):
        a = rng.uniform(0, np.pi)
        c = np.array([rng.uniform(-0.35, 0.35) * bw, rng.uniform(-0.35, 0.35) * bd])
        across = -np.sin(a) * (X - c[0]) + np.cos(a) * (Y - c[1])
        along = np.cos(a) * (X - c[0]) + np.sin(a) * (Y - c[1])
        hgt, width, length = rng.uniform(*FOLD_HEIGHT), rng.uniform(0.008, 0.03), rng.uniform(0.1, 0.5)
        ridge = hgt * np.exp(-(across / width) ** 2) * np.exp(-(along / (0.5 * length)) ** 4)
        folds = np.maximum(folds, ridge)  # crossing folds do not stack
        heights.append(float(hgt))
    wr = np.zeros_like(X)
    for _ in range(3):
        a = rng.uniform(0, 2 * np.pi)
        wr += rng.uniform(0.001, 0.003) * (0.5 + 0.5 * np.sin(
            2 * np.pi * (np.cos(a) * X + np.sin(a) * Y) / rng.uniform(0.04, 0.12) + rng.uniform(0, 2 * np.pi)))
    folds = (folds + wr / 3.0) * flat  # folds where the cloth lies flat, not on the drape
    return Support(x, y, base, folds, np.eye(3), np.zeros(3), tuple(float(c) for c in albedo), pattern, kind,
                   tuple(heights))


def rest_on(support: Support, mesh: Mesh, R_local, centre_xy) -> tuple[Support, float]:
    """Lay a tool on the cloth: press the folds flat under it, and the height that puts it on the pressed cloth.

    Parameters
    ----------
    support : Support
    mesh : Mesh
        The tool's mesh in its own frame (lying on z = 0 or above).
    R_local : ndarray (3, 3)
        The tool's rotation in the support's frame (a turn about z).
    centre_xy : (x, y)
        Where its origin lies in the support's frame.

    Returns
    -------
    support : Support
        A copy whose folds are pressed flat under the tool's outline in plan
        (every triangle filled on the height field's grid) and within
        :data:`PRESS_MARGIN` of it, rising back to their full height over
        :data:`PRESS_FALLOFF` beyond (the base, a plateau or a drape, is
        kept).
    z : float
        The height of the tool's origin above the support's z = 0 that puts
        its lowest point on the pressed cloth: the maximum over the vertices
        of the cloth's height under the vertex minus the vertex's own height.
    """
    V = np.asarray(mesh.V, np.float64) @ np.asarray(R_local, np.float64).T
    V[:, :2] += np.asarray(centre_xy, np.float64)[:2]
    s = support.x[1] - support.x[0]
    # the outline in plan, on the grid (rows: x, columns: y), with 1/16 cell precision
    pts = np.rint(np.stack([(V[:, 1] - support.y[0]) / s, (V[:, 0] - support.x[0]) / s], 1) * 16).astype(np.int32)
    mask = np.zeros((len(support.x), len(support.y)), np.uint8)
    cv2.fillPoly(mask, list(pts[np.asarray(mesh.F)]), 1, lineType=cv2.LINE_8, shift=4)
    d = cv2.distanceTransform((1 - mask).astype(np.uint8), cv2.DIST_L2, 5) * s
    keep = _smoothstep((d - PRESS_MARGIN) / PRESS_FALLOFF)
    pressed = replace(support, folds=support.folds * keep)
    z = float(np.max(height_at(pressed, V[:, :2]) - V[:, 2]))
    return pressed, z


def turned(support: Support, yaw: float) -> Support:
    """The support turned by ``yaw`` rad about the world z axis through its centre (the turntable)."""
    return replace(support, R=rot_z(yaw))
