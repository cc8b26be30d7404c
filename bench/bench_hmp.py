"""HMP encoding of one 640x480 frame: every raw kind, both paths, thesis and demo architectures.

Run: ``python bench/bench_hmp.py``.

The encoder's dictionaries are random unit atoms of the architecture's sizes (made
through ``HMPEncoder.from_state``): encoding cost depends on the shapes, not
on what the atoms learned. The raw maps come from a real 640x480 RGB capture
(``shmp/resources/samples_rgb``) with a synthetic depth (a tilted plane with a
bump), through :func:`shmp.geometry.raw_feature_maps`; superpixels are a
regular grid of about 300 cells (the thesis's average). Peak memory is the
tracemalloc peak of Python/numpy allocations during ``encode`` (the kernels'
per-thread block buffers, at most a few MB each, are not traced). The tiny
architecture row codes the same maps resized to 160x120. The budget
line compares with the whole S-HMP inference goal of 1 s per frame on 2 cores.
"""

from __future__ import annotations

import glob
import time
import tracemalloc
from pathlib import Path

import cv2
import numpy as np

from shmp.hmp import HMPEncoder, get_architecture
from shmp.hmp.state import STATE_FORMAT, STATE_VERSION

ROOT = Path(__file__).resolve().parents[1]
ALL = ("gray", "depth", "normal", "curvature")
EVERY = ("rgb", "gray", "depth", "normal", "curvature")


def _maps():
    rgb = cv2.imread(sorted(glob.glob(str(ROOT / "shmp/resources/samples_rgb/*.jpg")))[0])[:, :, ::-1].copy()
    H, W = rgb.shape[:2]
    y, x = np.mgrid[:H, :W].astype(np.float32)
    depth = 0.8 + 0.0004 * y - 0.05 * np.exp(-((x - 320) ** 2 + (y - 240) ** 2) / 5000.0)
    try:
        from shmp.geometry import raw_feature_maps
        from shmp.io import Frame, Intrinsics

        frame = Frame(rgb=rgb, depth=depth.astype(np.float32), intrinsics=Intrinsics.primesense(W, H))
        t = time.perf_counter()
        maps = raw_feature_maps(frame, EVERY)
        print(f"(raw_feature_maps for 5 kinds: {time.perf_counter() - t:.2f} s, not counted below)")
        return maps
    except Exception as e:  # geometry not available: plain stand-ins of the right shapes
        print(f"(raw_feature_maps unavailable: {e}; random stand-in maps)")
        rng = np.random.default_rng(0)
        ch = {"rgb": 3, "gray": 1, "depth": 1, "normal": 3, "curvature": 2}
        return {k: rng.random((H, W, c), dtype=np.float32) for k, c in ch.items()}


def _encoder(architecture, kinds, channels):
    cfg = get_architecture(architecture)
    rng = np.random.default_rng(0)
    arrays = {}
    for k in kinds:
        n_in = channels[k] * cfg.layer1.patch_size ** 2
        for li, L in enumerate(cfg.layers()):
            K = L.atoms_for(channels[k]) if li == 0 else L.n_atoms
            D = rng.standard_normal((K, n_in)).astype(np.float32)
            arrays[f"D/{k}/L{li + 1}"] = D / np.linalg.norm(D, axis=1, keepdims=True)
            nxt = cfg.layers()[li + 1].patch_size ** 2 if li + 1 < cfg.n_layers else 0
            n_in = K * nxt
    meta = {"format": STATE_FORMAT, "version": STATE_VERSION, "config": cfg.to_dict(),
            "kinds": list(kinds), "channels": {k: channels[k] for k in kinds},
            "params": {"preset": architecture}}
    return HMPEncoder.from_state(arrays, meta)


def main():
    maps = _maps()
    H, W = maps["gray"].shape[:2]
    channels = {k: v.shape[2] for k, v in maps.items()}
    seg = ((np.arange(H)[:, None] * 15 // H) * 20 + (np.arange(W)[None, :] * 20 // W)).astype(np.int64)
    print(f"\nframe {W}x{H}, {seg.max() + 1} superpixels\n")
    print("| architecture | kinds | features | encode time (s) | CPU time, both cores (s) | peak memory (MB) "
          "| share of 1 s/frame |")
    print("|---|---|---:|---:|---:|---:|---:|")
    small = {k: np.ascontiguousarray(cv2.resize(v, (160, 120), interpolation=cv2.INTER_AREA).reshape(120, 160, -1))
             for k, v in maps.items()}
    seg_small = ((np.arange(120)[:, None] * 15 // 120) * 20 + (np.arange(160)[None, :] * 20 // 160)).astype(np.int64)
    cases = [("tiny", "160x120", small, seg_small)] + [(p, f"{W}x{H}", maps, seg) for p in ("demo", "thesis")]
    for arch, size, mp, sg in cases:
        for kinds in (ALL, EVERY):
            enc = _encoder(arch, kinds, channels)
            enc.encode({k: v[:64, :64] for k, v in mp.items()}, sg[:64, :64])  # compile
            enc.encode(mp, sg)  # warm up
            tracemalloc.start()
            t, c = time.perf_counter(), time.process_time()
            X = enc.encode(mp, sg)
            dt, cpu = time.perf_counter() - t, time.process_time() - c
            peak = tracemalloc.get_traced_memory()[1] / 2**20
            tracemalloc.stop()
            name = "All (gray, depth, normal, curvature)" if kinds == ALL else "every kind (5)"
            print(f"| {arch} ({size}) | {name} | {X.shape[1]:,} | {dt:.3f} | {cpu:.3f} | {peak:.0f} | {dt:.0%} |")
    print("\nS-HMP inference also runs geometry, SLIC, the SVM and the CRF; a 1 s/frame total "
          "leaves this stage roughly 0.5 s.")


if __name__ == "__main__":
    main()
