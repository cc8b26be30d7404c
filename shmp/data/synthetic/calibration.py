"""Depth statistics for calibrating the synthetic sensor against real Primesense frames.

The same measurements run on the real samples and on generated frames; the
real samples are square crops around the tool, so generated frames are
measured on the same kind of crop (:func:`object_crop`). Run
``python -m shmp.data.synthetic.calibration`` to print the table of
``docs/synthetic_calibration.md``.
"""

from __future__ import annotations

import argparse
import glob
from importlib import resources
from pathlib import Path

import cv2
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from shmp.data.frame import Frame
from shmp.data.io import read_frame
from shmp.data.synthetic.generator import render_tool_frame
from shmp.errors import FrameError

__all__ = ["object_crop", "flat_noise_mm", "depth_statistics", "summarise", "real_statistics",
           "generated_statistics", "main"]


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


def real_statistics(real_root) -> list[dict]:
    """:func:`depth_statistics` of every real frame under ``real_root/tools``."""
    out = []
    for p in sorted(glob.glob(str(Path(real_root) / "tools" / "*" / "*_rgb.jpg"))):
        f = read_frame(p)
        out.append({"tool": f.id.tool, **depth_statistics(f)})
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


def generated_statistics(tools, seed: int = 0, views=(0, 1), size=(640, 480)) -> list[dict]:
    """:func:`depth_statistics` of object crops of generated turntable frames."""
    rows = []
    for t in tools:
        for v in views:
            f = render_tool_frame(t, v, 300, seed, size)
            rows.append({"tool": t, **depth_statistics(object_crop(f))})
    return rows


def main(argv=None) -> int:
    """Print the Markdown calibration table (real samples vs generated crops)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--real", default=str(resources.files("shmp.data").joinpath("real_sample")))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--views", type=int, default=3)
    a = ap.parse_args(argv)
    real = real_statistics(a.real)
    gen = generated_statistics([r["tool"] for r in real], a.seed, tuple(range(a.views)))
    R, G = summarise(real), summarise(gen)
    print(f"real: {len(real)} frames from {a.real}; generated: {len(gen)} object crops "
          f"(same tools, {a.views} views each, seed {a.seed}, 640x480)\n")
    print("| figure | real min / median / max | generated min / median / max |")
    print("| --- | --- | --- |")
    fmt = {"hole_fraction": "{:.3f}", "hole_fraction_tool": "{:.3f}", "z_min": "{:.3f}", "z_max": "{:.3f}",
           "z_median": "{:.3f}", "flat_noise_mm": "{:.2f}", "mm_levels": "{:.2f}", "tool_pixels": "{:.0f}",
           "part_pixels": "{:.0f}"}
    for k, f in fmt.items():
        print(f"| {k} | " + " / ".join(f.format(x) for x in R[k]) + " | " + " / ".join(f.format(x) for x in G[k]) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
