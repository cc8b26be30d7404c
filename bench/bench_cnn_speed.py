"""Inference time of the affordance CNN on a 640x480 frame, beside the shipped S-HMP model, through the public API.

``model.predict_proba(frame)``: the raw feature maps of section 3.3 at the
working resolution, the network of Table 3.1 and the upsampled maps, on the
CPU threads torch has (2 here), against the shipped S-HMP model
(``shmp.resources.SHMP_MODEL``) on the same frames in the same run. The
weights do not change the time: without an argument the CNN is a network of
the default widths fitted for 0 steps.

    python bench/bench_cnn_speed.py [CNN_MODEL]
"""

import sys

import torch
from _common import print_time_table  # bench/_common.py

import shmp
from shmp.cnn import CNNDetector
from shmp.resources import SHMP_MODEL
from shmp.synthetic import sample_frame

frames = [sample_frame(t, seed=7, size=(640, 480), view=0) for t in ("mug_01", "hammer_01", "knife_01")]
if len(sys.argv) > 1:
    cnn = shmp.load_estimator(sys.argv[1])
else:
    cnn = CNNDetector(n_steps=0, synthetic_fraction=1.0, stat_frames=2, device="cpu").fit()
models = {"CNN (Table 3.1)": cnn, "S-HMP (shipped)": shmp.load_estimator(SHMP_MODEL)}
print(f"torch threads: {torch.get_num_threads()}; {len(frames) * 2} timed 640x480 frames each, after a warm-up\n")
print_time_table(models, frames, call="predict_proba", digits=1)
