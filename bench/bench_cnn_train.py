"""A short single-thread training run of the affordance CNN (thesis section 3.5) and its held-out F^w.

Trains :class:`shmp.cnn.CNNDetector` (Table 3.1 widths, all four input
kinds) on synthetic frames rendered on the fly from the training tools of
the tiny preset (``category_split``), then scores the mean F^w (eq. 3.3,
whole frames) on one 160x120 frame of each of the 17 test tools, which it
never saw.

    python bench/bench_cnn_train.py STEPS [label|rank]
"""

import sys
import time

import torch

from shmp.cnn import CNNDetector, heldout_fmeasure
from shmp.io.splits import load_split
from shmp.synthetic import PRESETS, sample_frame

torch.set_num_threads(1)
n_steps = int(sys.argv[1]) if len(sys.argv) > 1 else 170
targets = sys.argv[2] if len(sys.argv) > 2 else "label"
split = load_split("category_split")
tiny = PRESETS["tiny"].tools
train_tools = tuple(t for t in tiny if t in split.train)
test_tools = tuple(t for t in tiny if t in split.test)
held = [sample_frame(t, seed=1000, size=(160, 120), view=0) for t in test_tools]
t0 = time.time()
m = CNNDetector(n_steps=n_steps, batch_size=4, crop_size=96, learning_rate=1e-3, synthetic_fraction=1.0,
                synthetic_tools=train_tools, stat_frames=8, device="cpu", eval_every=0, random_state=0,
                targets=targets)
m.fit()
t1 = time.time()
fw = heldout_fmeasure(m, held)
print(f"targets {targets}, {n_steps} steps: train {t1 - t0:.1f} s ({(t1 - t0) / n_steps:.2f} s/step), "
      f"loss {m.loss_curve_[:10].mean():.4f} -> {m.loss_curve_[-10:].mean():.4f}, "
      f"held-out F^w {fw:.3f} on {len(held)} frames of unseen tools (scoring {time.time() - t1:.1f} s)")
