"""Capture conditions of one RGB-D frame: is the depth registered to the colour, and is the scene at the
distance and size the detectors were trained for?

The detectors assume what the UMD captures give (thesis section 2.6, Myers et al. 2015): depth
registered to colour, the tool 0.5 to 1.5 m from the camera and a few hundred to some hundred
thousand pixels in size. :func:`registration_offset` estimates how far the depth's discontinuities
lie from the colour's edges, :func:`capture_problems` names every condition a frame breaks, so that
``shmp predict`` can warn about it, naming the frame.
"""

from __future__ import annotations

import cv2
import numpy as np

from shmp.core.errors import FrameError
from shmp.geometry._checks import check_depth

__all__ = ["TRAINED_DEPTH_RANGE", "TRAINED_REGION_AREA", "capture_problems", "registration_offset"]

#: Metres: the range of the median depth of the labelled region in the UMD captures and shmp's synthetic
#: data (the real depth lies between 530 and 1430 mm, ``../shared/design/SYNTHETIC.md``; tools 0.6 to 1 m).
TRAINED_DEPTH_RANGE = (0.45, 1.5)
#: Square centimetres: the area of the tool's region of interest seen from the camera in that data
#: (its pixels times the square of depth over focal length; a paring knife's blade is about 10 cm^2, a pot
#: with the region's margin about 1,000).
TRAINED_REGION_AREA = (3.0, 3000.0)


#: Frames at least twice this many pixels high are searched at half resolution (:func:`registration_offset`).
COARSE_FROM = 200


def _depth_edges(depth):
    """Pixels with a measured neighbour (right or below) over 1 cm and 2 % nearer or farther."""
    d = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
    edges = np.zeros(d.shape, dtype=bool)
    for a, b in ((d[:, :-1], d[:, 1:]), (d[:-1, :], d[1:, :])):
        jump = (a > 0) & (b > 0) & (np.abs(a - b) > np.maximum(0.01, 0.02 * np.minimum(a, b)))
        if a.shape[1] < d.shape[1]:
            edges[:, :-1] |= jump
        else:
            edges[:-1, :] |= jump
    return edges


def registration_offset(rgb, depth, *, max_shift: int = 32, step: int = 4, max_points: int = 2000,
                        random_state=0, _tol: int = 2):
    """The shift of the depth that best puts its discontinuities on the colour's edges, and what it gains.

    Depth discontinuities (a jump of over 1 cm and 2 % between measured
    neighbours) of a registered pair lie on
    intensity edges (Canny); those of an unregistered pair lie beside them,
    by the offset between the two cameras. Every shift of up to
    ``max_shift`` pixels (on a grid of ``step``) is scored by the share of
    the (at most ``max_points``) discontinuity pixels that fall within 2
    pixels of an edge once shifted.

    Parameters
    ----------
    rgb : ndarray (H, W, 3) uint8
    depth : ndarray (H, W) float
        Metres, NaN or 0 where missing.
    max_shift, step : int
        Pixels.
    max_points : int
        Discontinuity pixels scored (a seeded sample).
    random_state : int
        Seeds the sample.

    Returns
    -------
    (dy, dx) : tuple of int
        The best shift (rows, columns); ``(0, 0)`` when the frame has fewer
        than 30 discontinuity pixels.
    gain : float
        The best shift's share over the unshifted one's (1.0: registered as
        well as it can be told; NaN without discontinuities).
    """
    rgb = np.asarray(rgb)
    depth = check_depth(depth)
    if rgb.shape != depth.shape + (3,):
        raise FrameError(None, f"rgb {rgb.shape} and depth {depth.shape} differ in size")
    if min(depth.shape) >= 2 * COARSE_FROM:  # at half resolution: the shifts in steps of two pixels
        (dy, dx), gain = registration_offset(cv2.resize(rgb, (depth.shape[1] // 2, depth.shape[0] // 2),
                                                        interpolation=cv2.INTER_AREA),
                                             np.ascontiguousarray(depth[: depth.shape[0] // 2 * 2:2,
                                                                        : depth.shape[1] // 2 * 2:2]),
                                             max_shift=max_shift // 2, step=max(1, step // 2),
                                             max_points=max_points, random_state=random_state, _tol=1)
        return (2 * dy, 2 * dx), gain
    edges = _depth_edges(depth)
    ys, xs = np.nonzero(edges)
    if len(ys) < 30:
        return (0, 0), float("nan")
    if len(ys) > max_points:
        keep = np.random.default_rng(random_state).choice(len(ys), max_points, replace=False)
        ys, xs = ys[keep], xs[keep]
    gray = cv2.GaussianBlur(cv2.cvtColor(np.ascontiguousarray(rgb, dtype=np.uint8), cv2.COLOR_RGB2GRAY), (3, 3), 0)
    k = 2 * _tol + 1
    near = cv2.dilate((cv2.Canny(gray, 30, 90) > 0).astype(np.uint8), np.ones((k, k), np.uint8)) > 0
    H, W = depth.shape
    scores = {}

    def score(dy, dx):
        if (dy, dx) not in scores:
            y, x = ys + dy, xs + dx
            ok = (y >= 0) & (y < H) & (x >= 0) & (x < W)
            scores[(dy, dx)] = float(near[y[ok], x[ok]].mean()) if ok.sum() >= 30 else 0.0
        return scores[(dy, dx)]

    for dy in range(-max_shift, max_shift + 1, step):
        for dx in range(-max_shift, max_shift + 1, step):
            score(dy, dx)
    by, bx = max(scores, key=lambda k: (scores[k], -abs(k[0]) - abs(k[1])))
    for dy in range(max(-max_shift, by - step + 1), min(max_shift, by + step - 1) + 1):  # refined to a pixel
        for dx in range(max(-max_shift, bx - step + 1), min(max_shift, bx + step - 1) + 1):
            score(dy, dx)
    score(0, 0)
    best = max(scores, key=lambda k: (scores[k], -abs(k[0]) - abs(k[1])))
    zero = scores.get((0, 0), 0.0)
    return best, (scores[best] / zero if zero > 0 else float("inf"))


def capture_problems(rgb, depth, intrinsics, roi=None, *, min_offset: int = 6, min_gain: float = 1.5) -> list[str]:
    """What in one frame lies outside the capture conditions the detectors were trained for.

    Parameters
    ----------
    rgb : ndarray (H, W, 3) uint8
    depth : ndarray (H, W) float
        Metres.
    intrinsics : Intrinsics
        The camera's (its focal lengths turn pixels into area).
    roi : ndarray (H, W) bool, optional
        The region of interest (:func:`~shmp.geometry.region_of_interest`);
        without it the depth and size are not checked.
    min_offset, min_gain : float
        The depth is called unregistered when its best shift
        (:func:`registration_offset`) is at least ``min_offset`` pixels long
        and puts at least ``min_gain`` times as many discontinuities on
        colour edges as no shift does.

    Returns
    -------
    list of str
        One sentence per problem (empty when none): depth not registered to
        colour; the region's median depth outside :data:`TRAINED_DEPTH_RANGE`;
        the region's area seen from the camera outside
        :data:`TRAINED_REGION_AREA`.
    """
    depth = check_depth(depth)
    out = []
    (dy, dx), gain = registration_offset(rgb, depth)
    if np.hypot(dy, dx) >= min_offset and gain >= min_gain:
        out.append(f"the depth does not look registered to the colour: its edges match the colour's "
                   f"{gain:.1f}x better shifted by {dx:+d}, {dy:+d} px (x, y); register the pair first")
    if roi is not None:
        d = depth[roi & np.isfinite(depth) & (depth > 0)]
        if len(d):
            med = float(np.median(d))
            lo, hi = TRAINED_DEPTH_RANGE
            if not lo <= med <= hi:
                out.append(f"the tool's region lies {med:.2f} m away (median), outside the {lo:g} to {hi:g} m "
                           "the models were trained at")
            area = 1e4 * np.count_nonzero(roi) * med * med / (intrinsics.fx * intrinsics.fy)
            lo, hi = TRAINED_REGION_AREA
            if not lo <= area <= hi:
                out.append(f"the tool's region covers {area:.0f} cm^2 seen from the camera, outside the {lo:g} to "
                           f"{hi:g} cm^2 of the training frames")
    return out
