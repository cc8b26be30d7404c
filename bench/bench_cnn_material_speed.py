"""Inference time of the two-stream material CNN (thesis section 4.3, Fig. 4.1b) against the single CNN (Table 3.1).

Seconds per 640x480 frame through ``predict_frame`` (the input maps at the
working resolution, the network, the upsampled maps, the 3D points and, for
the two-stream network, the material map), both networks of the Table 3.1
widths (64, 128, 256) on Depth + SNorm, the input of Table 4.1; the material
stream has the same widths. The weights do not change the time: the networks
are fitted for 0 steps (their input statistics only). The issue's goal: the
two-stream network at most 0.15 s per frame on 2 cores.

    python bench/bench_cnn_material_speed.py [THREADS]
"""

import sys

import torch
from _common import print_time_table  # bench/_common.py

from shmp.cnn import CNNDetector, CNNMaterialDetector
from shmp.synthetic import render_tool_frame

threads = int(sys.argv[1]) if len(sys.argv) > 1 else 2
torch.set_num_threads(threads)
frames = [render_tool_frame(t, view=3, seed=7, companions=True) for t in ("mug_01", "hammer_01", "knife_01")]
common = dict(features="depth+snorm", n_steps=0, synthetic_fraction=1.0, synthetic_tools=("mug_01",), stat_frames=1,
              device="cpu")
models = {"CNN (Table 3.1)": CNNDetector(**common).fit(),
          "CNN + material (Fig. 4.1b)": CNNMaterialDetector(**common).fit()}
print(f"torch threads: {torch.get_num_threads()}; {len(frames) * 2} timed 640x480 frames each through predict_frame, "
      "after a warm-up\n")
print_time_table(models, frames, call="predict_frame")
