"""Benchmark of shmp.evaluation.metrics and the evaluation protocols (shmp.evaluation).

Peers measured in the same run:
- F^w: ``py_sod_metrics.WeightedFmeasure`` (same algorithm, 2-D 7x7 convolution);
- Kendall tau: :func:`scipy.stats.kendalltau` called per pixel (tau-b);
- class accuracy: :func:`sklearn.metrics.recall_score` (macro) and
  :func:`sklearn.metrics.confusion_matrix`.

Run: ``python bench/bench_metrics.py [--quick]``. Prints a Markdown table;
"ratio" is peer time / shmp time (above 1: shmp is faster).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from shmp.core.labels import N_AFFORDANCES, N_CLASSES  # noqa: E402
from shmp.evaluation import Evaluation  # noqa: E402
from shmp.evaluation.metrics import class_accuracy, confusion_matrix, kendall_tau, weighted_fmeasure  # noqa: E402


def _best(fn, repeat=5, number=1):
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t) / number)
    return best


def _mask(rng, h, w):
    gt = np.zeros((h, w), bool)
    gt[h // 4: 3 * h // 4, w // 3: 2 * w // 3] = True
    gt ^= rng.random((h, w)) < 0.01
    return gt


def _frame(rng, h=480, w=640):
    labels = np.zeros((h, w), np.uint8)
    labels[150:260, 200:330] = 1
    labels[260:380, 330:470] = 4
    ranks = np.zeros((h, w, N_AFFORDANCES), np.uint8)
    ranks[labels > 0] = 9
    ranks[labels == 1, 0] = 1
    ranks[labels == 4, 3] = 1
    ranks[labels == 4, 2] = 2
    probs = rng.random((h, w, N_CLASSES))
    probs /= probs.sum(-1, keepdims=True)
    return labels, probs, ranks


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    args = ap.parse_args(argv)
    rep = 2 if args.quick else 5
    rng = np.random.default_rng(0)
    rows = []

    try:
        import py_sod_metrics as psm
    except ImportError:  # pragma: no cover - optional peer
        psm = None
    for h, w in ((215, 285), (480, 640)):
        gt = _mask(rng, h, w)
        fg = rng.random((h, w))
        t_ours = _best(lambda: weighted_fmeasure(fg, gt), rep, 3)
        if psm is not None:
            def peer():
                m = psm.WeightedFmeasure()
                m.step(fg, gt, normalize=False)
            t_peer = _best(peer, rep, 3)
            rows.append((f"F^w {h}x{w}", t_ours * 1e3, "py_sod_metrics", t_peer * 1e3))
        else:
            rows.append((f"F^w {h}x{w}", t_ours * 1e3, "py_sod_metrics (absent)", float("nan")))

    from scipy import stats
    n_pix = 2000 if args.quick else 5000
    ranks = rng.choice([1, 2, 9], size=(n_pix, N_AFFORDANCES), p=[0.2, 0.2, 0.6]).astype(np.uint8)
    scores = rng.random((n_pix, N_AFFORDANCES))
    t_ours = _best(lambda: kendall_tau(scores, ranks), rep)

    def scipy_tau():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return np.nanmean([stats.kendalltau(s, -r.astype(int)).statistic for s, r in zip(scores, ranks)])
    t_peer = _best(scipy_tau, 1)
    rows.append((f"Kendall tau, {n_pix} px", t_ours * 1e3, "scipy.stats.kendalltau loop", t_peer * 1e3))

    from sklearn import metrics as skm
    g = rng.integers(0, N_CLASSES, 480 * 640)
    p = np.where(rng.random(g.size) < 0.7, g, rng.integers(0, N_CLASSES, g.size))
    present = [k for k in range(1, N_CLASSES) if (g == k).any()]
    t_ours = _best(lambda: class_accuracy(p, g), rep, 3)
    t_peer = _best(lambda: skm.recall_score(g, p, labels=present, average="macro"), rep)
    rows.append(("class accuracy 640x480", t_ours * 1e3, "sklearn recall_score", t_peer * 1e3))
    t_ours = _best(lambda: confusion_matrix(p, g), rep, 3)
    t_peer = _best(lambda: skm.confusion_matrix(g, p, labels=np.arange(N_CLASSES)), rep)
    rows.append(("confusion matrix 640x480", t_ours * 1e3, "sklearn confusion_matrix", t_peer * 1e3))

    labels, probs, fr_ranks = _frame(rng)
    for name in ("authors", "full"):
        def add():
            Evaluation(name).add(labels, probs, labels, fr_ranks)
        rows.append((f"Evaluation.add 640x480 ({name})", _best(add, max(1, rep // 2)) * 1e3, "-", float("nan")))

    print("| measure | shmp (ms) | peer | peer (ms) | ratio |")
    print("| :-- | --: | :-- | --: | --: |")
    for what, ours, peer, tp in rows:
        ratio = "-" if not np.isfinite(tp) else f"{tp / ours:.1f}x"
        tp_s = "-" if not np.isfinite(tp) else f"{tp:.2f}"
        print(f"| {what} | {ours:.2f} | {peer} | {tp_s} | {ratio} |")
    print("\nNo hardware limit applies: these are small, cache-resident image filters and counts.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
