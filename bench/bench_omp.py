"""Batch-OMP throughput at the HMP layer shapes against sklearn, spams and the GEMM bound.

Run: ``python bench/bench_omp.py`` (``SHMP_BENCH_QUICK=1`` for smaller sizes).

Layer 1: n = 25 features, K = 75 atoms, T = 4, 300,000 signals, float32, and
T = 5 in float64 (dense codes: the shape of the layer-1 goal).
Layer 2: n = 2400, K = 1000, T = 10, 20,000 signals, float32. All cores.
sklearn (``orthogonal_mp_gram``, float64 inside) runs on a subsample and is
extrapolated linearly. spams (``spams-bin``) computes ORMP, not OMP; in float32
it needs ``eps=0, lambda1=0``. The matrix-product bound is the time of the
product ``X @ D.T`` of the same shape and dtype with numpy's BLAS; Batch-OMP
needs that product and more, so ``GEMM / ours`` is the share of the bound.
"""

from __future__ import annotations

import os
import time
import warnings

import numpy as np
from sklearn.linear_model import orthogonal_mp_gram

from shmp.sparse import batch_omp, batch_omp_compact

try:
    import spams
except ImportError:  # optional benchmark peer
    spams = None

QUICK = os.environ.get("SHMP_BENCH_QUICK", "0") not in ("0", "")


def _best(fn, repeat=3):
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def _case(name, p, K, T, n, n_sklearn, n_spams, rng, dtype=np.float32):
    D = rng.standard_normal((K, p)).astype(dtype)
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    X = rng.standard_normal((n, p)).astype(dtype)
    batch_omp_compact(X[:100], D, T)  # compile / warm up
    rows = {}
    rows["shmp batch_omp_compact"] = _best(lambda: batch_omp_compact(X, D, T))
    rows["shmp batch_omp (dense codes)"] = _best(lambda: batch_omp(X, D, T), repeat=2)
    gemm = f"{np.dtype(dtype).name} GEMM X @ D.T (bound)"
    rows[gemm] = _best(lambda: X @ D.T)
    Xs = X[:n_sklearn].astype(np.float64)
    D64 = D.astype(np.float64)

    def run_sklearn():
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "Orthogonal matching pursuit ended prematurely", RuntimeWarning)
            orthogonal_mp_gram(D64 @ D64.T, (Xs @ D64.T).T, n_nonzero_coefs=T)

    rows["sklearn orthogonal_mp_gram"] = _best(run_sklearn, repeat=1) * n / n_sklearn
    if spams is not None:
        Xf = np.asfortranarray(X[:n_spams].T)
        Df = np.asfortranarray(D.T)
        spams.omp(Xf[:, :100], Df, L=T, eps=0.0, lambda1=0.0, numThreads=-1)  # warm up
        rows["spams.omp (ORMP)"] = _best(
            lambda: spams.omp(Xf, Df, L=T, eps=0.0, lambda1=0.0, numThreads=-1), repeat=2) * n / n_spams
    ours = rows["shmp batch_omp_compact"]
    print(f"\n### {name}: n={p}, K={K}, T={T}, {n:,} signals, {np.dtype(dtype).name}\n")
    print("| method | time (s) | signals/s | time / shmp |")
    print("|---|---:|---:|---:|")
    for k, v in rows.items():
        print(f"| {k} | {v:.3f} | {n / v:,.0f} | {v / ours:.2f} |")
    notes = [f"share of the GEMM bound: {rows[gemm] / ours:.0%}",
             (f"speed-up vs sklearn: {rows['sklearn orthogonal_mp_gram'] / ours:.0f}x "
              f"(sklearn timed on {n_sklearn:,} signals, extrapolated)")]
    if spams is not None:
        sp = rows["spams.omp (ORMP)"]
        notes.append(f"speed-up vs spams: {sp / ours:.2f}x compact, "
                     f"{sp / rows['shmp batch_omp (dense codes)']:.2f}x dense"
                     + (f" (spams timed on {n_spams:,} signals, extrapolated)" if n_spams < n else ""))
    else:
        notes.append("spams not installed (pip install spams-bin)")
    print("\n" + "; ".join(notes))
    return rows


def main():
    rng = np.random.default_rng(0)
    s = 10 if QUICK else 1
    print(f"cores: {os.cpu_count()}; goals: layer 1 >= 2.5x spams and >= 150x sklearn, "
          "layer 2 >= 80% of the float32 GEMM bound")
    _case("layer 1", 25, 75, 4, 300_000 // s, 3_000, 300_000 // s, rng)
    _case("layer 1, float64", 25, 75, 5, 300_000 // s, 3_000, 300_000 // s, rng, np.float64)
    _case("layer 2", 2400, 1000, 10, 20_000 // s, 300, 5_000 // s, rng)


if __name__ == "__main__":
    main()
