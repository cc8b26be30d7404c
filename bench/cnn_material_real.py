"""Table 4.1 on real frames: the CNN against the two-stream CNN with material cues, on tools neither saw.

Both networks (Depth + SNorm, the input of Table 4.1) train on synthetic frames
of the extended data only (``extended=True``: per-pixel materials, the
material-aware sensor, non-tool objects alone and beside the tools), rendered
during training from the generator's tools that no real frame shows (the test
side of ``category_split``), for the same number of steps with the same seed.
Nothing is fitted on the real frames, so each of the 47 shipped real frames is
scored by networks that never saw its tool in any form; no fold is needed.

Scores: mean and per-affordance F^w of the probability maps and of the one-hot
label maps, on whole frames and under the authors' protocol, side by side;
cut on the knives' frames (a knife's metal blade is what the material stream
is for). A picture of the two-stream network's material maps on real frames
is written beside the JSON.

    python bench/cnn_material_real.py STEPS OUT_DIR [picture]   (checkpoints every 250 steps; rerun to resume;
                                                                 picture: only redraw the picture)
"""

import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np
from _common import real_scores  # bench/_common.py

from shmp.cnn import CNNDetector, CNNMaterialDetector
from shmp.core.labels import AFFORDANCES, MATERIAL_COLORS, MATERIAL_NAMES
from shmp.experiments.plots import overlay_labels
from shmp.io import UMDDataset
from shmp.io.splits import load_split
from shmp.outputs.files import colorize_materials
from shmp.resources import REAL_SAMPLE

n_steps, out = int(sys.argv[1]), Path(sys.argv[2])
out.mkdir(parents=True, exist_ok=True)
split = load_split("category_split")
real = UMDDataset(REAL_SAMPLE)
seen = set(split.test)
assert not seen & {r.tool for r in real.records}, "a real frame's tool is among the rendered ones"
common = dict(features="depth+snorm", n_steps=n_steps, batch_size=8, crop_size=96, synthetic_fraction=1.0,
              synthetic_tools=sorted(seen), extended=True, checkpoint_every=250, eval_every=0, device="auto",
              progress=True, random_state=0)
models, seconds = {}, {}
for name, cls in (("CNN", CNNDetector), ("CNN + material", CNNMaterialDetector)):
    path = out / ("cnn.npz" if cls is CNNDetector else "cnn_material.npz")
    ckpt = path.with_name(path.name + ".ckpt.npz")
    t0 = time.time()
    if not path.is_file():
        m = cls(**common, checkpoint=ckpt)
        m.fit(resume=ckpt if ckpt.is_file() else None)
        m.save(path)
        seconds[name] = round(time.time() - t0, 1)
    models[name] = cls.load(path)


def score(model, records):
    res = {}
    for protocol, d in real_scores(model, real, records).items():
        res[protocol] = {kind: {"mean": d[kind]["mean"]["fw"], **{a: d[kind]["affordances"][a]["fw"] for a in AFFORDANCES}}
                         for kind in ("proba", "one_hot")}
    return res


picture_only = len(sys.argv) > 3 and sys.argv[3] == "picture"
knives = [r for r in real.records if r.category in ("knife", "saw", "scissors", "shears")]
if not picture_only:
    rows = {name: {"all": score(m, real.records), "cutting tools": score(m, knives)} for name, m in models.items()}
    report = {"steps": n_steps, "train_s": seconds, "n_frames": len(real.records),
              "cutting_tools": sorted(r.stem for r in knives), "scores": rows}
    (out / "scores.json").write_text(json.dumps(report, indent=1))
    print(json.dumps(report, indent=1))

# the picture: RGB, ground truth, CNN, CNN + material (affordances), its material map; one frame per category
side, picks, cats = 180, [], set()
for r in real.records:
    if r.category not in cats:
        cats.add(r.category)
        picks.append(r)


def tile(img, text):
    t = np.ascontiguousarray(cv2.resize(img, (side, side), interpolation=cv2.INTER_AREA))
    cv2.putText(t, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
    return t


grid = []
for r in picks[:10]:
    f = real.load_labelled(r)
    two = models["CNN + material"]
    cells = [tile(f.rgb, r.tool), tile(overlay_labels(f.rgb, f.labels), "ground truth"),
             tile(overlay_labels(f.rgb, models["CNN"].predict(f)), "CNN"),
             tile(overlay_labels(f.rgb, two.predict(f)), "CNN + material"),
             tile(colorize_materials(two.predict_materials(f), legend=False), "materials")]
    grid.append(np.concatenate(cells, 1))
# one legend of the material colours under the grid
legend = np.full((44, grid[0].shape[1], 3), 255, np.uint8)
for k, name in enumerate(MATERIAL_NAMES[1:]):
    x, y = 8 + (k % 5) * (legend.shape[1] // 5), 6 + (k // 5) * 20
    cv2.rectangle(legend, (x, y), (x + 14, y + 14), tuple(int(c) for c in MATERIAL_COLORS[k + 1]), -1)
    cv2.putText(legend, name, (x + 20, y + 12), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
img = np.concatenate(grid + [legend], 0)
cv2.imwrite(str(out / "real_material_maps.jpg"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 85])
print(f"wrote {out / 'real_material_maps.jpg'}")
