"""Geometry stage per 640x480 frame: numba kernels against their numpy twins.

Times (min of runs) of depth clean-up, back-projection, normals (gated PCA
and box covariance filtering), principal curvatures (fast Weingarten fit and
the accurate quadric fit), the nearest-pixel fill and raw feature maps on
one synthetic frame (``shmp.synthetic.sample_frame``; a real crop
resized to 640x480 when the generator is absent), with the numpy twins of
the kernels as the peers measured in the same run (the curvature twin, a
per-pixel Python loop, is timed on a 64x64 crop and scaled by area).

Usage: ``python bench/bench_geometry.py``
"""

from __future__ import annotations

import time
from pathlib import Path

import numba
import numpy as np

from shmp import geometry as g
from shmp.geometry import _curvature_kernels as ck
from shmp.geometry import _depth_kernels as dk
from shmp.geometry import _normal_kernels as nk
from shmp.geometry import _quadric_kernels as qk
from shmp.geometry.normals import _box_moments
from shmp.io.frame import Frame, Intrinsics
from shmp.io.umd import read_frame

REPO = Path(__file__).resolve().parents[1]


def frame640():
    try:
        from shmp.synthetic import sample_frame

        return sample_frame("mug_03", seed=0)
    except ImportError:
        import cv2

        fr = read_frame(sorted((REPO / "shmp/resources/real_sample/tools/mug_03").glob("*_rgb.jpg"))[0])
        return Frame(cv2.resize(fr.rgb, (640, 480)),
                     cv2.resize(fr.depth, (640, 480), interpolation=cv2.INTER_NEAREST), Intrinsics.primesense())


def best(f, repeats=3):
    f()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return min(ts)


def _per_frame(fr):
    filled, _ = g.clean_depth(fr.depth)
    p = g.backproject(filled, fr.intrinsics)
    n = g.surface_normals(p)
    return g.raw_feature_maps(fr, points=p, normals=n)


def main():
    fr = frame640()
    filled, _ = g.clean_depth(fr.depth)
    p = g.backproject(filled, fr.intrinsics)
    n = g.surface_normals(p)
    crop = (slice(200, 264), slice(280, 344))
    pc, nc = np.ascontiguousarray(p[crop]), np.ascontiguousarray(n[crop])
    area = p.shape[0] * p.shape[1] / (64 * 64)
    rows = [
        ("clean_depth (fill + smooth)", best(lambda: g.clean_depth(fr.depth)),
         best(lambda: dk.smooth_depth_np(dk.fill_holes_np(fr.depth, 8, 0.02), 2, 1.0, 0.02), 1)),
        ("backproject", best(lambda: g.backproject(filled, fr.intrinsics)), None),
        ("surface_normals pca 11x11", best(lambda: g.surface_normals(p)),
         best(lambda: nk.normals_pca_np(p, 5, 0.01, 3), 1)),
        ("surface_normals box 11x11", best(lambda: g.surface_normals(p, method="box")),
         best(lambda: nk.normals_from_moments_np(*_box_moments(p, 11), p, 3), 1)),
        ("principal_curvatures 11x11 weingarten (default)", best(lambda: g.principal_curvatures(p, n), 2),
         best(lambda: ck.curvatures_weingarten_np(p, n, 5, 0.01, 6, 2), 1)),
        ("principal_curvatures 11x11 weingarten step=1", best(lambda: g.principal_curvatures(p, n, step=1), 2),
         best(lambda: ck.curvatures_weingarten_np(p, n, 5, 0.01, 6, 1), 1)),
        ("principal_curvatures 11x11 quadric", best(lambda: g.principal_curvatures(p, n, method="quadric"), 1),
         area * best(lambda: qk.curvatures_quadric_np(pc, nc, 5, 0.01, 6), 1)),
        ("nearest-pixel fill index (EDT)", best(lambda: dk.nearest_valid_nb(np.isfinite(n[..., 0]))),
         best(lambda: dk.nearest_valid_np(np.isfinite(n[..., 0])), 1)),
        ("raw_feature_maps (all 5 kinds, from the frame)", best(lambda: g.raw_feature_maps(fr), 1), None),
        ("raw_feature_maps (all 5 kinds, points + normals given)",
         best(lambda: g.raw_feature_maps(fr, points=p, normals=n), 2), None),
        ("geometry per frame: clean + backproject + normals + raw maps (given)",
         best(lambda: _per_frame(fr), 2), None),
    ]
    import os

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"frame {fr.name} 640x480, numba threads {numba.get_num_threads()}, load average {load:.2f}\n")
    print("| stage | shmp ms | numpy twin ms | speed-up |")
    print("| --- | ---: | ---: | ---: |")
    for name, ours, twin in rows:
        t = "" if twin is None else f"{twin * 1e3:.0f}"
        r = "" if twin is None else f"{twin / ours:.1f}x"
        print(f"| {name} | {ours * 1e3:.1f} | {t} | {r} |")


if __name__ == "__main__":
    main()
