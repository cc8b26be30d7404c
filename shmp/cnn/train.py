"""Training the affordance CNN (thesis section 3.5): an endless seeded stream of crops, BCE loss, Adam.

The thesis gives the network and its inputs but not how it was trained;
everything below that is not Table 3.1 or section 3.5 is our choice and is
stated where it is made.

Data (:class:`CropStream`): every batch is a pure function of
``(seed, step)``, so that a resumed run draws exactly the batches an
uninterrupted one would, with nothing but the step to remember. Each crop
comes from

* a synthetic frame rendered on the fly (probability
  ``synthetic_fraction``) by :func:`shmp.synthetic.render_tool_frame`:
  a training tool, a turntable view and a render seed drawn from the
  batch's generator, so the domain randomisation (appearance, lights, pose,
  sensor) differs on every draw and no two epochs see the same frames; it is
  rendered directly at the working resolution;
* or a given (real) frame, with probability ``augment_fraction`` replaced
  by a random copy of :func:`shmp.io.augment.random_augment` (turn, mirror,
  scale, light).

A crop of ``crop_size`` pixels at the working resolution
(:func:`shmp.cnn.inputs.working_frame`) is centred, with probability
``positive_fraction``, on a pixel of some affordance, else anywhere (the
tools fill 2 % of a 280 x 210 turntable frame). Its input maps are computed
on the crop plus a margin of :data:`MARGIN` pixels, so that the normals,
curvatures and the depth de-meaning see what they see in a whole frame. A
frame smaller than the crop is padded (edge values in, no loss there).

Targets and loss: one binary map per affordance, ``labels == k`` (the
top-ranked affordance, what F^w scores), and the mean over the crop's pixels
and the seven outputs of the binary cross-entropy with logits: independent
logistic outputs, as Table 3.1's sigmoid layer. Background pixels (label 0,
the board, the table and missing depth) are negatives of all seven outputs;
there is no background output. ``targets="rank"`` instead trains on the rank
maps: affordance ``k`` at a pixel where it has rank ``r`` gets the soft target
``2^-(r - 1)`` (the rank weights of eq. 3.4), so secondary affordances are
half-positives; the thesis is silent on this. Measured with
``python bench/bench_cnn_train.py 170 label`` (and ``rank``): one thread,
170 steps of 4 crops of synthetic frames of the tiny preset's training
tools, about 2 minutes; mean F^w on one frame of each of the 17 unseen test
tools 0.329 with ``label`` targets, 0.288 with ``rank``, so ``label`` is the
default.

Optimiser: Adam, learning rate warmed up linearly over the first 5 % of the
steps, then a cosine decay to 5 % of it (a pure function of the step).

Chapter 4 (``extended``, ``materials``): with ``extended`` the synthetic
frames are those of the extended dataset of section 4.4.1 (``shmp generate
--extended``): the material-aware sensor (dropouts and noise on metal and
dark surfaces), a non-tool object of ``synthetic_objects`` rendered alone
on the turntable for a share ``object_fraction`` of the synthetic draws
(affordance 0 everywhere: the "no affordance" pixels) and, beside a tool,
the non-tool object the generator lays there when it is one of
``synthetic_objects`` (so no held-out object is ever rendered). With
``materials`` every crop also carries its RGB (three more input channels,
:func:`shmp.cnn.inputs.input_stack`) and its material ids (int64, ``-1``
where the frame has no material labels, e.g. a real UMD frame, and in the
padding): the targets of the material stream (:func:`material_loss`).
"""

from __future__ import annotations

import math

import numpy as np
from tqdm.auto import tqdm

from shmp.cnn._torch import require_torch
from shmp.cnn.inputs import WORKING_FOCAL, input_channels, input_stack, working_frame
from shmp.core.errors import ConfigError, DataError
from shmp.core.labels import N_AFFORDANCES
from shmp.io.augment import Augmentation, random_augment
from shmp.io.frame import Frame
from shmp.synthetic import data_options, render_tool_frame
from shmp.synthetic.scenes import turntable_companions
from shmp.synthetic.sensor import SENSORS
from shmp.synthetic.support import SUPPORTS

#: The sensors a capture-condition frame draws from (:data:`~shmp.synthetic.sensor.SENSORS`).
SENSOR_NAMES = tuple(SENSORS)

__all__ = ["CropStream", "TARGETS", "MARGIN", "learning_rate_at", "fit_network", "optimizer_arrays",
           "load_optimizer_arrays", "affordance_loss", "material_loss", "IGNORE_MATERIAL"]

#: ``label``: binary maps ``labels == k``; ``rank``: soft targets ``2^-(r - 1)`` of the rank maps.
TARGETS = ("label", "rank")
#: Pixels around a crop whose maps are computed with it (the de-meaning box's half side and more).
MARGIN = 32
#: Turntable views the synthetic stream draws from (the ``umd`` preset's).
N_VIEWS = 300
#: Material target of a pixel without a material label (no loss there).
IGNORE_MATERIAL = -1


def target_maps(frame: Frame, targets: str = "label") -> np.ndarray:
    """Float32 (7, H, W) training targets of a labelled frame (see the module notes)."""
    lab = frame.labels
    if targets == "rank" and frame.ranks is not None:
        r = np.moveaxis(frame.ranks, 2, 0).astype(np.float32)
        return np.where((r >= 1) & (r <= 8), np.exp2(-(r - 1)), 0.0).astype(np.float32)
    return np.stack([lab == k for k in range(1, N_AFFORDANCES + 1)]).astype(np.float32)


def _crop(frame: Frame, y0: int, x0: int, y1: int, x1: int) -> Frame:
    """The sub-frame rows ``y0:y1``, columns ``x0:x1`` (inside the frame)."""
    s = np.s_[y0:y1, x0:x1]
    return Frame(np.ascontiguousarray(frame.rgb[s]), np.ascontiguousarray(frame.depth[s]),
                 frame.intrinsics.cropped(x0, y0),
                 None if frame.labels is None else np.ascontiguousarray(frame.labels[s]),
                 None if frame.ranks is None else np.ascontiguousarray(frame.ranks[s]), frame.id,
                 None if frame.materials is None else np.ascontiguousarray(frame.materials[s]))


class CropStream:
    """Endless, seeded training batches of input stacks and targets (see the module notes).

    Parameters
    ----------
    frames : sequence of Frame
        Labelled frames (real ones, any resolution); may be empty when
        ``synthetic_fraction`` is 1.
    kinds : tuple of str
        Input kinds (:func:`shmp.cnn.inputs.resolve_kinds`).
    synthetic_tools : sequence of str
        Tools the synthetic stream renders (empty: none).
    synthetic_fraction : float
        Share of crops from synthetic frames.
    augment_fraction : float
        Share of the given frames' crops taken from an augmented copy.
    augmentation : Augmentation or None
        Ranges of :func:`shmp.io.augment.random_augment`.
    crop_size : int
        Side of a crop at the working resolution.
    batch_size : int
    positive_fraction : float
        Share of crops centred on an affordance pixel.
    targets : {"label", "rank"}
    randomize : str
        Domain randomisation level of the synthetic frames.
    seed : int
    focal : float
        Focal length of the working resolution.

    cache_bytes : int or None
        At most this many bytes of cached input stacks (None: no bound).
    extended : bool, default False
        Render the extended data of chapter 4 (module notes).
    synthetic_objects : sequence of str, default ()
        Non-tool objects the extended stream may render (alone, or beside a tool).
    object_fraction : float, default 0.0
        Share of the extended stream's synthetic draws that show an object alone.
    materials : bool, default False
        Crops carry RGB channels and material targets (module notes).
    part_ranges : PartRanges or None, default None
        Part sizes of the rendered tools (None: the catalogue's ranges).
    capture_fraction : float, default 0.0
        Share of the synthetic frames rendered under a capture condition
        drawn uniformly from every support (:data:`~shmp.synthetic.support.SUPPORTS`:
        the board, a folded cloth or towel) and sensor
        (:data:`~shmp.synthetic.sensor.SENSORS`: Kinect-like, close-range
        time of flight, and the other-lab sensor whose depth misses thin
        parts and ripples), instead of the UMD captures' board and Kinect.

    Notes
    -----
    The working-resolution input stacks of the un-augmented given frames
    are cached (``4 * channels * pixels`` bytes a frame at the working
    resolution) until ``cache_bytes`` is reached; the frames beyond it are
    computed again at every draw, on the crop and its margin only.
    """

    def __init__(self, frames, kinds, *, synthetic_tools=(), synthetic_fraction=0.5, augment_fraction=0.5,
                 augmentation=None, crop_size=96, batch_size=8, positive_fraction=0.8, targets="label",
                 randomize="default", seed=0, focal=WORKING_FOCAL, cache_bytes=None, extended=False,
                 synthetic_objects=(), object_fraction=0.0, materials=False, part_ranges=None,
                 capture_fraction=0.0):
        self.frames = frames
        self.kinds = tuple(kinds)
        self.synthetic_tools = tuple(synthetic_tools)
        self.synthetic_fraction = float(synthetic_fraction)
        self.augment_fraction = float(augment_fraction)
        self.augmentation = augmentation if augmentation is not None else Augmentation()
        self.crop_size = int(crop_size)
        self.batch_size = int(batch_size)
        self.positive_fraction = float(positive_fraction)
        self.targets = targets
        self.randomize = randomize
        self.seed = int(seed)
        self.focal = float(focal)
        if targets not in TARGETS:
            raise ConfigError(f"targets must be one of {TARGETS}, got {targets!r}")
        if len(frames) == 0 and (self.synthetic_fraction < 1 or not self.synthetic_tools):
            raise DataError(None, "no training frames: give frames, or synthetic tools with synthetic_fraction 1")
        if self.synthetic_fraction > 0 and not self.synthetic_tools:
            raise ConfigError("synthetic_fraction > 0 needs synthetic tools to render")
        self.extended = bool(extended)
        self.synthetic_objects = tuple(synthetic_objects)
        self.object_fraction = float(object_fraction) if self.synthetic_objects else 0.0
        self.materials = bool(materials)
        self.part_ranges = part_ranges
        self.capture_fraction = float(capture_fraction)
        self.sensor = data_options(extended=self.extended).sensor_model()
        self.cache_bytes = None if cache_bytes is None else int(cache_bytes)
        self._cache = {}
        self._cached_bytes = 0

    def rng(self, step: int, stream: int = 0) -> np.random.Generator:
        """The generator of batch ``step`` (``stream`` 1 is the input statistics')."""
        return np.random.default_rng([self.seed, int(stream), int(step)])

    def draw_frame(self, rng: np.random.Generator):
        """One training frame at the working resolution and its cache key (None: not cached)."""
        synth = rng.uniform() < self.synthetic_fraction
        tool = self.synthetic_tools[int(rng.integers(len(self.synthetic_tools)))] if self.synthetic_tools else None
        view = int(rng.integers(N_VIEWS))
        rseed = int(rng.integers(2**31 - 1))
        i = int(rng.integers(len(self.frames))) if len(self.frames) else -1
        aug = rng.uniform() < self.augment_fraction
        aseed = int(rng.integers(2**63 - 1))
        if self.extended:  # drawn after the rest, so that the plain stream's draws stay as they were
            obj = rng.uniform() < self.object_fraction
            k = int(rng.integers(max(len(self.synthetic_objects), 1)))
            if synth and obj:
                tool = self.synthetic_objects[k]
        capture = None
        if self.capture_fraction > 0:  # drawn last, so that the streams without it keep their draws
            cap = rng.uniform() < self.capture_fraction
            pick = (SUPPORTS[int(rng.integers(len(SUPPORTS)))], SENSOR_NAMES[int(rng.integers(len(SENSOR_NAMES)))])
            capture = pick if cap else None
        if synth:
            return working_frame(self._render(tool, view, rseed, capture), self.focal), None
        frame = self.frames[i]
        if not isinstance(frame, Frame) or frame.labels is None:
            raise DataError(None, f"training item {i} is not a labelled shmp.io.Frame")
        if aug:
            return working_frame(random_augment(frame, np.random.default_rng(aseed), self.augmentation),
                                 self.focal), None
        return working_frame(frame, self.focal), i

    def _render(self, tool: str, view: int, rseed: int, capture=None) -> Frame:
        """A synthetic frame of ``tool`` (or object), at the working resolution's size; ``capture``, a
        ``(support, sensor)`` pair, or None for the board and the stream's own sensor."""
        size = (round(640 * self.focal / 570.3), round(480 * self.focal / 570.3))
        support, name = capture or ("board", None)
        sensor = self.sensor if name is None else data_options(extended=self.extended, sensor=name).sensor_model()
        companions = False
        if self.extended:
            allowed = set(self.synthetic_objects)
            companions = bool(allowed) and all(o in allowed for o in turntable_companions(tool, rseed))
        return render_tool_frame(tool, view, N_VIEWS, rseed, size, sensor=sensor, randomize=self.randomize,
                                 companions=companions, part_ranges=self.part_ranges, support=support)

    def _stack(self, frame, key, box):
        """Input maps of ``frame`` on ``box = (y0, x0, y1, x1)`` (cached whole for a given frame)."""
        y0, x0, y1, x1 = box
        if key is not None and key not in self._cache:
            need = 4 * input_channels(self.kinds, self.materials) * frame.shape[0] * frame.shape[1]
            if self.cache_bytes is None or self._cached_bytes + need <= self.cache_bytes:
                self._cache[key] = input_stack(frame, self.kinds, self.materials)
                self._cached_bytes += self._cache[key].nbytes
        if key is not None and key in self._cache:
            return self._cache[key][:, y0:y1, x0:x1]
        if y1 is None:  # a whole frame
            return input_stack(frame, self.kinds, self.materials)
        h, w = frame.shape
        Y0, X0 = max(0, y0 - MARGIN), max(0, x0 - MARGIN)
        Y1, X1 = min(h, y1 + MARGIN), min(w, x1 + MARGIN)
        st = input_stack(_crop(frame, Y0, X0, Y1, X1), self.kinds, self.materials)
        return st[:, y0 - Y0:y1 - Y0, x0 - X0:x1 - X0]

    def crop(self, rng: np.random.Generator):
        """One training crop: inputs (C, s, s), targets (7, s, s) and loss mask (s, s), float32; with
        ``materials`` also the material targets (s, s) int64 (:data:`IGNORE_MATERIAL` where unknown)."""
        frame, key = self.draw_frame(rng)
        s = self.crop_size
        h, w = frame.shape
        pos = np.flatnonzero(frame.labels.ravel() > 0)
        centre_pos = rng.uniform() < self.positive_fraction
        pick = rng.integers(max(len(pos), 1))
        anywhere = rng.integers(h * w)
        c = int(pos[pick]) if centre_pos and len(pos) else int(anywhere)
        cy, cx = divmod(c, w)
        y0 = int(np.clip(cy - s // 2, 0, max(h - s, 0)))
        x0 = int(np.clip(cx - s // 2, 0, max(w - s, 0)))
        y1, x1 = min(h, y0 + s), min(w, x0 + s)
        x = self._stack(frame, key, (y0, x0, y1, x1))
        t = target_maps(_crop(frame, y0, x0, y1, x1), self.targets)
        m = np.ones((y1 - y0, x1 - x0), dtype=np.float32)
        ph, pw = s - (y1 - y0), s - (x1 - x0)
        if ph or pw:
            pad = ((0, ph), (0, pw))
            x = np.pad(x, ((0, 0),) + pad, mode="edge")
            t = np.pad(t, ((0, 0),) + pad)
            m = np.pad(m, pad)
        if not self.materials:
            return x, t, m
        if frame.materials is None:
            mt = np.full((s, s), IGNORE_MATERIAL, np.int64)
        else:
            mt = np.pad(frame.materials[y0:y1, x0:x1].astype(np.int64), ((0, ph), (0, pw)),
                        constant_values=IGNORE_MATERIAL)
        return x, t, m, mt

    def batch(self, step: int):
        """Batch ``step``: inputs (B, C, s, s), targets (B, 7, s, s), mask (B, s, s), float32 numpy; with
        ``materials`` also the material targets (B, s, s), int64."""
        rng = self.rng(step)
        crops = [self.crop(rng) for _ in range(self.batch_size)]
        return tuple(np.stack(a) for a in zip(*crops))

    def stat_stacks(self, n_synthetic: int):
        """Input stacks the standardisation is computed on: every given frame (whole) and ``n_synthetic``
        synthetic frames (whole), at the working resolution."""
        for i in range(len(self.frames)):
            yield self._stack(working_frame(self.frames[i], self.focal), i, (0, 0, None, None))
        if self.synthetic_tools:
            rng = self.rng(0, stream=1)
            for j in range(int(n_synthetic)):
                tool = self.synthetic_tools[j % len(self.synthetic_tools)]
                fr = self._render(tool, int(rng.integers(N_VIEWS)), int(rng.integers(2**31 - 1)))
                yield input_stack(working_frame(fr, self.focal), self.kinds, self.materials)


def learning_rate_at(step: int, n_steps: int, base: float, warmup: float = 0.05, final: float = 0.05) -> float:
    """Linear warm-up over ``warmup * n_steps`` steps, then cosine decay from ``base`` to ``final * base``."""
    nw = max(1, int(round(warmup * n_steps)))
    if step < nw:
        return base * (step + 1) / nw
    t = (step - nw) / max(1, n_steps - nw)
    return base * (final + (1 - final) * 0.5 * (1 + math.cos(math.pi * min(t, 1.0))))


def optimizer_arrays(opt) -> dict:
    """Adam's state as numpy arrays: ``optim/<i>/exp_avg``, ``exp_avg_sq``, ``step`` per parameter."""
    out = {}
    for i, st in opt.state_dict()["state"].items():
        for k, v in st.items():
            out[f"optim/{int(i)}/{k}"] = v.detach().cpu().numpy() if hasattr(v, "detach") else np.asarray(v)
    return out


def load_optimizer_arrays(opt, arrays: dict) -> None:
    """Restore :func:`optimizer_arrays` into ``opt`` (same parameters, same order)."""
    t = require_torch()
    sd = opt.state_dict()
    state = {}
    for name, a in arrays.items():
        parts = name.split("/")
        if len(parts) != 3 or parts[0] != "optim":
            continue
        state.setdefault(int(parts[1]), {})[parts[2]] = t.from_numpy(np.array(a))
    n_params = sum(len(g["params"]) for g in sd["param_groups"])
    if state and sorted(state) != list(range(n_params)):
        raise ConfigError(f"optimizer state for parameters {sorted(state)}, the network has {n_params}")
    sd["state"] = state
    opt.load_state_dict(sd)


def affordance_loss(net, x, y, m):
    """The loss of section 3.5's network: binary cross-entropy of the 7 logits, averaged over the labelled
    crop pixels (``m``) and the outputs."""
    t = require_torch()
    logits = net(x, output_size=x.shape[2:])
    bce = t.nn.functional.binary_cross_entropy_with_logits(logits, y, reduction="none")
    return (bce.mean(dim=1) * m).sum() / m.sum().clamp_min(1.0)


def material_loss(weight: float = 1.0):
    """The loss of the two-stream network (thesis section 4.3), ``loss(net, x, y, m, materials)``.

    :func:`affordance_loss` on the final ``y_A``, plus ``weight`` times the
    auxiliary pixel-wise softmax cross-entropy of the material logits ``y_M``
    against the material ids, averaged over the pixels that have one (ids
    :data:`IGNORE_MATERIAL` add nothing; a batch without any adds 0).
    """
    t = require_torch()
    w = float(weight)

    def loss(net, x, y, m, materials):
        out = net.streams(x, output_size=x.shape[2:])
        bce = t.nn.functional.binary_cross_entropy_with_logits(out["affordance"], y, reduction="none")
        la = (bce.mean(dim=1) * m).sum() / m.sum().clamp_min(1.0)
        ce = t.nn.functional.cross_entropy(out["material"], materials, ignore_index=IGNORE_MATERIAL,
                                           reduction="sum")
        n = (materials != IGNORE_MATERIAL).sum().clamp_min(1)
        return la + w * ce / n

    return loss


def fit_network(net, stream: CropStream, mean, std, *, n_steps: int, learning_rate: float = 1e-3,
                weight_decay: float = 0.0, device=None, start_step: int = 0, optimizer_state=None,
                checkpoint=None, checkpoint_every: int = 0, evaluate=None, eval_every: int = 0,
                callback=None, progress: bool = False, losses=None, loss=None):
    """Train ``net`` in place on ``stream`` from ``start_step`` to ``n_steps``.

    Parameters
    ----------
    net : AffordanceCNN
    stream : CropStream
    mean, std : ndarray, shape (C,)
        The input standardisation (stored in the model).
    n_steps : int
        Total optimiser steps of the run (the schedule's length).
    learning_rate, weight_decay : float
        Adam's base learning rate (:func:`learning_rate_at`) and L2 weight decay.
    device : torch.device
    start_step : int
        Steps already done (a resumed run), with ``optimizer_state`` the
        arrays of :func:`optimizer_arrays` saved then.
    checkpoint : callable(step, optimizer, losses), optional
        Called after every ``checkpoint_every`` steps and after the last.
    evaluate : callable(step) -> float, optional
        Held-out F^w, every ``eval_every`` steps and after the last.
    callback : callable(dict) -> bool or None, optional
        Called after every step with ``step``, ``loss``, ``lr`` and
        ``fw`` (held-out F^w or None); returning ``False`` stops the run
        (as a kill would: the state is whatever was last checkpointed).
    progress : bool
        A tqdm bar with the loss and the held-out F^w.
    losses : list of float, optional
        The losses of the steps before ``start_step`` (a resumed run).
    loss : callable(net, x, *targets) -> tensor, optional
        The loss of a batch: ``x`` the standardised inputs, ``targets`` the
        rest of :meth:`CropStream.batch` as tensors on the device (default
        :func:`affordance_loss`; :func:`material_loss` for the two-stream net).

    Returns
    -------
    losses : list of float
        The training loss of every step, from the first.
    stopped : bool
        The callback stopped the run before ``n_steps``.
    """
    t = require_torch()

    loss_fn = affordance_loss if loss is None else loss
    dev = device if device is not None else t.device("cpu")
    net.to(dev)
    net.train()
    mean_t = t.from_numpy(np.asarray(mean, np.float32).reshape(1, -1, 1, 1)).to(dev)
    std_t = t.from_numpy(np.asarray(std, np.float32).reshape(1, -1, 1, 1)).to(dev)
    opt = t.optim.Adam(net.parameters(), lr=learning_rate, weight_decay=weight_decay)
    if optimizer_state:
        load_optimizer_arrays(opt, optimizer_state)
    losses, fw, ema = list(losses or []), None, None
    bar = tqdm(total=n_steps, initial=start_step, desc="train CNN", unit="step", disable=not progress)
    stopped = False
    try:
        for step in range(start_step, n_steps):
            lr = learning_rate_at(step, n_steps, learning_rate)
            for g in opt.param_groups:
                g["lr"] = lr
            x, *targets = stream.batch(step)
            x = (t.from_numpy(x).to(dev) - mean_t) / std_t
            value = loss_fn(net, x, *(t.from_numpy(a).to(dev) for a in targets))
            opt.zero_grad(set_to_none=True)
            value.backward()
            opt.step()
            lv = float(value.detach())
            losses.append(lv)
            ema = lv if ema is None else 0.95 * ema + 0.05 * lv
            done = step + 1
            if checkpoint is not None and checkpoint_every and (done % checkpoint_every == 0 or done == n_steps):
                net.eval()
                checkpoint(done, opt, losses)
                net.train()
            if evaluate is not None and eval_every and (done % eval_every == 0 or done == n_steps):
                net.eval()
                fw = float(evaluate(done))
                net.train()
            bar.update(1)
            bar.set_postfix(loss=f"{ema:.4f}", fw="-" if fw is None else f"{fw:.3f}", refresh=False)
            if callback is not None and callback({"step": done, "loss": lv, "lr": lr, "fw": fw}) is False:
                stopped = done < n_steps
                break
    finally:
        bar.close()
        net.eval()
    return losses, stopped
