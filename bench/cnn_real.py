"""The affordance CNN trained on synthetic frames only, scored on the 47 shipped real frames, whose tools it never saw.

The network (Table 3.1 widths, all four input kinds of section 3.3) trains
on synthetic frames rendered during training from the *test* tools of
``category_split`` only; the 47 real frames are of its *training* tools, so
no tool of a scored frame was rendered, in any form. Nothing is fitted on
the real frames. Scores: mean F^w over the seven affordances of the
probability maps and of the one-hot label maps, on whole frames
(``full``) and under the authors' protocol, side by side.

    python bench/cnn_real.py STEPS OUT.npz     (checkpoints every 250 steps; rerun to resume)
"""

import json
import sys
import time
from pathlib import Path

from _common import real_scores  # bench/_common.py

from shmp.cnn import CNNDetector
from shmp.io import UMDDataset
from shmp.io.splits import load_split
from shmp.resources import REAL_SAMPLE

n_steps, out = int(sys.argv[1]), Path(sys.argv[2])
ckpt = out.with_name(out.name + ".ckpt.npz")
split = load_split("category_split")
real = UMDDataset(REAL_SAMPLE)
seen = set(split.test)
assert not seen & {r.tool for r in real.records}, "a real frame's tool is among the rendered ones"
t0 = time.time()
if not out.is_file():
    m = CNNDetector(n_steps=n_steps, batch_size=8, crop_size=96, synthetic_fraction=1.0,
                    synthetic_tools=sorted(seen), checkpoint=ckpt, checkpoint_every=250, eval_every=0,
                    device="auto", progress=True, random_state=0)
    m.fit(resume=ckpt if ckpt.is_file() else None)
    m.save(out)
m = CNNDetector.load(out)
t1 = time.time()
scores = real_scores(m, real, real.records)
rows = {protocol: {"proba": d["proba"]["mean"], "one_hot": d["one_hot"]["mean"]} for protocol, d in scores.items()}
print(json.dumps({"steps": n_steps, "train_s": round(t1 - t0, 1), "scores": rows}, indent=1))
