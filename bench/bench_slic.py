"""RGB-D SLIC (eq. 2.1) against skimage SLIC: part-boundary quality and time per frame.

Quality on frames with ground-truth parts (connected regions of the
affordance label map): boundary recall (share of true part-boundary pixels
within 2 px of a segment boundary, higher is better) and under-segmentation
error (Neubert & Protzel: leak of segments across true parts, lower is
better), for

* ``rgbd_slic``: shmp.superpixels.rgbd_slic, alpha = 1, beta = 0.05, gamma = 0.125;
* ``skimage rgb``: skimage.segmentation.slic on RGB (Lab, compactness 10);
* ``rgbd_slic alpha=10``: the same with colour weighed ten times less;
* ``skimage 9ch``: skimage.segmentation.slic on the 9-channel stack
  (xyz / beta, Lab / alpha, n / gamma; missing values filled from the
  nearest pixel) with compactness ``1 / (max - min)`` of the stack, which
  undoes skimage's rescaling of the image to [0, 1] so that feature
  distances weigh as in eq. 2.1 (skimage adds its image-plane term
  ``(d_xy / S)^2`` on top);

all with ``n_segments = 300`` per 640x480 frame (scaled by area for the real
crops). Frames: synthetic frames from ``shmp.data.synthetic.sample_frame``
when the generator is installed, and the 16 real labelled samples.

Time: one 640x480 frame, rgbd_slic (colour conversion included, points and
normals given) against skimage SLIC on the same 9-channel stack, in the same
run. Goal: at most 40 ms for rgbd_slic on 2 cores.

Usage: ``python bench/bench_slic.py [--frames N] [--figures]``; ``--figures``
also writes ``docs/img/slic_real.png`` and ``docs/img/slic_synthetic.png``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numba
import numpy as np
from scipy import ndimage
from skimage.segmentation import slic

from shmp import geometry as g
from shmp.color import rgb_to_lab
from shmp.data.io import read_frame
from shmp.superpixels import rgbd_slic

REPO = Path(__file__).resolve().parents[1]
SYNTH_TOOLS = ("mug_03", "knife_02", "spoon_03", "hammer_02", "turner_01", "ladle_03", "scissors_01",
               "trowel_01", "shovel_01", "cup_01", "bowl_01", "pot_02")
ALPHA, BETA, GAMMA = 1.0, 0.05, 0.125


def synthetic_frames(n):
    try:
        from shmp.data.synthetic import sample_frame
    except ImportError:
        return []
    return [sample_frame(t, seed=0, view=3 * i) for i, t in enumerate(SYNTH_TOOLS[:n])]


def real_frames():
    root = REPO / "shmp" / "data" / "real_sample" / "tools"
    return [read_frame(p) for p in sorted(root.glob("*/*_rgb.jpg"))]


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


def segmentations(frame, points, normals):
    h, w = frame.shape
    n_seg = max(20, int(round(300 * h * w / (640 * 480))))
    out = {"rgbd_slic": rgbd_slic(frame.rgb, points, normals, n_segments=n_seg,
                                  alpha=ALPHA, beta=BETA, gamma=GAMMA)}
    out["rgbd_slic alpha=10"] = rgbd_slic(frame.rgb, points, normals, n_segments=n_seg,
                                          alpha=10.0, beta=BETA, gamma=GAMMA)
    out["skimage rgb"] = slic(frame.rgb, n_segments=n_seg, compactness=10, start_label=0)
    out["skimage 9ch"] = slic_9ch(nine_channel(frame, points, normals), n_seg)
    return out


def slic_9ch(stack, n_seg):
    return slic(stack, n_segments=n_seg, compactness=1.0 / float(np.ptp(stack)), channel_axis=-1,
                convert2lab=False, start_label=0)


def quality(frames, title):
    rows = {}
    for fr in frames:
        p, n = geometry_of(fr)
        gt = gt_parts(fr)
        for name, seg in segmentations(fr, p, n).items():
            r = rows.setdefault(name, {"br": [], "use": [], "k": []})
            r["br"].append(boundary_recall(seg, gt))
            r["use"].append(undersegmentation_error(seg, gt))
            r["k"].append(seg.max() + 1)
    print(f"\n### Part-boundary quality: {title} ({len(frames)} frames)\n")
    print("| method | boundary recall (2 px) | under-segmentation error | segments (mean) |")
    print("| --- | ---: | ---: | ---: |")
    for name, r in rows.items():
        print(f"| {name} | {np.nanmean(r['br']):.3f} | {np.mean(r['use']):.3f} | {np.mean(r['k']):.0f} |")


def timing(frame, repeats=5):
    p, n = geometry_of(frame)
    stack = nine_channel(frame, p, n)
    rgbd_slic(frame.rgb, p, n)  # compile / warm
    t_ours = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        rgbd_slic(frame.rgb, p, n)
        t_ours.append(time.perf_counter() - t0)
    t_one = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        rgbd_slic(frame.rgb, p, n, n_threads=1)
        t_one.append(time.perf_counter() - t0)
    t_five = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        rgbd_slic(frame.rgb, p, n, n_iter=5)
        t_five.append(time.perf_counter() - t0)
    t_sk = []
    for _ in range(max(2, repeats // 2)):
        t0 = time.perf_counter()
        slic_9ch(stack, 300)
        t_sk.append(time.perf_counter() - t0)
    t_rgb = []
    for _ in range(max(2, repeats // 2)):
        t0 = time.perf_counter()
        slic(frame.rgb, n_segments=300, compactness=10, start_label=0)
        t_rgb.append(time.perf_counter() - t0)
    ours, sk = min(t_ours), min(t_sk)
    print(f"\n### Time per 640x480 frame (min of runs; numba threads: {numba.get_num_threads()}, "
          f"{os.cpu_count()} logical cores, load average {os.getloadavg()[0]:.2f})\n")
    print("| method | ms | ratio to skimage 9ch |")
    print("| --- | ---: | ---: |")
    print(f"| rgbd_slic ({numba.get_num_threads()} threads) | {ours * 1e3:.1f} | {ours / sk:.3f} |")
    print(f"| rgbd_slic (1 thread) | {min(t_one) * 1e3:.1f} | {min(t_one) / sk:.3f} |")
    print(f"| rgbd_slic (n_iter=5, {numba.get_num_threads()} threads) | {min(t_five) * 1e3:.1f} | "
          f"{min(t_five) / sk:.3f} |")
    print(f"| skimage slic, 9-channel stack | {sk * 1e3:.1f} | 1.000 |")
    print(f"| skimage slic, RGB | {min(t_rgb) * 1e3:.1f} | {min(t_rgb) / sk:.3f} |")
    print(f"\ngoal: rgbd_slic <= 40 ms on 2 cores -> {'met' if ours <= 0.040 else 'not met'} "
          f"({ours * 1e3:.1f} ms)")


def figure(frames, path, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from skimage.segmentation import mark_boundaries

    fig, axes = plt.subplots(len(frames), 4, figsize=(16, 3.8 * len(frames)), squeeze=False)
    for row, fr in zip(axes, frames):
        p, n = geometry_of(fr)
        segs = segmentations(fr, p, n)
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
    ap.add_argument("--figures", action="store_true", help="write docs/img/slic_{real,synthetic}.png")
    a = ap.parse_args(argv)
    synth = synthetic_frames(a.frames)
    real = real_frames()
    if synth:
        quality(synth, "synthetic frames (shmp.data.synthetic.sample_frame, seed 0)")
    quality(real, "real UMD samples (square crops)")
    if synth:
        big = synth[0]
    else:  # fall back: a real crop resized to 640x480
        import cv2

        from shmp.data.frame import Frame, Intrinsics

        fr = real[0]
        big = Frame(cv2.resize(fr.rgb, (640, 480)), cv2.resize(fr.depth, (640, 480), interpolation=cv2.INTER_NEAREST),
                    Intrinsics.primesense())
    timing(big)
    if a.figures:
        by_tool = {fr.id.tool: fr for fr in real}
        figure([by_tool[t] for t in ("mug_03", "trowel_01", "hammer_02") if t in by_tool],
               REPO / "docs" / "img" / "slic_real.png", "Real UMD samples")
        if synth:
            figure(synth[:2], REPO / "docs" / "img" / "slic_synthetic.png", "Synthetic frames")


if __name__ == "__main__":
    main()
