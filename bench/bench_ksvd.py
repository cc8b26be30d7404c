"""K-SVD on mean-removed 5x5 patches (150 atoms) against sklearn and spams.

Run: ``python bench/bench_ksvd.py``. ``SHMP_BENCH_QUICK=1`` uses 100,000
patches instead of 1,000,000 (``SHMP_BENCH_PATCHES=N`` sets any number).

Patches come from the 13 real RGB captures in ``shmp/resources/samples_rgb``
(grey, 5x5, 3 channels = rgb, mean of each channel removed: 75 features, the
layer-1 shape of a multi-channel map). Every dictionary is scored by the same
coder, Batch-OMP with T = 4, on 50,000 held-out patches: relative residual
``||X - codes D||_F / ||X||_F``. sklearn's MiniBatchDictionaryLearning and
spams.trainDL (both l1-penalised, online) get one pass over the training
patches (at most 50,000 of them for sklearn, whose l1 coding is slow, to keep the script short).

shmp runs twice: K-SVD with ``subsample=25_000`` (each of 40 iterations codes
the next 25,000 patches of a seeded permutation and updates the atoms on them:
one pass over 1M patches, as spams makes), and K-SVD as published (10
iterations over every patch, the default). All take the patches as a stream
of batches of 50,000 (reservoir-sampled to ``max_samples``), timed from the
first batch. The last line compares shmp's first row with spams, measured in
the same run (timings on a shared machine: the ratio is what matters).
"""

from __future__ import annotations

import glob
import os
import time
from pathlib import Path

import cv2
import numpy as np
from sklearn.decomposition import MiniBatchDictionaryLearning

from shmp.sparse import KSVD, batch_omp_compact, residual_sq_norms

try:
    import spams
except ImportError:
    spams = None

ROOT = Path(__file__).resolve().parents[1]
QUICK = os.environ.get("SHMP_BENCH_QUICK", "0") not in ("0", "")
N = int(os.environ.get("SHMP_BENCH_PATCHES", "100000" if QUICK else "1000000"))
K, T, N_TEST = 150, 4, 50_000
SUBSAMPLE, N_ITER_SUB = 25_000, 40


def _patches(n, rng):
    imgs = [cv2.imread(f)[:, :, ::-1].astype(np.float32) / 255.0
            for f in sorted(glob.glob(str(ROOT / "shmp/resources/samples_rgb/*.jpg")))]
    out = np.empty((n, 75), np.float32)
    per = -(-n // len(imgs))
    k = 0
    for im in imgs:
        m = min(per, n - k)
        ys = rng.integers(0, im.shape[0] - 4, m)
        xs = rng.integers(0, im.shape[1] - 4, m)
        P = np.stack([im[ys + dy, xs + dx] for dy in range(5) for dx in range(5)], axis=2)  # (m, 3, 25)
        P -= P.mean(axis=2, keepdims=True)
        out[k:k + m] = P.reshape(m, 75)
        k += m
    return out[rng.permutation(n)]


def _score(D, Xt):
    D = np.ascontiguousarray(D, np.float32)
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    idx, coef = batch_omp_compact(Xt, D, T)
    return float(np.sqrt(residual_sq_norms(Xt, D, idx, coef).sum() / np.sum(Xt.astype(np.float64) ** 2)))


def main():
    rng = np.random.default_rng(0)
    X = _patches(N + N_TEST, rng)
    X, Xt = X[:N], X[N:]
    rows = []
    KSVD(K, T, n_iter=2, subsample=2_000, random_state=0).fit(X[:5_000])  # compile / warm up
    # streaming: batches of 50,000 patches, reservoir-sampled to max_samples
    t = time.perf_counter()
    ms = KSVD(K, T, n_iter=N_ITER_SUB, subsample=SUBSAMPLE, max_samples=N, random_state=0).fit(
        X[i:i + 50_000] for i in range(0, N, 50_000))
    rows.append((f"shmp KSVD ({N_ITER_SUB} iter x {SUBSAMPLE:,} patches, T=4)", N,
                 time.perf_counter() - t, _score(ms.components_, Xt)))
    t = time.perf_counter()
    m = KSVD(K, T, n_iter=10, max_samples=N, random_state=0).fit(
        X[i:i + 50_000] for i in range(0, N, 50_000))
    rows.append(("shmp KSVD (10 iter x all patches, T=4)", N, time.perf_counter() - t,
                 _score(m.components_, Xt)))
    n_sk = min(N, 50_000)
    t = time.perf_counter()
    sk = MiniBatchDictionaryLearning(K, alpha=0.1, batch_size=1024, max_iter=1, random_state=0,
                                     transform_algorithm="omp").fit(X[:n_sk])
    rows.append(("sklearn MiniBatchDictionaryLearning (1 epoch)", n_sk, time.perf_counter() - t,
                 _score(sk.components_, Xt)))
    if spams is not None:
        Xf = np.asfortranarray(X.T)
        t = time.perf_counter()
        Dsp = spams.trainDL(Xf, K=K, lambda1=0.05, iter=-(-N // 1024), batchsize=1024,
                            numThreads=-1, verbose=False)
        rows.append(("spams.trainDL (1 epoch, lambda1=0.05)", N, time.perf_counter() - t,
                     _score(np.asarray(Dsp).T, Xt)))
    print(f"\n{N:,} training patches (75 features), {K} atoms; held-out error with Batch-OMP T={T} "
          f"on {N_TEST:,} patches\n")
    print("| method | patches used | time (s) | held-out relative error |")
    print("|---|---:|---:|---:|")
    for name, n, s, e in rows:
        print(f"| {name} | {n:,} | {s:.1f} | {e:.4f} |")
    print(f"\nK-SVD (all patches) training error by iteration: {np.round(m.error_, 4).tolist()}")
    if spams is not None:
        (_, _, s_ours, e_ours), (_, _, s_sp, e_sp) = rows[0], rows[-1]
        print(f"\nshmp K-SVD s / spams s = {s_ours:.2f} / {s_sp:.2f} = {s_ours / s_sp:.2f}; held-out "
              f"error shmp {e_ours:.4f}, spams {e_sp:.4f} ({N:,} patches, {K} atoms, "
              f"subsample={SUBSAMPLE:,} x {N_ITER_SUB} iterations)")
    else:
        print("\nspams not installed (pip install spams-bin): no shmp / spams ratio")


if __name__ == "__main__":
    main()
