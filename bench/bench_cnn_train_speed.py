"""Training throughput and memory of the affordance CNN, and the share of the float32 GEMM peak its convolutions reach.

Three measurements in one run, on the CPU threads torch has (2 here):

1. ``CNNDetector.fit`` (the path ``shmp train --method cnn`` calls) with the
   demo preset's network and batches (Table 3.1 widths, 8 crops of 96 x 96
   at the working resolution), half the crops from the 47 shipped real
   frames (augmented half the time) and half from synthetic frames rendered
   on the fly: seconds per step, crops per second, working-resolution frame
   equivalents per second (a 640 x 480 frame is 280 x 210 there), and the
   process's peak resident memory;
2. the network alone: forward and backward of one batch (the same shapes),
   its FLOPs counted from the layer shapes (a convolution's forward
   ``2 * C_in * k^2 * C_out * H_out * W_out``, its backward twice that, once
   for conv_1, whose input needs no gradient), as GFLOP/s;
3. the machine's float32 GEMM peak: the best ``torch.mm`` of square
   matrices of 1024, 2048 and 4096.

The ratio of (2) to (3) is the share of the GEMM peak the convolutions
reach; the ratio of (1)'s step time to (2)'s is what the data (rendering,
feature maps, augmentation) adds.

    python bench/bench_cnn_train_speed.py [STEPS]
"""

import resource
import sys
import time

import numpy as np
import torch

from shmp.cnn import CNNDetector, layer_shapes
from shmp.cnn.network import AffordanceCNN, CNNConfig
from shmp.io import UMDDataset
from shmp.io.splits import load_split
from shmp.resources import REAL_SAMPLE

n_steps = int(sys.argv[1]) if len(sys.argv) > 1 else 40
B, S = 8, 96
real = UMDDataset(REAL_SAMPLE)
frames = [real[i] for i in range(len(real))]

# 1. the public training path
times = []
t_last = [None]


def tick(info):
    now = time.perf_counter()
    if t_last[0] is not None:
        times.append(now - t_last[0])
    t_last[0] = now


m = CNNDetector(n_steps=n_steps, batch_size=B, crop_size=S, synthetic_fraction=0.5,
                synthetic_tools=load_split("category_split").train, device="cpu", eval_every=0, random_state=0)
t0 = time.perf_counter()
m.fit(frames, callback=tick)
fit_s = time.perf_counter() - t0
step = float(np.median(times[5:] if len(times) > 10 else times))
peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

# 2. the network alone, same shapes
cfg = CNNConfig(m.config_.in_channels, m.config_.widths, m.config_.n_outputs)
net = AffordanceCNN(cfg)
x = torch.randn(B, cfg.in_channels, S, S)
y = (torch.rand(B, 7, S, S) > 0.9).float()
opt = torch.optim.Adam(net.parameters(), lr=1e-3)
kernels = {"conv_1": 7, "conv_2": 5, "conv_3": 3, "conv_class": 1}
shapes = layer_shapes(cfg, (S, S))
c_in, flops = cfg.in_channels, 0
for name, (c, h, w) in shapes:
    if name in kernels:
        fwd = 2 * c_in * kernels[name] ** 2 * c * h * w
        # backward: the weights' gradient, and the input's except for conv_1 (its input needs none)
        flops += fwd * (2 if name == "conv_1" else 3)
    c_in = c
flops *= B


def net_step():
    opt.zero_grad(set_to_none=True)
    loss = torch.nn.functional.binary_cross_entropy_with_logits(net(x, output_size=(S, S)), y)
    loss.backward()
    opt.step()


for _ in range(3):
    net_step()
ts = []
for _ in range(10):
    t1 = time.perf_counter()
    net_step()
    ts.append(time.perf_counter() - t1)
net_s = float(np.median(ts))

# 3. the float32 GEMM peak: the best of square products of three sizes
peak = 0.0
for n in (1024, 2048, 4096):
    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b
    ts = []
    for _ in range(4):
        t1 = time.perf_counter()
        a @ b
        ts.append(time.perf_counter() - t1)
    peak = max(peak, 2 * n**3 / min(ts) / 1e9)

frame_px = 280 * 210
print(f"torch threads: {torch.get_num_threads()}; {n_steps} steps of {B} crops of {S} x {S} "
      f"(demo preset, widths {cfg.widths}); fit {fit_s:.1f} s in all\n")
print("| measurement | value |")
print("|---|---:|")
print(f"| training step, `CNNDetector.fit` (median) | {step:.3f} s |")
print(f"| crops per second | {B / step:.1f} |")
print(f"| 640x480-frame equivalents per second (280 x 210 at the working resolution) | "
      f"{B * S * S / frame_px / step:.2f} |")
print(f"| peak resident memory of the process | {peak_mb:.0f} MB |")
print(f"| network alone: forward + backward + Adam of one batch | {net_s:.3f} s ({flops / net_s / 1e9:.1f} GFLOP/s) |")
print(f"| float32 GEMM peak (torch.mm, best of 1024^2, 2048^2, 4096^2) | {peak:.1f} GFLOP/s |")
print(f"| convolutions' share of the GEMM peak | {flops / net_s / 1e9 / peak:.0%} |")
print(f"| data's share of a training step (rendering, maps, augmentation) | {max(0.0, 1 - net_s / step):.0%} |")
