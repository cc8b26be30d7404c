"""SRF (thesis section 3.4): training time and peak memory, inference time per 640x480 frame.

Goal: <= 0.3 s per 640x480 frame on 2 cores (the thesis: 0.1 s on 16
cores, feature extraction included). Trains :class:`shmp.srf.SRFDetector`
(K = 8 trees, depth <= 64, N = 16) on synthetic 640x480 frames
(``shmp.synthetic.sample_frame``), reports the training time and its
peak memory (numpy allocations by ``tracemalloc``, and the process's peak
RSS), then times ``predict_proba`` on held-out frames stage by stage: the
shared raw feature maps (:func:`shmp.geometry.raw_feature_maps`), the SRF's
channels and cells, and the forest. Peer measured in the same run: the same
forest in ``per_affordance`` mode (7 forests of K trees, the thesis's layout).

    python bench/bench_srf.py [--train N] [--frames N] [--trees K] [--jobs J]
"""

from __future__ import annotations

import argparse
import os
import resource
import time
import tracemalloc

os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(os.path.dirname(__file__), "..", ".cache", "numba"))


def _fit(model, frames):
    tracemalloc.start()
    t0 = time.perf_counter()
    model.fit(frames)
    dt = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return dt, peak


def _time_predict(model, frames, repeat=2):
    from shmp.geometry import raw_feature_maps
    from shmp.srf.features import channel_maps, grid_means, pool_cells

    stages = {"raw feature maps": [], "SRF channels + cells": [], "forest": [], "total predict_proba": []}
    for f in frames:
        for _ in range(repeat):
            t0 = time.perf_counter()
            maps = raw_feature_maps(f, kinds=model.kinds_)
            t1 = time.perf_counter()
            n = model.patch_size // model.shrink
            pooled = pool_cells(channel_maps(maps, model.kinds_, model.patch_size), model.shrink, n)
            grid = grid_means(pooled, n // model.grid)
            shape = (-(-f.shape[0] // model.shrink), -(-f.shape[1] // model.shrink))
            t2 = time.perf_counter()
            model._proba_from_cells(pooled, grid, shape, f.shape)
            t3 = time.perf_counter()
            model.predict_proba(f)
            t4 = time.perf_counter()
            for k, v in zip(stages, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                stages[k].append(v)
    return {k: min(v) for k, v in stages.items()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", type=int, default=8, help="training frames (640x480)")
    ap.add_argument("--frames", type=int, default=2, help="test frames timed")
    ap.add_argument("--trees", type=int, default=8)
    ap.add_argument("--jobs", type=int, default=2, help="threads (training) and numba threads (inference)")
    ap.add_argument("--no-peer", action="store_true", help="skip the per_affordance forest")
    args = ap.parse_args(argv)

    from shmp.srf import SRFDetector
    from shmp.synthetic import sample_frame

    tools = ["mug_03", "knife_02", "spoon_03", "hammer_02", "turner_01", "scoop_02", "shovel_01", "bowl_01"]
    size = (640, 480)
    train = [sample_frame(tools[i % len(tools)], seed=0, size=size, view=i) for i in range(args.train)]
    test = [sample_frame(tools[i % len(tools)], seed=1, size=size, view=50 + i) for i in range(args.frames)]
    # compile the kernels outside the timings
    SRFDetector(n_trees=1, max_depth=2, patches_per_frame=64, n_jobs=args.jobs).fit(train[:1]).predict_proba(test[0])

    modes = ["multilabel"] + ([] if args.no_peer else ["per_affordance"])
    rows = []
    for mode in modes:
        model = SRFDetector(n_trees=args.trees, mode=mode, n_jobs=args.jobs, random_state=0)
        dt, peak = _fit(model, train)
        st = _time_predict(model, test)
        nodes = sum(t.n_nodes for t in model.trees_)
        depth = max(t.depth for t in model.trees_)
        rows.append((mode, dt, peak, len(model.trees_), nodes, depth, model.n_patches_, st))
    print(f"{args.train} training frames 640x480 ({rows[0][6]} patches, d = {len(model.feature_table_)}), "
          f"{args.frames} test frames, {args.jobs} jobs")
    print(f"\n{'mode':16s} {'train s':>8s} {'peak MB':>8s} {'trees':>6s} {'nodes':>8s} {'depth':>6s}")
    for mode, dt, peak, nt, nodes, depth, _, _ in rows:
        print(f"{mode:16s} {dt:8.1f} {peak / 2**20:8.0f} {nt:6d} {nodes:8d} {depth:6d}")
    print(f"\nper 640x480 frame, best of 2 (s){'':4s}" + "".join(f"{r[0]:>16s}" for r in rows))
    for k in rows[0][7]:
        print(f"{k:36s}" + "".join(f"{r[7][k]:16.3f}" for r in rows))
    tot = rows[0][7]["total predict_proba"]
    print(f"\ngoal <= 0.300 s per frame: multilabel {tot:.3f} s "
          f"({tot / 0.3:.2f}x the goal; without the shared raw maps {tot - rows[0][7]['raw feature maps']:.3f} s)")
    print(f"peak RSS of this process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
