"""Does averaging a frame's logits with its mirror image's help the CNN? Synthetic whole frames only.

The shipped CNN on synthetic 640x480 frames of tools its synthetic stage never rendered (the training
tools of ``category_split``, seed 7: ``bench/_common.whole_frames``), every pixel labelled: mean F^w
(whole frames) of the probability maps and of the one-hot label maps, from the logits of
:meth:`CNNDetector.decision_function` alone and averaged with those of the horizontally mirrored frame
(:func:`shmp.io.augment.flip`) mirrored back; at the model's calibration and at temperature 1. No real
frame is used: the choice it informs is made without the scored frames.

    python bench/cnn_flip_average.py [N_FRAMES]      (default 24)
"""

from __future__ import annotations

import sys
import time

import numpy as np
from _common import whole_frames  # bench/_common.py

from shmp import load_estimator
from shmp.evaluation import Evaluation
from shmp.io.augment import flip
from shmp.io.splits import load_split
from shmp.resources import CNN_MODEL


def main(n_frames: int = 24) -> None:
    model = load_estimator(CNN_MODEL)
    frames = whole_frames(sorted(load_split("category_split").train), n_frames)
    calibrations = {"model's calibration": (float(model.temperature_), getattr(model, "affordance_offsets_", None)),
                    "temperature 1": (1.0, None)}
    evs = {(c, how, kind): Evaluation("full") for c in calibrations for how in ("plain", "flip-averaged")
           for kind in ("proba", "one-hot")}
    seconds = {"plain": 0.0, "flip-averaged": 0.0}
    for frame in frames:
        t0 = time.perf_counter()
        z = model.decision_function(frame)
        t1 = time.perf_counter()
        z_avg = np.ascontiguousarray(0.5 * (z + model.decision_function(flip(frame, "horizontal"))[:, :, ::-1]))
        t2 = time.perf_counter()
        seconds["plain"] += t1 - t0
        seconds["flip-averaged"] += t2 - t0
        for c, (temperature, offsets) in calibrations.items():
            for how, logits in (("plain", z), ("flip-averaged", z_avg)):
                P = model._proba_from_logits(logits, temperature, offsets)  # predict_proba's maps of these logits
                labels = P.argmax(-1)
                evs[c, how, "proba"].add(labels, P, frame.labels, frame.ranks)
                evs[c, how, "one-hot"].add(labels, np.eye(8, dtype=np.float32)[labels], frame.labels, frame.ranks)
    print(f"{len(frames)} synthetic 640x480 frames; mean F^w, whole frames")
    print(f"{'calibration':22s} {'logits':14s} {'F^w':>7s} {'one-hot':>8s} {'s/frame (logits)':>17s}")
    for c in calibrations:
        for how in ("plain", "flip-averaged"):
            fw = evs[c, how, "proba"].to_dict()["mean"]["fw"]
            oh = evs[c, how, "one-hot"].to_dict()["mean"]["fw"]
            print(f"{c:22s} {how:14s} {fw:7.4f} {oh:8.4f} {seconds[how] / len(frames):17.3f}")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:2]))
