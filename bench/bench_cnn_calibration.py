"""Benchmark of the CNN's calibration on real frames: ``CNNDetector.recalibrate`` (what ``shmp train
--calibration-data`` and ``make real METHOD=cnn`` call).

The shipped CNN recalibrated on the 47 shipped real frames, criteria ``"fw"`` (a temperature, 31
candidates) and ``"auto"`` (a temperature and logit offsets, three criteria fitted on halves of the
tools and on all of them). Peer measured in the same run, on the same logits: the plain search, every
candidate's probability maps (``predict_proba``'s arithmetic) scored by ``shmp.evaluation.Evaluation``
one candidate at a time, which gives the same scores (checked here) but recomputes each mask's
distance transform for every candidate.

Run: ``python bench/bench_cnn_calibration.py [N_FRAMES]`` (default all 47). "ratio" is peer time /
shmp time (above 1: shmp is faster). Needs ``shmp[cnn]``.
"""

from __future__ import annotations

import copy
import sys
import time
from pathlib import Path

import numpy as np
from scipy.special import expit

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from shmp.cnn import CNNDetector  # noqa: E402
from shmp.cnn.detector import TEMPERATURES  # noqa: E402
from shmp.evaluation import Evaluation  # noqa: E402
from shmp.io import UMDDataset  # noqa: E402
from shmp.resources import CNN_MODEL, REAL_SAMPLE  # noqa: E402


def plain_fw_search(logits, labels, temperatures):
    """The temperature of the highest mean F^w, every candidate's maps scored by Evaluation."""
    scores = []
    for T in temperatures:
        ev = Evaluation("full")
        for z, lab in zip(logits, labels):
            p = expit(z / np.float32(T))  # predict_proba's maps at temperature T: the sigmoids, then no affordance
            P = np.ascontiguousarray(np.concatenate([np.prod(1.0 - p, axis=0, keepdims=True), p]).transpose(1, 2, 0))
            ev.add(np.argmax(P, axis=2).astype(np.uint8), P, lab)
        scores.append(ev.to_dict()["mean"]["fw"])
    scores = np.asarray(scores, dtype=float)
    return float(temperatures[int(np.argmax(scores))]), scores


def main(n_frames: int | None = None) -> None:
    ds = UMDDataset(REAL_SAMPLE, frames="labelled")
    frames = [ds.load_labelled(r) for r in ds.records[:n_frames]]
    model = CNNDetector.load(CNN_MODEL)
    t0 = time.perf_counter()
    logits = [model.decision_function(f) for f in frames]
    t_net = time.perf_counter() - t0
    labels = [f.labels for f in frames]
    grid = np.unique(np.append(TEMPERATURES, model.temperature_))

    t0 = time.perf_counter()
    fw = copy.deepcopy(model).recalibrate(frames, criterion="fw")
    t_fw = time.perf_counter() - t0
    t0 = time.perf_counter()
    auto = copy.deepcopy(model).recalibrate(frames, criterion="auto")
    t_auto = time.perf_counter() - t0
    t0 = time.perf_counter()
    T_plain, scores_plain = plain_fw_search(logits, labels, grid)
    t_plain = time.perf_counter() - t0 + t_net

    same = np.allclose(fw.recalibration_["scores"], scores_plain, atol=1e-6) and T_plain == fw.temperature_
    print(f"{len(frames)} real frames (120 to 182 px crops), {len(grid)} temperatures; network pass {t_net:.1f} s")
    print("| what | shmp (s) | plain search (s) | ratio |")
    print("|---|---:|---:|---:|")
    print(f"| recalibrate('fw') | {t_fw:.1f} | {t_plain:.1f} | {t_plain / t_fw:.1f} |")
    print(f"| recalibrate('auto'): {auto.recalibration_['criterion']}, {auto.describe_calibration()} | "
          f"{t_auto:.1f} | | |")
    print(f"same temperature and scores as the plain search: {same} (T = {fw.temperature_:.3g})")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else None)
