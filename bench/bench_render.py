"""Rendering throughput of the synthetic dataset generator (frames per second at 640x480).

Measures ``render_tool_frame`` in memory (single process) at each domain
randomisation level (``none``: no randomisation), the same with the frames
written in the UMD format, and a small dataset written with 2 worker
processes, plus the numpy twin of the rasteriser as the reference the numba
kernel replaces. Run: ``python bench/bench_render.py [--frames N]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time

os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".cache", "numba"))


def main(argv=None) -> int:
    import numpy as np

    from shmp.io import Intrinsics, write_frame
    from shmp.synthetic import (
        RANDOMIZATION_LEVELS,
        Preset,
        build_tool,
        frame_sensor,
        generate,
        render_tool_frame,
        tool_names,
    )
    from shmp.synthetic import _kernels as K  # the numba rasteriser and its numpy twin
    from shmp.synthetic.render import scene_triangles
    from shmp.synthetic.scenes import turntable_scene

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40)
    a = ap.parse_args(argv)
    names = list(tool_names())
    tools = [names[(7 * i) % len(names)] for i in range(a.frames)]
    for level in RANDOMIZATION_LEVELS:
        render_tool_frame(tools[0], 0, 3, 0, randomize=level)  # numba compile / cache load
    for t in set(tools):
        build_tool(t, 0)

    rows = []
    for level in RANDOMIZATION_LEVELS:
        t0, c0 = time.perf_counter(), time.process_time()
        for i, t in enumerate(tools):
            render_tool_frame(t, i % 3, 3, 0, randomize=level)
        rows.append((f"render in memory, 1 process, randomize={level}", a.frames, time.perf_counter() - t0,
                     time.process_time() - c0))

    with tempfile.TemporaryDirectory() as tmp:
        t0, c0 = time.perf_counter(), time.process_time()
        for i, t in enumerate(tools):
            q = frame_sensor(t, 1 + 3 * (i % 3), 0).jpeg_quality
            write_frame(render_tool_frame(t, i % 3, 3, 0), tmp, jpeg_quality=q)
        rows.append(("render + write UMD files, 1 process, default", a.frames, time.perf_counter() - t0,
                     time.process_time() - c0))

    n_tools = max(2, a.frames // 3)
    p = Preset("bench", (640, 480), 3, tuple(names[:: max(1, len(names) // n_tools)][:n_tools]), 0, 0)
    n_par = 3 * len(p.tools)
    with tempfile.TemporaryDirectory() as tmp:
        generate(p, os.path.join(tmp, "warm"), progress=False, jobs=2)  # start the workers' imports once
        t0 = time.perf_counter()
        generate(p, os.path.join(tmp, "x"), progress=False, jobs=2)
        par_s = time.perf_counter() - t0

    # rasteriser alone: numba kernel vs its numpy twin (one scene, 640x480)
    scene = turntable_scene(build_tool("mug_03", 0), 0, 3, 0)
    Vc, A, F, P = scene_triangles(scene)
    intr = Intrinsics.primesense()

    def raster(fn):
        z = np.full((480, 640), np.inf, np.float32)
        ab = np.zeros((480, 640, 6), np.float32)
        pb = np.full((480, 640), -1, np.int32)
        t0 = time.perf_counter()
        fn(Vc, A, F, P, intr.fx, intr.fy, intr.cx, intr.cy, 0.05, z, ab, pb)
        return time.perf_counter() - t0

    raster(K.rasterize)
    nb = min(raster(K.rasterize) for _ in range(5))
    sub = slice(0, min(len(F), 400))  # the twin is slow: time a slice of the triangles and scale
    t_np = 0.0
    z = np.full((480, 640), np.inf, np.float32)
    ab = np.zeros((480, 640, 6), np.float32)
    pb = np.full((480, 640), -1, np.int32)
    t0 = time.perf_counter()
    K.rasterize_np(Vc, A, F[sub], P[sub], intr.fx, intr.fy, intr.cx, intr.cy, 0.05, z, ab, pb)
    t_np = (time.perf_counter() - t0) * len(F) / (sub.stop - sub.start)

    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} logical cores; "
          f"{a.frames} turntable frames of different tools at 640x480\n")
    print("| what | frames | wall s | frames/s | vs target 20 fps | CPU ms / frame |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for what, n, s, c in (*rows, ("generate() with jobs=2 (render + write), default", n_par, par_s, None)):
        cpu = f"{c / n * 1e3:.0f}" if c is not None else "-"
        print(f"| {what} | {n} | {s:.2f} | {n / s:.1f} | {n / s / 20:.2f}x | {cpu} |")
    print("\n(CPU ms / frame sums all threads of this process: 2 cores / that figure bounds the 2-core rate.)")
    print(f"\n| rasteriser, one 640x480 scene ({len(F)} triangles) | ms | ratio |")
    print("| --- | ---: | ---: |")
    print(f"| numba kernel | {nb * 1e3:.1f} | 1.0 |")
    print(f"| numpy twin (extrapolated from {sub.stop} triangles) | {t_np * 1e3:.0f} | {t_np / nb:.0f}x slower |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
