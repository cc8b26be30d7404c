"""Feature-extraction throughput and peak memory, local and on a Dask LocalCluster.

Renders ``--frames`` synthetic frames (the generator at the size of
``--preset``: tiny 160x120, demo and thesis 640x480; thesis codes with the
thesis's architecture), learns one HMP encoder of that
preset on a few of them, then extracts every frame's superpixels and pooled
features into a fresh feature cache (:class:`shmp.experiments.bank.FeatureBank`,
as the experiments do) in each mode:

* ``local``: this process, one frame after the other (``--jobs N``: N
  local processes, joblib/loky);
* ``local2``: two local processes (joblib/loky, ``--jobs 2``);
* ``cluster1`` / ``cluster2``: a ``distributed.LocalCluster`` of 1 or 2
  worker processes with one thread each (``--scheduler``); the workers write
  the cache. The cluster is started and warmed (each worker codes one frame,
  numba's cache loaded) before the clock starts; its start-up time is
  printed apart. The local modes are warmed the same way.

Each mode runs in its own process, so its peak RSS (``ru_maxrss``, of the
client and of each worker) is its own. Printed: frames/s, the ratio to
``local``, peak RSS in MB and cache bytes per frame. Needs ``dask`` and
``distributed`` (``pip install 'shmp[cluster]'``) for the cluster modes.

With ``--train`` it measures the whole bounded-memory pipeline instead, in
modes ``local`` and ``cluster2`` (``--modes``): every frame extracted into a
fresh compact cache, one All + CRF model trained from the cache a frame at a
time with the ``--memory`` budget (:class:`shmp.model.SHMP`'s ``memory``;
the CRF weight chosen by grouped cross-validation on held-out unaries) on
the tools of four frames in five, and the other tools' frames scored. Printed
per mode: seconds and frames/s of extraction, training and scoring, the peak
RSS of the process (``ru_maxrss``, and of each worker), the peak of Python's
traced allocations during training (``tracemalloc``: numpy's arrays
included), cache bytes per frame, the training rows kept and the budget's
limit, and the test frames' average class accuracy.

Usage: ``python bench/bench_scale.py [--frames N] [--preset tiny|demo|thesis] [--modes local,cluster2]
[--train --memory 4GB] [--data DIR] [--cache DIR] [--jobs N]``; ``SHMP_BENCH_FRAMES=N`` sets the
default of ``--frames``. ``--cache`` puts the encoder and each mode's feature cache in a folder of
your choice (a mode's cache is deleted when the mode ends) instead of a temporary folder.
Each stage's start is logged on stderr.
At scale: ``--train --memory 3GB --frames 1000 --preset demo --jobs 2`` (about 45 min a
mode on 2 shared cores; the "At scale" table of ``docs/scaling.md``); ``--preset thesis`` measures the thesis architecture,
``--roi support-plane`` codes only each frame's region of interest (about 4x less work at the thesis preset).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("NUMBA_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".cache" / "numba"))

MODES = ("local", "local2", "cluster1", "cluster2")


def _log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def _tmpdir(cache, prefix: str):
    """A fresh folder under ``cache`` (or the system's temporary folder), removed on exit."""
    if cache is not None:
        Path(cache).mkdir(parents=True, exist_ok=True)
    return tempfile.TemporaryDirectory(prefix=prefix, dir=cache)


def _cpu_s() -> float:
    """CPU seconds (user + system) of this process, its live descendants (loky or cluster workers) and its ended children."""
    try:
        import psutil
    except ImportError:
        return float("nan")
    me = psutil.Process()
    # children that have ended (loky's workers between stages) and were reaped, then the live ones
    ended = resource.getrusage(resource.RUSAGE_CHILDREN)
    total = ended.ru_utime + ended.ru_stime
    for proc in [me, *me.children(recursive=True)]:
        try:
            t = proc.cpu_times()
            total += t.user + t.system
        except psutil.Error:  # gone meanwhile
            pass
    return total


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _dataset(root: Path, preset: str, n_frames: int) -> Path:
    """A synthetic dataset of at least ``n_frames`` tool frames at the preset's size (generated once)."""
    from dataclasses import replace

    from shmp.synthetic.generator import PRESETS, generate

    if (root / "manifest.json").is_file():
        return root
    base = PRESETS[preset]
    from shmp.synthetic.catalog import tool_names  # the 105 UMD tool names

    tools = list(tool_names())
    views = max(1, math.ceil(n_frames / len(tools)))
    n_tools = min(len(tools), math.ceil(n_frames / views))
    generate(replace(base, name=f"bench-{preset}", views_per_tool=views, tools=tuple(tools[:n_tools]),
                     clutter_frames=0), root, seed=0, progress=False, jobs=1)
    return root


def _setup(data: Path, preset: str, n_frames: int, enc_dir: Path, roi=None):
    from shmp.experiments.bank import FeatureBank
    from shmp.experiments.cache import ArrayStore
    from shmp.experiments.config import SIZE_PRESETS
    from shmp.io import UMDDataset

    ds = UMDDataset(data)
    recs = ds.records[:n_frames]
    params = {**SIZE_PRESETS[preset].model_params(), "dict_frames": min(4, len(recs))}
    if roi is not None:  # coded, trained on and labelled in the region of interest only
        params["roi"] = roi
    bank = FeatureBank(ds, params, ArrayStore(enc_dir), progress=False)
    enc, key = bank.encoder(ds.with_records(recs[:min(4, len(recs))]), ("gray", "depth", "normal", "curvature"), 0)
    return ds, params, recs, enc, key


def _cache_bytes(store: Path) -> int:
    return sum(p.stat().st_size for p in (store / "features").rglob("*.npz"))


def run_mode(mode: str, data: Path, preset: str, n_frames: int, enc_dir: Path, cache=None, jobs: int = 1) -> dict:
    """One mode in this process: ``{"fps", "rss_mb", "worker_rss_mb", "bytes_per_frame", "startup_s"}``."""
    from shmp.core.cluster import use_scheduler
    from shmp.experiments.bank import FeatureBank
    from shmp.experiments.cache import ArrayStore

    ds, params, recs, enc, key = _setup(data, preset, n_frames, enc_dir)
    out = {"mode": mode, "frames": len(recs), "startup_s": 0.0, "worker_rss_mb": []}
    with _tmpdir(cache, f"shmp-bench-scale-{mode}-") as tmp:
        store = Path(tmp) / "store"
        if mode.startswith("local"):
            jobs = 2 if mode == "local2" else jobs
            t0 = time.perf_counter()
            # warm-up as for the cluster: numba's cache loaded (and loky's workers started) before the clock
            FeatureBank(ds, params, ArrayStore(Path(tmp) / "warm"), n_jobs=jobs, progress=False).features(
                recs[:jobs], enc, key)
            out["startup_s"] = round(time.perf_counter() - t0, 1)
            bank = FeatureBank(ds, params, ArrayStore(store), n_jobs=jobs, progress=False)
            t0 = time.perf_counter()
            bank.features(recs, enc, key, lazy=True)  # written, not read back
            dt = time.perf_counter() - t0
        else:
            import distributed

            n = int(mode[len("cluster"):])
            t0 = time.perf_counter()
            with distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                          dashboard_address=None, silence_logs=logging.ERROR) as cluster, \
                    distributed.Client(cluster) as client, use_scheduler(client):
                client.wait_for_workers(n)
                # warm-up: every worker imports shmp and loads numba's cache on one frame
                warm = FeatureBank(ds, params, ArrayStore(Path(tmp) / "warm"), progress=False)
                warm.features(recs[:n], enc, key)
                out["startup_s"] = round(time.perf_counter() - t0, 1)
                bank = FeatureBank(ds, params, ArrayStore(store), progress=False)
                t0 = time.perf_counter()
                bank.features(recs, enc, key, lazy=True)  # written, not read back
                dt = time.perf_counter() - t0
                out["worker_rss_mb"] = sorted(
                    round(v / 1024.0) for v in client.run(lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss).values())
        out["fps"] = len(recs) / dt
        out["seconds"] = round(dt, 2)
        out["bytes_per_frame"] = _cache_bytes(store) / max(1, len(recs))
    out["rss_mb"] = round(_rss_mb())
    return out


def _split_by_tool(recs):
    """Training and test records: the frames of every fifth tool (sorted) are the test side."""
    tools = sorted({r.tool for r in recs})
    test_tools = set(tools[4::5]) if len(tools) >= 2 else set()
    return [r for r in recs if r.tool not in test_tools], [r for r in recs if r.tool in test_tools]


def run_train(mode: str, data: Path, preset: str, n_frames: int, enc_dir: Path, memory, cache=None,
              jobs: int = 1, roi=None) -> dict:
    """``--train``: extract, train with the budget, score; in this process (``local``) or on a LocalCluster."""
    import contextlib
    import tracemalloc

    from shmp.core.cluster import use_scheduler
    from shmp.core.options import memory_bytes
    from shmp.evaluation import Evaluation
    from shmp.experiments.bank import FeatureBank
    from shmp.experiments.cache import ArrayStore
    from shmp.model import SHMP

    ds, params, recs, enc, key = _setup(data, preset, n_frames, enc_dir, roi)
    train, test = _split_by_tool(recs)
    budget = memory_bytes(memory) if memory else None
    out = {"mode": mode, "frames": len(recs), "n_train": len(train), "n_test": len(test), "worker_rss_mb": []}
    jobs = jobs if mode == "local" else 1  # a cluster's size is its workers
    out["jobs"] = jobs if mode == "local" else f"{mode[len('cluster'):]}w"
    with _tmpdir(cache, f"shmp-bench-scale-{mode}-") as tmp, contextlib.ExitStack() as stack:
        client = None
        if mode.startswith("cluster"):
            import distributed

            n = int(mode[len("cluster"):])
            cluster = stack.enter_context(distributed.LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                silence_logs=logging.ERROR))
            client = stack.enter_context(distributed.Client(cluster))
            stack.enter_context(use_scheduler(client))
            client.wait_for_workers(n)
            FeatureBank(ds, params, ArrayStore(Path(tmp) / "warm"), progress=False).features(recs[:n], enc, key)
        else:  # warm-up: numba's cache loaded before the clock, as for the cluster
            FeatureBank(ds, params, ArrayStore(Path(tmp) / "warm"), n_jobs=jobs, progress=False).features(
                recs[:jobs], enc, key)
        store = Path(tmp) / "store"
        bank = FeatureBank(ds, params, ArrayStore(store), n_jobs=jobs, progress=False)
        _log(f"{mode}: extracting {len(train)} + {len(test)} frames")
        c0 = _cpu_s()
        t0 = time.perf_counter()
        ftrain = bank.features(train, enc, key, lazy=True)
        ftest = bank.features(test, enc, key, lazy=True)
        out["extract_s"] = time.perf_counter() - t0
        out["extract_cpu_s"] = _cpu_s() - c0
        out["bytes_per_frame"] = _cache_bytes(store) / max(1, len(recs))
        model = SHMP(**{**params, "features": "all", "crf": True, "random_state": 0, "progress": False,
                        "n_jobs": 1, "memory": budget})
        rss0 = _rss_mb()
        _log(f"{mode}: extracted in {out['extract_s']:.0f} s ({out['bytes_per_frame'] / 1e3:.0f} kB/frame); training")
        tracemalloc.start()
        c0 = _cpu_s()
        t0 = time.perf_counter()
        model.fit_features(ftrain.frames(), encoder=enc)
        out["train_s"] = time.perf_counter() - t0
        out["train_cpu_s"] = _cpu_s() - c0
        out["traced_peak_mb"] = tracemalloc.get_traced_memory()[1] / 1e6
        tracemalloc.stop()
        out["rss_before_train_mb"] = round(rss0)
        out.update({k: model.training_info_[k] for k in ("n_rows", "n_weighted", "n_train", "max_rows",
                                                          "matrix_bytes")})
        ev = Evaluation("full")
        _log(f"{mode}: trained in {out['train_s']:.0f} s; scoring")
        c0 = _cpu_s()
        t0 = time.perf_counter()
        for stem, (ff, ranks) in ftest.items():
            P, c = model.predict_features(ff)
            rec = next(r for r in test if r.stem == stem)
            ev.add(c[ff.segments].astype(np.uint8), P[ff.segments].astype(np.float32), ff.labels, ranks,
                   tool=rec.tool, category=rec.category)
        out["score_s"] = time.perf_counter() - t0
        out["score_cpu_s"] = _cpu_s() - c0
        out["accuracy"] = ev.summary()["class_accuracy"] if len(test) else float("nan")
        if client is not None:
            out["worker_rss_mb"] = sorted(
                round(v / 1024.0) for v in client.run(lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss).values())
    out["rss_mb"] = round(_rss_mb())
    out["fps"] = len(recs) / (out["extract_s"] + out["train_s"] + out["score_s"])
    return out


def _print_train(rows, memory) -> None:
    print(f"--train, budget --memory {memory or 'none'}")
    print(f"{'mode':<9} {'jobs':>4} {'frames':>6} {'extract s':>9} {'extract f/s':>11} {'CPU s/frame':>11} {'train s':>8} {'score s':>8} {'frames/s':>8} "
          f"{'peak RSS MB':>11} {'worker RSS MB':>13} {'traced MB':>9} {'cache kB/frame':>14} {'rows kept':>17} "
          f"{'accuracy':>8}")
    for r in rows:
        w = "/".join(str(v) for v in r["worker_rss_mb"]) or "-"
        kept = f"{r['n_train']}/{r['n_weighted']}" + (f"<={r['max_rows']}" if r["max_rows"] is not None else "")
        acc = "nan" if r["accuracy"] is None else f"{r['accuracy']:.3f}"
        print(f"{r['mode']:<9} {r.get('jobs', 1):>4} {r['frames']:>6} {r['extract_s']:>9.1f} {r['frames'] / r['extract_s']:>11.2f} {r.get('extract_cpu_s', math.nan) / r['frames']:>11.2f} {r['train_s']:>8.1f} {r['score_s']:>8.1f} "
              f"{r['fps']:>8.2f} {r['rss_mb']:>11} {w:>13} {r['traced_peak_mb']:>9.1f} "
              f"{r['bytes_per_frame'] / 1e3:>14.0f} {kept:>17} {acc:>8}")
    print("CPU seconds (user + system, the process and its workers): "
          + "; ".join(f"{r['mode']} extract {r.get('extract_cpu_s', math.nan) / r['frames']:.2f} per frame, "
                      f"train {r.get('train_cpu_s', math.nan):.0f}, "
                      f"score {r.get('score_cpu_s', math.nan) / max(1, r['n_test']):.2f} per frame" for r in rows))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--frames", type=int, default=int(os.environ.get("SHMP_BENCH_FRAMES", "16")),
                   help="synthetic frames (default $SHMP_BENCH_FRAMES or 16; at scale: 1000)")
    p.add_argument("--train", action="store_true",
                   help="extract, train with --memory and score (modes local and cluster2) instead of extraction alone")
    p.add_argument("--memory", default=None, help="--train: the training budget, e.g. 4GB (default none)")
    p.add_argument("--preset", default="demo", choices=("tiny", "demo", "thesis"),
                   help="frame size and model preset: tiny 160x120, demo 640x480 (default), "
                        "thesis 640x480 with the thesis's architecture")
    p.add_argument("--modes", default=",".join(MODES), help=f"comma-separated, of {','.join(MODES)}")
    p.add_argument("--data", default=None, help="folder for the synthetic frames (kept; default a temporary one)")
    p.add_argument("--cache", default=None,
                   help="folder for the encoder and each mode's feature cache (removed after the mode; "
                        "default a temporary folder)")
    p.add_argument("--jobs", type=int, default=1, help="processes of mode local (default 1)")
    p.add_argument("--roi", default=None, choices=("support-plane",),
                   help="--train: code, train on and label only the superpixels off the support plane "
                        "(SHMP(roi=...)); default the whole frame")
    p.add_argument("--_one", default=None, help=argparse.SUPPRESS)
    p.add_argument("--_enc", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args._one:  # a child: one mode, JSON on stdout
        if args.train:
            r = run_train(args._one, Path(args.data), args.preset, args.frames, Path(args._enc), args.memory,
                          args.cache, args.jobs, args.roi)
        else:
            r = run_mode(args._one, Path(args.data), args.preset, args.frames, Path(args._enc), args.cache,
                         args.jobs)
        print(json.dumps(r))
        return 0
    if args.train and args.modes == ",".join(MODES):
        args.modes = "local,cluster2"
    modes = [m for m in args.modes.split(",") if m]
    try:
        import distributed  # noqa: F401
    except ImportError:
        print("dask.distributed not installed: cluster modes skipped (pip install 'shmp[cluster]')")
        modes = [m for m in modes if not m.startswith("cluster")]
    with _tmpdir(args.cache, "shmp-bench-scale-data-") as tmp:
        data = Path(args.data) if args.data else Path(tmp) / "data"
        # with --cache the encoder is kept there (its entry is keyed by its data and settings)
        enc_dir = Path(args.cache) / "encoder" if args.cache else Path(tmp) / "encoder"
        t0 = time.perf_counter()
        _log(f"generating {args.frames} {args.preset} frames in {data}")
        _dataset(data, args.preset, args.frames)
        _log("learning the encoder")
        _setup(data, args.preset, args.frames, enc_dir)  # the encoder, learned once, cached for the modes
        print(f"{args.frames} synthetic {args.preset} frames + encoder: {time.perf_counter() - t0:.0f} s; "
              f"{os.cpu_count()} logical cores (shared with other processes: figures are rough)\n")
        rows = []
        for m in modes:
            cmd = [sys.executable, __file__, "--_one", m, "--data", str(data), "--preset", args.preset,
                   "--frames", str(args.frames), "--_enc", str(enc_dir), "--jobs", str(args.jobs)]
            if args.cache:
                cmd += ["--cache", args.cache]
            if args.train:
                cmd += ["--train"] + (["--memory", args.memory] if args.memory else [])
                cmd += ["--roi", args.roi] if args.roi else []
            _log(f"mode {m}")
            r = subprocess.run(cmd, check=False, stdout=subprocess.PIPE, text=True)  # stderr passed through
            if r.returncode != 0:
                print(f"{m}: FAILED (exit {r.returncode}; its stderr above)")
                continue
            rows.append(json.loads(r.stdout.strip().splitlines()[-1]))
            _log(f"mode {m} done: {json.dumps(rows[-1])}")  # kept should a later mode not finish
    if not rows:
        return 1
    if args.train:
        if args.roi:
            print(f"--roi {args.roi}: frames coded, trained on and labelled in their region of interest only")
        _print_train(rows, args.memory)
        return 0
    base = next((r["fps"] for r in rows if r["mode"] == "local"), rows[0]["fps"])
    print(f"{'mode':<10} {'frames':>6} {'s':>7} {'frames/s':>9} {'x local':>8} {'client RSS MB':>14} "
          f"{'worker RSS MB':>14} {'cache kB/frame':>15} {'start s':>8}")
    for r in rows:
        w = "/".join(str(v) for v in r["worker_rss_mb"]) or "-"
        print(f"{r['mode']:<10} {r['frames']:>6} {r['seconds']:>7.1f} {r['fps']:>9.2f} {r['fps'] / base:>8.2f} "
              f"{r['rss_mb']:>14} {w:>14} {r['bytes_per_frame'] / 1e3:>15.0f} {r['startup_s']:>8.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
