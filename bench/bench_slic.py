"""RGB-D SLIC (eq. 2.1) against skimage SLIC: colour noise, part-boundary quality, time per frame.

1. Colour noise: segment count on a 640x480 plane-and-sphere scene (one
   grey, so only depth and normals have edges) with Gaussian colour noise of
   sigma 0 / 2 / 4 / 8 (uint8), ``n_segments = 300``, and the purity of the
   segments against the sphere's outline.
2. Quality on frames with ground-truth parts (connected regions of the
   affordance label map, background included): boundary recall (share of
   label-edge pixels within 2 px of a segment boundary, higher is better),
   under-segmentation error (Neubert & Protzel: leak of segments across true
   parts, lower is better) and the segment count over the requested one,
   on the 47 labelled real frames of ``shmp/resources/real_sample`` (read by
   :class:`shmp.io.UMDDataset`, ``n_segments`` scaled by area as the model
   does, :func:`shmp.superpixels.segments_for_shape`) and, when the
   generator is installed, synthetic frames. Methods:

   * ``rgbd_slic``: shmp.superpixels.rgbd_slic with its defaults (alpha = 1,
     beta = 0.05, gamma = 0.125, colour smoothed with sigma = 2 px);
   * ``rgbd_slic sigma=0``: the same on the raw colour (no smoothing);
   * ``skimage rgb``: skimage.segmentation.slic on RGB (Lab, compactness 10);
   * ``skimage 9ch``: skimage.segmentation.slic on the 9-channel stack
     (xyz / beta, Lab / alpha, n / gamma; missing values filled from the
     nearest pixel) with compactness ``1 / (max - min)`` of the stack, which
     undoes skimage's rescaling of the image to [0, 1] so that feature
     distances weigh as in eq. 2.1 (skimage adds its image-plane term
     ``(d_xy / S)^2`` on top), skimage's default ``sigma = 0`` (no smoothing).

3. Time: one 640x480 frame, rgbd_slic (colour conversion included, points
   and normals given: their computation is shared with the features; also
   with the CIELAB given, as the model passes it) against
   skimage SLIC on the same 9-channel stack, interleaved in the same run;
   ms per frame (the minimum over the repeats) and the ratio. Goal: at most
   40 ms for rgbd_slic on 2 cores. On a machine shared with other busy
   processes, run it with ``OMP_WAIT_POLICY=passive``: OpenMP threads that
   spin at the end of each parallel loop take the core from the thread
   they wait for (rgbd_slic 118 ms instead of 43 ms at a load of 4.5 on 2
   cores).

Usage: ``python bench/bench_slic.py [--frames N] [--repeats R] [--figures]``;
``--figures`` also writes ``docs/img/slic_real.png`` and
``docs/img/slic_synthetic.png``.
"""

from __future__ import annotations

import argparse
import os
import time
import warnings
from pathlib import Path

import numba
import numpy as np
from scipy import ndimage
from skimage.segmentation import slic

from shmp import geometry as g
from shmp.geometry.color import rgb_to_lab
from shmp.io import UMDDataset
from shmp.resources import REAL_SAMPLE
from shmp.superpixels import rgbd_slic, segments_for_shape
from shmp.synthetic.analytic import plane_and_sphere

REPO = Path(__file__).resolve().parents[1]
SYNTH_TOOLS = ("mug_03", "knife_02", "spoon_03", "hammer_02", "turner_01", "ladle_03", "scissors_01",
               "trowel_01", "shovel_01", "cup_01", "bowl_01", "pot_02")
ALPHA, BETA, GAMMA = 1.0, 0.05, 0.125
NOISE = (0, 2, 4, 8)


def synthetic_frames(n):
    try:
        from shmp.synthetic import sample_frame
    except ImportError:
        return []
    return [sample_frame(t, seed=0, view=3 * i) for i, t in enumerate(SYNTH_TOOLS[:n])]


def real_frames():
    """The 47 labelled real frames, as the pipeline reads them (crop intrinsics from ``frames.csv``)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # crops without a known origin: principal point at the centre
        ds = UMDDataset(REAL_SAMPLE, frames="all", include_clutter=False)
        return [fr for fr in ds if fr.labels is not None]


def geometry_of(frame):
    filled, _ = g.clean_depth(frame.depth)
    points = g.backproject(filled, frame.intrinsics)
    normals = g.surface_normals(points)
    return points, normals


def nine_channel(frame, points, normals):
    """(xyz / beta, Lab / alpha, n / gamma), NaN filled from the nearest valid pixel."""
    stack = np.concatenate([points / BETA, rgb_to_lab(frame.rgb) / ALPHA, normals / GAMMA], axis=2)
    bad = ~np.all(np.isfinite(stack), axis=2)
    if bad.any() and not bad.all():
        idx = ndimage.distance_transform_edt(bad, return_distances=False, return_indices=True)
        stack = stack[idx[0], idx[1]]
    return np.nan_to_num(stack).astype(np.float64)


def boundaries(labels):
    b = np.zeros(labels.shape, bool)
    b[:, 1:] |= labels[:, 1:] != labels[:, :-1]
    b[:, :-1] |= labels[:, 1:] != labels[:, :-1]
    b[1:, :] |= labels[1:, :] != labels[:-1, :]
    b[:-1, :] |= labels[1:, :] != labels[:-1, :]
    return b


def boundary_recall(seg, gt, tol=2):
    gb = boundaries(gt)
    if not gb.any():
        return np.nan
    near = ndimage.binary_dilation(boundaries(seg), iterations=tol)
    return float(np.mean(near[gb]))


def undersegmentation_error(seg, gt):
    """Neubert & Protzel (2012): sum over parts and overlapping segments of min(in, out) / N."""
    n_s = seg.max() + 1
    n_g = gt.max() + 1
    joint = np.bincount(gt.ravel() * n_s + seg.ravel(), minlength=n_g * n_s).reshape(n_g, n_s)
    size = joint.sum(axis=0)
    return float(np.sum(np.minimum(joint, size[None, :] - joint)) / seg.size)


def gt_parts(frame):
    """Connected regions of equal affordance label (background included)."""
    parts = np.zeros(frame.labels.shape, np.int64)
    nxt = 0
    for lab in np.unique(frame.labels):
        cc, n = ndimage.label(frame.labels == lab)
        parts[cc > 0] = cc[cc > 0] + nxt - 1
        nxt += n
    return parts


def segmentations(frame, points, normals, n_seg=None):
    n_seg = segments_for_shape(frame.shape) if n_seg is None else n_seg
    kw = {"n_segments": n_seg, "alpha": ALPHA, "beta": BETA, "gamma": GAMMA, "intrinsics": frame.intrinsics}
    return {"rgbd_slic": rgbd_slic(frame.rgb, points, normals, **kw),
            "rgbd_slic sigma=0": rgbd_slic(frame.rgb, points, normals, sigma=0.0, **kw),
            "skimage rgb": slic(frame.rgb, n_segments=n_seg, compactness=10, start_label=0),
            "skimage 9ch": slic_9ch(nine_channel(frame, points, normals), n_seg)}, n_seg


def slic_9ch(stack, n_seg, sigma=0.0):
    return slic(stack, n_segments=n_seg, compactness=1.0 / float(np.ptp(stack)), channel_axis=-1,
                convert2lab=False, start_label=0, sigma=sigma)


def noise_table():
    print("\n### Colour noise: 640x480 plane and sphere, n_segments = 300\n")
    print("segments (purity against the sphere's outline)\n")
    rows = {}
    for noise in NOISE:
        fr = plane_and_sphere(noise)
        p, n = geometry_of(fr)
        segs, _ = segmentations(fr, p, n, 300)
        for name, seg in segs.items():
            sizes = np.bincount(seg.ravel())
            inside = np.bincount(seg.ravel(), fr.labels.ravel().astype(float)) / np.maximum(sizes, 1)
            pur = np.average(np.maximum(inside, 1 - inside), weights=sizes)
            rows.setdefault(name, []).append(f"{seg.max() + 1} ({pur:.3f})")
    print("| method | " + " | ".join(f"noise sigma {s}" for s in NOISE) + " |")
    print("| --- |" + " ---: |" * len(NOISE))
    for name, cells in rows.items():
        print(f"| {name} | " + " | ".join(cells) + " |")


def quality(frames, title):
    rows = {}
    for fr in frames:
        p, n = geometry_of(fr)
        gt = gt_parts(fr)
        segs, n_seg = segmentations(fr, p, n)
        for name, seg in segs.items():
            r = rows.setdefault(name, {"br": [], "use": [], "k": []})
            r["br"].append(boundary_recall(seg, fr.labels))
            r["use"].append(undersegmentation_error(seg, gt))
            r["k"].append((seg.max() + 1) / n_seg)
    print(f"\n### Part-boundary quality: {title} ({len(frames)} frames)\n")
    print("| method | boundary recall (2 px) | under-segmentation error | segments / n_segments |")
    print("| --- | ---: | ---: | ---: |")
    for name, r in rows.items():
        print(f"| {name} | {np.nanmean(r['br']):.3f} | {np.mean(r['use']):.3f} | {np.mean(r['k']):.2f} |")


def timing(frame, repeats=7, what=None):
    """Interleaved repeats (every method once per round), minimum per method."""
    p, n = geometry_of(frame)
    stack = nine_channel(frame, p, n)
    lab = rgb_to_lab(frame.rgb)
    k = frame.intrinsics
    nt = numba.get_num_threads()
    runs = {
        f"rgbd_slic ({nt} threads)": lambda: rgbd_slic(frame.rgb, p, n, intrinsics=k),
        "rgbd_slic (1 thread)": lambda: rgbd_slic(frame.rgb, p, n, intrinsics=k, n_threads=1),
        f"rgbd_slic, CIELAB given ({nt} threads; the model's path)": lambda: rgbd_slic(frame.rgb, p, n, intrinsics=k,
                                                                                      lab=lab),
        f"rgbd_slic sigma=0 ({nt} threads)": lambda: rgbd_slic(frame.rgb, p, n, intrinsics=k, sigma=0.0),
        f"rgbd_slic n_iter=5 ({nt} threads)": lambda: rgbd_slic(frame.rgb, p, n, intrinsics=k, n_iter=5),
        "skimage slic, 9-channel stack": lambda: slic_9ch(stack, 300),
        "skimage slic, RGB": lambda: slic(frame.rgb, n_segments=300, compactness=10, start_label=0),
    }
    times = {name: [] for name in runs}
    for f in runs.values():  # compile / warm
        f()
    for _ in range(repeats):
        for name, f in runs.items():
            t0 = time.perf_counter()
            f()
            times[name].append(time.perf_counter() - t0)
    best = {name: min(t) for name, t in times.items()}
    ours, sk = best[f"rgbd_slic ({nt} threads)"], best["skimage slic, 9-channel stack"]
    print(f"\n### Time per 640x480 frame ({what or frame.name}; min of {repeats} interleaved runs; numba threads: {nt}, "
          f"threading layer {numba.threading_layer()}, OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', 'unset')}, "
          f"{os.cpu_count()} logical cores, load average {os.getloadavg()[0]:.2f})\n")
    print("| method | ms/frame | ratio to skimage 9ch |")
    print("| --- | ---: | ---: |")
    for name, t in best.items():
        print(f"| {name} | {t * 1e3:.1f} | {t / sk:.3f} |")
    print(f"\nrgbd_slic {ours * 1e3:.1f} ms/frame, skimage 9ch {sk * 1e3:.1f} ms/frame: "
          f"{sk / ours:.1f}x faster (ratio {ours / sk:.3f})")
    print(f"goal: rgbd_slic <= 40 ms on 2 cores -> {'met' if ours <= 0.040 else 'not met'} ({ours * 1e3:.1f} ms)")


def figure(frames, path, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from skimage.segmentation import mark_boundaries

    fig, axes = plt.subplots(len(frames), 4, figsize=(16, 3.8 * len(frames)), squeeze=False)
    for row, fr in zip(axes, frames):
        p, n = geometry_of(fr)
        segs, _ = segmentations(fr, p, n)
        for ax, (name, seg) in zip(row, segs.items()):
            ax.imshow(mark_boundaries(fr.rgb, seg, color=(1, 1, 0)))
            part_b = boundaries(gt_parts(fr))
            ov = np.zeros(fr.shape + (4,))
            ov[part_b] = (1, 0, 0, 0.8)
            ax.imshow(ov)
            ax.set_title(f"{fr.name}: {name} ({seg.max() + 1} segments)", fontsize=9)
            ax.axis("off")
    fig.suptitle(f"{title}: segment boundaries (yellow), ground-truth part boundaries (red)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    print(f"wrote {path}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=8, help="synthetic frames for the quality table")
    ap.add_argument("--repeats", type=int, default=7, help="timing rounds")
    ap.add_argument("--figures", action="store_true", help="write docs/img/slic_{real,synthetic}.png")
    a = ap.parse_args(argv)
    noise_table()
    real = real_frames()
    quality(real, "real UMD samples (square crops, label edges)")
    synth = synthetic_frames(a.frames)
    if synth:
        quality(synth, "synthetic frames (shmp.synthetic.sample_frame, seed 0)")
    if synth:
        timing(synth[0], a.repeats, f"synthetic {SYNTH_TOOLS[0]}")
    else:
        timing(plane_and_sphere(4), a.repeats, "plane and sphere, colour noise sigma 4")
    if a.figures:
        by_tool = {fr.id.tool: fr for fr in real}
        figure([by_tool[t] for t in ("mug_03", "trowel_01", "hammer_02") if t in by_tool],
               REPO / "docs" / "img" / "slic_real.png", "Real UMD samples")
        if synth:
            figure(synth[:2], REPO / "docs" / "img" / "slic_synthetic.png", "Synthetic frames")


if __name__ == "__main__":
    main()
