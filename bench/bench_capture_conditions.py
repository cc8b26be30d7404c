"""Capture conditions beyond the UMD captures': how CNN models label tools on cloth, at close range, with
another lab's sensor.

Synthetic whole 640x480 frames (seed 7: tool instances and scenes no model trained on) under four
conditions: the UMD captures' (a board, the Kinect-like sensor), a folded cloth or towel with the
Kinect-like sensor, a cloth with the other-lab sensor (ripples; parts under 1 cm above their
background missing from the depth; close range), and the board at close range with time of flight.
Each model labels them through ``predict_frame`` with ``roi="auto"`` (the default of ``shmp predict``):
mean F^w (whole frames) and the pixels labelled an affordance more than 4 px off the tool, per frame.
With ``--other-lab DIR`` it also labels the unlabelled frames there (``<stem>_rgb.jpg`` +
``<stem>_depth.png``) and writes a picture of them, one column per model (for checks: such frames are
not shipped).

    python bench/bench_capture_conditions.py [NAME=MODEL ...] (default: the shipped CNN) [--frames N] [--other-lab DIR --picture OUT.jpg]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np
from _common import off_tool, whole_frames  # bench/_common.py

from shmp import load_estimator
from shmp.evaluation import Evaluation
from shmp.experiments.plots import overlay_labels
from shmp.io.frame import Frame, Intrinsics
from shmp.io.splits import load_split
from shmp.io.umd import read_depth, read_rgb
from shmp.model.prediction import with_roi
from shmp.resources import CNN_MODEL

#: (name, support, sensor) of each measured condition.
CONDITIONS = (("UMD (board, Kinect)", "board", "kinect"), ("cloth, Kinect", "cloth", "kinect"),
              ("cloth, other-lab sensor", "cloth", "other"), ("board, time of flight", "board", "tof"))


def score(model, frames):
    ev, off = Evaluation("full"), 0
    for f in frames:
        pred = model.predict_frame(f)
        ev.add(pred.labels, pred.proba, f.labels, f.ranks)
        off += int(off_tool(pred.labels, f.labels).sum())
    return ev.to_dict()["mean"]["fw"], off / max(len(frames), 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("models", nargs="*", metavar="NAME=MODEL", default=[f"CNN (shipped)={CNN_MODEL}"])
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--other-lab", default=None)
    ap.add_argument("--picture", default=None)
    a = ap.parse_args()
    models = [(n, with_roi(load_estimator(p), "auto")) for n, p in (s.split("=", 1) for s in a.models)]
    print(f"{'condition':26s} " + " ".join(f"{n:>28s}" for n, _ in models))
    print(f"{'':26s} " + " ".join(f"{'F^w / off-tool px':>28s}" for _ in models))
    for name, support, sensor in CONDITIONS:
        t0 = time.perf_counter()
        frames = whole_frames(sorted(load_split("category_split").test), a.frames, sensor=sensor, support=support)
        cells = [score(m, frames) for _, m in models]
        print(f"{name:26s} " + " ".join(f"{fw:>18.3f} / {off:>7.0f}" for fw, off in cells)
              + f"   ({time.perf_counter() - t0:.0f} s)", flush=True)
    if a.other_lab:
        rows = []
        for rgb in sorted(Path(a.other_lab).glob("*_rgb.jpg")):
            stem = rgb.name[:-len("_rgb.jpg")]
            frame = Frame(read_rgb(rgb), read_depth(rgb.with_name(f"{stem}_depth.png")), Intrinsics.primesense())
            cells = [cv2.resize(frame.rgb, (320, 240))]
            counts = []
            for name, m in models:
                lab = m.predict_frame(frame).labels
                counts.append(int((lab > 0).sum()))
                tile = np.ascontiguousarray(cv2.resize(overlay_labels(frame.rgb, lab), (320, 240),
                                                       interpolation=cv2.INTER_NEAREST))
                cv2.putText(tile, name, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
                cells.append(tile)
            rows.append(np.concatenate(cells, 1))
            print(f"{stem}: labelled pixels " + ", ".join(f"{n} {c}" for (n, _), c in zip(models, counts)))
        if a.picture and rows:
            cv2.imwrite(a.picture, cv2.cvtColor(np.concatenate(rows, 0), cv2.COLOR_RGB2BGR),
                        [cv2.IMWRITE_JPEG_QUALITY, 85])
            print(f"wrote {a.picture}")


if __name__ == "__main__":
    main()
