"""Depth, colour and registration statistics for calibrating the synthetic data against real Primesense frames.

The same measurements run on the real samples and on generated frames; the
real samples are square crops around the tool, so generated frames are
measured on the same kind of crop (:func:`object_crop`), after the JPEG
compression they are written with. :func:`depth_statistics` (holes, range,
noise, quantisation, sizes), :func:`colour_statistics` (CIELAB, colourfulness,
sharpness, noise, JPEG blocking) and :func:`alignment_statistics` (the
registration offset between depth and colour) give one row per crop;
:func:`frame_statistics` all three. Run
``python -m shmp.synthetic.qa.calibration`` to print the tables of
``docs/synthetic_calibration.md``. :func:`part_geometry` measures the
metric size of each affordance part (length, width, height above the board,
area, ratios to the grasp part); ``--parts`` prints its real vs generated
medians per category and affordance.
"""

from __future__ import annotations

import argparse
import glob
import json
from pathlib import Path

import cv2
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from shmp.core.errors import FrameError
from shmp.io.frame import Frame
from shmp.io.umd import atomic_write_bytes, read_frame
from shmp.resources import REAL_SAMPLE
from shmp.synthetic.generator import frame_number, frame_sensor, render_tool_frame
from shmp.synthetic.qa.parts import part_ranges_from_frames, part_rows, part_table
from shmp.synthetic.sensor import jpeg_roundtrip

__all__ = ["DEPTH_KEYS", "COLOUR_KEYS", "ALIGNMENT_KEYS", "object_crop", "flat_noise_mm", "depth_statistics", "colourfulness", "sharpness", "noise_sigma", "blockiness", "colour_statistics", "height_mask", "alignment_statistics", "frame_statistics", "real_statistics", "summarise", "generated_statistics", "main"]


#: The figures of :func:`depth_statistics`, :func:`colour_statistics` and :func:`alignment_statistics`.
DEPTH_KEYS = ("hole_fraction", "hole_fraction_tool", "z_min", "z_max", "z_median", "flat_noise_mm", "mm_levels",
              "tool_pixels", "part_pixels")


COLOUR_KEYS = ("L_mean", "L_std", "a_mean", "a_std", "b_mean", "b_std", "tool_L", "tool_chroma", "bg_L", "bg_a",
               "bg_b", "colourfulness", "sharpness", "noise", "blockiness")


ALIGNMENT_KEYS = ("reg_du", "reg_dv", "reg_shift", "depth_iou", "depth_area")


def object_crop(frame: Frame, factor: float = 1.3) -> Frame:
    """Square crop centred on the labelled pixels, ``factor`` times their bounding box.

    This mimics the real samples (square crops of 102 to 390 px around the
    tool). Raises :class:`FrameError` when the frame has no labelled pixel.
    """
    if frame.labels is None or not (frame.labels > 0).any():
        raise FrameError(frame.name, "no labelled pixels to crop around")
    v, u = np.nonzero(frame.labels > 0)
    H, W = frame.shape
    side = int(np.ceil(max(v.max() - v.min() + 1, u.max() - u.min() + 1) * factor))
    side = min(side, H, W)
    cv, cu = (v.max() + v.min()) // 2, (u.max() + u.min()) // 2
    v0 = int(np.clip(cv - side // 2, 0, H - side))
    u0 = int(np.clip(cu - side // 2, 0, W - side))
    sl = (slice(v0, v0 + side), slice(u0, u0 + side))
    return Frame(frame.rgb[sl].copy(), frame.depth[sl].copy(), frame.intrinsics.cropped(u0, v0),
                 frame.labels[sl].copy(), None if frame.ranks is None else frame.ranks[sl].copy(), frame.id)


def flat_noise_mm(depth, mask, k: int = 7, step: int = 4) -> float:
    """Median depth noise (mm) on flat regions: residual std of a local quadratic fit.

    Windows of ``k x k`` pixels (every ``step``) that lie entirely inside
    ``mask`` with valid depth get a least-squares quadric; the residual
    standard deviation (corrected for the 6 fitted parameters) is the noise.
    Returns NaN when no window qualifies.
    """
    d = np.asarray(depth, np.float64)
    ok = np.isfinite(d) & mask
    Wd = sliding_window_view(np.nan_to_num(d), (k, k))[::step, ::step]
    Mk = sliding_window_view(ok, (k, k))[::step, ::step].all(axis=(2, 3))
    if not Mk.any():
        return float("nan")
    X = Wd[Mk].reshape(-1, k * k).T
    yy, xx = np.mgrid[:k, :k]
    xx, yy = xx.ravel() - k // 2, yy.ravel() - k // 2
    A = np.c_[np.ones(k * k), xx, yy, xx ** 2, yy ** 2, xx * yy]
    coef = np.linalg.lstsq(A, X, rcond=None)[0]
    res = X - A @ coef
    s = np.sqrt((res ** 2).sum(0) / (k * k - 6)) * 1000.0
    return float(np.median(s))


def depth_statistics(frame: Frame) -> dict:
    """Figures compared between real and generated frames.

    Returns
    -------
    dict with
        ``hole_fraction`` (missing depth, whole frame), ``hole_fraction_tool``
        (on labelled pixels), ``z_min``, ``z_max``, ``z_median`` (m, valid
        pixels), ``flat_noise_mm`` (:func:`flat_noise_mm` on unlabelled
        pixels at least 3 px from the tool), ``mm_levels`` (fraction of the
        millimetre values between the 10th and 90th percentile of the board
        depth that occur: Primesense quantisation plus registration leaves
        few gaps), ``tool_pixels`` and ``part_pixels`` (median pixels per
        labelled affordance region).
    """
    d = frame.depth
    valid = np.isfinite(d)
    lab = frame.labels if frame.labels is not None else np.zeros(d.shape, np.uint8)
    tool = lab > 0
    near = cv2.dilate(tool.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    bg = ~near
    dv = d[valid]
    mm = np.round(d[valid & bg] * 1000)
    if mm.size:
        lo, hi = np.percentile(mm, [10, 90])
        levels = np.unique(mm[(mm >= lo) & (mm <= hi)])
        mm_levels = float(len(levels) / max(hi - lo + 1, 1))
    else:
        mm_levels = float("nan")
    parts = [int((lab == c).sum()) for c in np.unique(lab[tool])]
    return {
        "hole_fraction": float(1 - valid.mean()),
        "hole_fraction_tool": float(1 - valid[tool].mean()) if tool.any() else float("nan"),
        "z_min": float(dv.min()) if dv.size else float("nan"),
        "z_max": float(dv.max()) if dv.size else float("nan"),
        "z_median": float(np.median(dv)) if dv.size else float("nan"),
        "flat_noise_mm": flat_noise_mm(d, bg),
        "mm_levels": mm_levels,
        "tool_pixels": int(tool.sum()),
        "part_pixels": float(np.median(parts)) if parts else 0.0,
    }


def _gray(rgb):
    """Grey image (float32, 8-bit scale, not rounded) of an RGB uint8 image."""
    return cv2.cvtColor(np.asarray(rgb, np.float32), cv2.COLOR_RGB2GRAY)


def colourfulness(rgb) -> float:
    """Colourfulness of Hasler and Suesstrunk (2003): spread plus mean of the opponent channels rg, yb."""
    x = np.asarray(rgb, np.float64).reshape(-1, 3)
    rg = x[:, 0] - x[:, 1]
    yb = 0.5 * (x[:, 0] + x[:, 1]) - x[:, 2]
    return float(np.hypot(rg.std(), yb.std()) + 0.3 * np.hypot(rg.mean(), yb.mean()))


def sharpness(rgb) -> float:
    """Variance of the Laplacian of the grey image (8-bit levels squared): falls with blur."""
    return float(cv2.Laplacian(_gray(rgb), cv2.CV_32F, ksize=1).var())


def noise_sigma(rgb, mask=None) -> float:
    """Sensor noise (8-bit grey levels): Immerkaer's (1996) estimate on the flattest pixels.

    The grey image is filtered with the 3x3 kernel ``[[1,-2,1],[-2,4,-2],[1,-2,1]]``,
    which cancels planes and ramps (its norm is 6); the noise is
    ``sqrt(pi / 2) / 6`` times the mean absolute response over the pixels of
    ``mask`` (default: everywhere) whose Sobel gradient is below its 90th
    percentile there (edges left out, as Tai and Yang 2008).
    """
    g = _gray(rgb)
    k = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)
    r = np.abs(cv2.filter2D(g, cv2.CV_32F, k, borderType=cv2.BORDER_REPLICATE))[1:-1, 1:-1]
    grad = np.hypot(cv2.Sobel(g, cv2.CV_32F, 1, 0), cv2.Sobel(g, cv2.CV_32F, 0, 1))[1:-1, 1:-1]
    m = np.ones(r.shape, bool) if mask is None else np.asarray(mask, bool)[1:-1, 1:-1]
    if m.sum() < 16:
        return float("nan")
    m &= grad <= np.percentile(grad[m], 90)
    return float(np.sqrt(np.pi / 2) / 6.0 * r[m].mean())


def blockiness(rgb) -> float:
    """JPEG blocking: mean step across the strongest 8-px grid over the mean step elsewhere (1 = none).

    The grid phase is searched (a crop's origin need not lie on the
    compression grid); the figure is the mean of the horizontal and vertical
    ratios.
    """
    g = _gray(rgb)
    out = []
    for d in (np.abs(np.diff(g, axis=1)).mean(0), np.abs(np.diff(g, axis=0)).mean(1)):
        n = len(d) // 8 * 8
        if n < 16:
            return float("nan")
        ph = d[:n].reshape(-1, 8).mean(0)
        k = int(np.argmax(ph))
        out.append(ph[k] / max(np.delete(ph, k).mean(), 1e-9))
    return float(np.mean(out))


def colour_statistics(frame: Frame) -> dict:
    """Appearance figures compared between real and generated crops.

    Returns
    -------
    dict with
        ``L_mean``, ``L_std``, ``a_mean``, ``a_std``, ``b_mean``, ``b_std``
        (CIELAB of the whole crop, L in 0..100), ``tool_L`` and ``tool_chroma``
        (mean L and mean ``sqrt(a^2 + b^2)`` of the labelled pixels),
        ``bg_L``, ``bg_a``, ``bg_b`` (medians of the unlabelled pixels at
        least 3 px from the tool: board, table, wall), ``colourfulness``
        (:func:`colourfulness`), ``sharpness`` (:func:`sharpness`),
        ``noise`` (:func:`noise_sigma` on those background pixels) and
        ``blockiness`` (:func:`blockiness`).
    """
    rgb = np.ascontiguousarray(frame.rgb)
    lab = cv2.cvtColor(rgb.astype(np.float32) / np.float32(255.0), cv2.COLOR_RGB2Lab)
    labels = frame.labels if frame.labels is not None else np.zeros(frame.shape, np.uint8)
    tool = labels > 0
    bg = ~(cv2.dilate(tool.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0)
    L, a, b = lab[..., 0], lab[..., 1], lab[..., 2]
    chroma = np.hypot(a, b)
    nan = float("nan")
    return {
        "L_mean": float(L.mean()), "L_std": float(L.std()),
        "a_mean": float(a.mean()), "a_std": float(a.std()),
        "b_mean": float(b.mean()), "b_std": float(b.std()),
        "tool_L": float(L[tool].mean()) if tool.any() else nan,
        "tool_chroma": float(chroma[tool].mean()) if tool.any() else nan,
        "bg_L": float(np.median(L[bg])) if bg.any() else nan,
        "bg_a": float(np.median(a[bg])) if bg.any() else nan,
        "bg_b": float(np.median(b[bg])) if bg.any() else nan,
        "colourfulness": colourfulness(rgb),
        "sharpness": sharpness(rgb),
        "noise": noise_sigma(rgb, bg),
        "blockiness": blockiness(rgb),
    }


def height_mask(frame: Frame, threshold: float = 0.008):
    """Pixels whose depth lies more than ``threshold`` m in front of the board around the tool.

    A plane ``z = a u + b v + c`` is fitted (least squares, twice re-fitted
    without outliers) to the valid depth in a ring 5 to 20 px around the
    labelled pixels; pixels within 10 px of the labels that are nearer than
    that plane by ``threshold`` are returned. None when the ring has fewer
    than 30 valid pixels.
    """
    d = frame.depth
    lab = (frame.labels > 0).astype(np.uint8)
    ring = (cv2.dilate(lab, np.ones((41, 41), np.uint8)) > 0) & ~(cv2.dilate(lab, np.ones((11, 11), np.uint8)) > 0)
    ok = np.isfinite(d) & ring
    v, u = np.nonzero(ok)
    if len(v) < 30:
        return None
    A = np.c_[u, v, np.ones_like(u)].astype(np.float64)
    z = d[v, u].astype(np.float64)
    keep = np.ones(len(z), bool)
    for _ in range(3):
        c = np.linalg.lstsq(A[keep], z[keep], rcond=None)[0]
        r = z - A @ c
        keep = np.abs(r) < 3 * (1.5 * np.median(np.abs(r[keep])) + 1e-4)
    H, W = d.shape
    vv, uu = np.mgrid[:H, :W]
    plane = c[0] * uu + c[1] * vv + c[2]
    near = cv2.dilate(lab, np.ones((21, 21), np.uint8)) > 0
    with np.errstate(invalid="ignore"):
        return np.isfinite(d) & (plane - d > threshold) & near


def alignment_statistics(frame: Frame, max_shift: int = 3) -> dict:
    """Registration of depth against colour: the shift that best lays the depth silhouette on the labels.

    The tool's silhouette in depth (:func:`height_mask`) is shifted by every
    ``(du, dv)`` within ``max_shift`` px; the shift of best intersection over
    union with the labelled pixels (which follow the colour image) is the
    registration offset. The sign says where the depth image's content lies
    relative to the colour: ``reg_dv = 1`` is 1 px lower.

    Returns
    -------
    dict with
        ``reg_du``, ``reg_dv`` (px), ``reg_shift`` (their length),
        ``depth_iou`` (the best IoU; thin parts, less than 8 mm high, are
        not in the silhouette) and ``depth_area`` (silhouette pixels per
        labelled pixel: above 1 when near surfaces spread over the far
        side, as the real sensor's do). NaN when there is no board around
        the tool.
    """
    nan = {k: float("nan") for k in ALIGNMENT_KEYS}
    if frame.labels is None or not (frame.labels > 0).any():
        return nan
    fg = height_mask(frame)
    if fg is None or not fg.any():
        return nan
    lab = frame.labels > 0
    H, W = lab.shape
    R = int(max_shift)
    inner = np.zeros_like(lab)
    inner[R:H - R, R:W - R] = True
    best = (-1.0, 0, 0)
    f8 = fg.astype(np.uint8)
    for dv in range(-R, R + 1):
        for du in range(-R, R + 1):
            # move the silhouette back by (du, dv): where it lies if the depth content sits (du, dv) off
            M = np.float32([[1, 0, -du], [0, 1, -dv]])
            s = cv2.warpAffine(f8, M, (W, H), flags=cv2.INTER_NEAREST) > 0
            iou = ((s & lab) & inner).sum() / max(((s | lab) & inner).sum(), 1)
            if iou > best[0] + 1e-12:
                best = (float(iou), du, dv)
    iou, du, dv = best
    return {"reg_du": float(du), "reg_dv": float(dv), "reg_shift": float(np.hypot(du, dv)), "depth_iou": iou,
            "depth_area": float(fg.sum() / max(lab.sum(), 1))}


def frame_statistics(frame: Frame) -> dict:
    """:func:`depth_statistics`, :func:`colour_statistics` and :func:`alignment_statistics` of one crop."""
    return {**depth_statistics(frame), **colour_statistics(frame), **alignment_statistics(frame)}


def real_statistics(real_root, colour: bool = False) -> list[dict]:
    """Statistics of every real frame under ``real_root/tools``.

    ``colour`` False: :func:`depth_statistics` only; True: :func:`frame_statistics`.
    """
    out = []
    for p in sorted(glob.glob(str(Path(real_root) / "tools" / "*" / "*_rgb.jpg"))):
        f = read_frame(p)
        out.append({"tool": f.id.tool, **(frame_statistics(f) if colour else depth_statistics(f))})
    return out


def summarise(rows: list[dict], keys=None) -> dict:
    """``{key: (min, median, max)}`` over rows (NaNs ignored)."""
    keys = keys or [k for k in rows[0] if k != "tool"]
    out = {}
    for k in keys:
        v = np.array([r[k] for r in rows], float)
        v = v[np.isfinite(v)]
        out[k] = (float(v.min()), float(np.median(v)), float(v.max())) if v.size else (np.nan,) * 3
    return out


def generated_statistics(tools, seed: int = 0, views=(0, 1), size=(640, 480), n_views: int = 300,
                         randomize="default", colour: bool = False) -> list[dict]:
    """Statistics of object crops of generated turntable frames, as they are written.

    Each frame is rendered in memory (views ``views`` of ``n_views``), its
    RGB passed through JPEG at the frame's quality
    (:func:`~shmp.synthetic.generator.frame_sensor`) and its depth
    rounded to millimetres, like the files :func:`~shmp.synthetic.generate`
    writes, then cropped (:func:`object_crop`) and measured:
    :func:`depth_statistics`, or with ``colour`` :func:`frame_statistics`.
    """
    rows = []
    for t in tools:
        for v in views:
            f = render_tool_frame(t, v, n_views, seed, size, randomize=randomize)
            f.rgb = jpeg_roundtrip(f.rgb, frame_sensor(t, frame_number(v), seed, randomize).jpeg_quality)
            f.depth = (np.rint(f.depth * 1000.0) / 1000.0).astype(np.float32)
            c = object_crop(f)
            rows.append({"tool": t, **(frame_statistics(c) if colour else depth_statistics(c))})
    return rows


def _real_frames(real_root):
    for p in sorted(glob.glob(str(Path(real_root) / "tools" / "*" / "*_rgb.jpg"))):
        yield read_frame(p)


def _generated_frames(tools, seed, views, size, n_views, randomize):
    for t in tools:
        for v in views:
            f = render_tool_frame(t, v, n_views, seed, size, randomize=randomize)
            f.rgb = jpeg_roundtrip(f.rgb, frame_sensor(t, frame_number(v), seed, randomize).jpeg_quality)
            f.depth = (np.rint(f.depth * 1000.0) / 1000.0).astype(np.float32)
            yield object_crop(f)


_FORMATS = {"hole_fraction": "{:.3f}", "hole_fraction_tool": "{:.3f}", "z_min": "{:.3f}", "z_max": "{:.3f}",
            "z_median": "{:.3f}", "flat_noise_mm": "{:.2f}", "mm_levels": "{:.2f}", "tool_pixels": "{:.0f}",
            "part_pixels": "{:.0f}", "L_mean": "{:.1f}", "L_std": "{:.1f}", "a_mean": "{:.1f}", "a_std": "{:.1f}",
            "b_mean": "{:.1f}", "b_std": "{:.1f}", "tool_L": "{:.1f}", "tool_chroma": "{:.1f}", "bg_L": "{:.1f}",
            "bg_a": "{:.1f}", "bg_b": "{:.1f}", "colourfulness": "{:.1f}", "sharpness": "{:.0f}",
            "noise": "{:.2f}", "blockiness": "{:.2f}", "reg_du": "{:.0f}", "reg_dv": "{:.0f}",
            "reg_shift": "{:.1f}", "depth_iou": "{:.2f}", "depth_area": "{:.2f}"}


def main(argv=None) -> int:
    """Print the Markdown calibration table: real crops vs generated crops at each randomisation level."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--real", default=str(REAL_SAMPLE))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--views", type=int, default=3, help="turntable views per tool (of 3, 120 degrees apart)")
    ap.add_argument("--randomize", nargs="+", default=["none", "default"],
                    help="randomisation levels to measure (none: no randomisation)")
    ap.add_argument("--parts", action="store_true",
                    help="print the part geometry table (part_geometry, per category and affordance) instead")
    ap.add_argument("--write-ranges", default=None, metavar="JSON",
                    help="write the part ranges computed from the real frames by the rule of "
                         "shmp.synthetic.qa.parts.part_ranges_from_frames (for shmp generate --part-ranges)")
    a = ap.parse_args(argv)
    if a.write_ranges:
        pr = part_ranges_from_frames(_real_frames(a.real))
        atomic_write_bytes(a.write_ranges, (json.dumps(pr.to_dict(), indent=1, sort_keys=True) + "\n").encode())
        print(f"wrote the part ranges of {len(pr.frames)} frames to {a.write_ranges} (digest {pr.digest})")
        return 0
    if a.parts:
        frames = list(_real_frames(a.real))
        real = part_rows(frames)
        tools = [f.id.tool for f in frames]
        for lv in a.randomize:
            gen = part_rows(_generated_frames(tools, a.seed, tuple(range(a.views)), (640, 480), max(a.views, 3), lv))
            print(f"\npart geometry, real ({len(tools)} frames) vs generated ({lv}, {a.views} views each, "
                  f"seed {a.seed}, 640x480): medians\n")
            print(part_table(real, gen))
        return 0
    real = real_statistics(a.real, colour=True)
    tools = [r["tool"] for r in real]
    gens = {lv: generated_statistics(tools, a.seed, tuple(range(a.views)), (640, 480), max(a.views, 3), lv, True)
            for lv in a.randomize}
    print(f"real: {len(real)} frames from {a.real}; generated: {len(tools) * a.views} object crops per level "
          f"(same tools, {a.views} views each, seed {a.seed}, 640x480, after JPEG)\n")
    R = summarise(real)
    G = {lv: summarise(rows) for lv, rows in gens.items()}
    print("| figure | real min / median / max | " + " | ".join(f"generated ({lv})" for lv in gens) + " |")
    print("| --- | --- |" + " --- |" * len(gens))
    for k, f in _FORMATS.items():
        print(f"| {k} | " + " / ".join(f.format(x) for x in R[k]) + " | "
              + " | ".join(" / ".join(f.format(x) for x in G[lv][k]) for lv in gens) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
