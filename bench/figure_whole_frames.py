"""A picture: whole 640x480 frames labelled by the shipped models, every pixel and the region of interest.

    python bench/figure_whole_frames.py OUT.jpg [N]      (default 4 frames)

Rows: N synthetic whole frames (a tool on its board with markers, on a table, a wall behind; seed 7:
instances and scenes no shipped model trained on; the same frames as ``bench/bench_whole_frames.py``);
columns: RGB, ground truth, the shipped CNN labelling every pixel (``shmp predict --roi none``), the
shipped CNN with ``--roi auto`` (the default of ``shmp predict``), the shipped S-HMP model with
``--roi auto``. Each tile says how many pixels it labels off the tool.
"""

import sys

import cv2
import numpy as np
from _common import off_tool, tile, whole_frames  # bench/_common.py

from shmp import load_estimator
from shmp.experiments.plots import overlay_labels
from shmp.io.splits import load_split
from shmp.model.prediction import with_roi
from shmp.resources import CNN_MODEL, SHMP_MODEL

out = sys.argv[1]
n = int(sys.argv[2]) if len(sys.argv) > 2 else 4
cnn, shmp_model = load_estimator(CNN_MODEL), load_estimator(SHMP_MODEL)
columns = {"CNN, --roi none": with_roi(cnn, "none"), "CNN, --roi auto": with_roi(cnn, "auto"),
           "S-HMP, --roi auto": with_roi(shmp_model, "auto")}
frames = whole_frames(sorted(load_split("category_split").train), n)
size = (320, 240)


rows = []
for f in frames:
    cells = [tile(f.rgb, f.id.tool, size), tile(overlay_labels(f.rgb, f.labels), "ground truth", size)]
    for name, m in columns.items():
        labels = m.predict_frame(f).labels
        cells.append(tile(overlay_labels(f.rgb, labels), f"{name}: {int(off_tool(labels, f.labels).sum())} px off", size))
    rows.append(np.concatenate(cells, 1))
cv2.imwrite(out, cv2.cvtColor(np.concatenate(rows, 0), cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 85])
print(f"wrote {out}: {len(frames)} frames x (RGB, ground truth, {', '.join(columns)})")
