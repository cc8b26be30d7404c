"""What the background costs on whole 640x480 frames, with and without the region of interest.

Synthetic whole frames (a tool on its board with markers, on a table, a wall behind) of tools the shipped
model never rendered, labelled by the shipped CNN and S-HMP models through ``predict_frame`` with
``roi=None`` (every pixel) and ``roi="auto"`` (the default of ``shmp predict``): mean F^w over the
affordances present (whole frames) and the pixels labelled an affordance off the tool per frame,
split into the board's sides and top (markers included) and the rest (table, rim, wall, floor).

    python bench/bench_whole_frames.py [N_FRAMES]      (default 12)
"""

from __future__ import annotations

import sys
import time

from _common import off_tool, whole_frames  # bench/_common.py

from shmp import load_estimator
from shmp.evaluation import Evaluation
from shmp.io.splits import load_split
from shmp.model.prediction import with_roi
from shmp.resources import CNN_MODEL, SHMP_MODEL
from shmp.synthetic.render import SCENE_PARTS


def main(n_frames: int = 12) -> None:
    split = load_split("category_split")
    models = []
    try:
        # the shipped CNN's base rendered the split's test tools: its unseen synthetic tools are the training ones
        models.append(("CNN (shipped)", load_estimator(CNN_MODEL), sorted(split.train)))
    except Exception as e:  # noqa: BLE001 - without torch only S-HMP is measured
        print(f"CNN not measured: {e}")
    # the shipped S-HMP model was trained on synthetic frames of the training tools: its unseen ones are the test tools
    models.append(("S-HMP (shipped)", load_estimator(SHMP_MODEL), sorted(split.test)))
    print(f"{'model':16s} {'roi':5s} {'F^w':>6s} {'off-tool px/frame':>18s} {'board':>8s} {'table/wall':>10s} "
          f"{'region=support-plane':>21s} {'s/frame':>8s}")
    for name, model, tools in models:
        frames = whole_frames(tools, n_frames, return_parts=True)
        for roi in (None, "auto"):
            m = with_roi(model, "none" if roi is None else roi)
            ev = Evaluation("full")
            off = board = rest = 0
            chosen = 0
            t0 = time.perf_counter()
            for frame, part in frames:
                pred = m.predict_frame(frame)
                ev.add(pred.labels, pred.proba, frame.labels, frame.ranks)
                lab = off_tool(pred.labels, frame.labels)
                off += int(lab.sum())
                board += int((lab & (part >= SCENE_PARTS.index("board_side")) & (part < len(SCENE_PARTS))).sum())
                rest += int((lab & (part >= 0) & (part < SCENE_PARTS.index("board_side"))).sum())
                chosen += pred.region == "support-plane"
            dt = (time.perf_counter() - t0) / len(frames)
            fw = ev.to_dict()["mean"]["fw"]
            print(f"{name:16s} {str(roi):5s} {fw:6.3f} {off / len(frames):18.0f} {board / len(frames):8.0f} "
                  f"{rest / len(frames):10.0f} {chosen:>14d} / {len(frames):<4d} {dt:8.3f}", flush=True)


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 12)
