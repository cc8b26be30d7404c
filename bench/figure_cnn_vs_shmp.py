"""A picture: real frames labelled by the CNN and by the shipped S-HMP model, beside the ground truth.

    python bench/figure_cnn_vs_shmp.py CNN_MODEL OUT.jpg [N]

Rows: N of the 47 shipped real frames (one per category first); columns: RGB,
ground truth, the CNN (``CNN_MODEL``, e.g. from ``bench/cnn_real.py``),
the shipped S-HMP model (``shmp.resources.SHMP_MODEL``). The shipped
model's softmax temperature was fitted on these 47 frames; the CNN never saw
their tools.
"""

import sys

import cv2
import numpy as np
from _common import tile  # bench/_common.py

import shmp
from shmp.experiments.plots import overlay_labels
from shmp.io import UMDDataset
from shmp.resources import REAL_SAMPLE, SHMP_MODEL

cnn_path, out = sys.argv[1], sys.argv[2]
n = int(sys.argv[3]) if len(sys.argv) > 3 else 8
models = {"CNN": shmp.load_estimator(cnn_path), "S-HMP (shipped)": shmp.load_estimator(SHMP_MODEL)}
ds = UMDDataset(REAL_SAMPLE)
picks, seen = [], set()
for i, r in enumerate(ds.records):
    if r.category not in seen:
        seen.add(r.category)
        picks.append(i)
picks = picks[:n]
side = (200, 200)
rows = []
for i in picks:
    f = ds[i]
    cells = [tile(f.rgb, f.id.tool, side, cv2.INTER_NEAREST), tile(overlay_labels(f.rgb, f.labels), "ground truth", side, cv2.INTER_NEAREST)]
    for name, m in models.items():
        cells.append(tile(overlay_labels(f.rgb, m.predict(f)), name, side, cv2.INTER_NEAREST))
    rows.append(np.concatenate(cells, 1))
grid = np.concatenate(rows, 0)
cv2.imwrite(out, cv2.cvtColor(grid, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 85])
print(f"wrote {out}: {len(picks)} frames x (RGB, ground truth, {', '.join(models)})")
