"""The affordance CNN as a scikit-learn style estimator (thesis section 3.5).

:class:`CNNDetector`: ``__init__`` stores parameters, ``fit(frames)`` trains
the network of Table 3.1 (:mod:`shmp.cnn.network`) on the input stack of
section 3.3 (:mod:`shmp.cnn.inputs`) with the stream and loop of
:mod:`shmp.cnn.train`; ``predict_proba(frame)`` returns HxWx8 float32 maps as
:meth:`shmp.srf.SRFDetector.predict_proba` does, ``predict`` the label map,
``predict_frame`` a :class:`shmp.model.Prediction`, and ``save`` / ``load``
the no-pickle model file (:mod:`shmp.cnn.file`).
"""

from __future__ import annotations

import copy

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.special import expit
from sklearn.base import BaseEstimator
from sklearn.utils.validation import check_is_fitted

from shmp.cnn._torch import require_torch, resolve_device
from shmp.cnn.file import read_cnn, training_params, write_cnn
from shmp.cnn.inputs import (
    WORKING_FOCAL,
    channel_stats,
    input_channels,
    input_stack,
    resolve_kinds,
    standardize,
    working_frame,
)
from shmp.cnn.network import MIN_INPUT, AffordanceCNN, CNNConfig, layer_shapes, upsample
from shmp.cnn.train import TARGETS, CropStream, fit_network
from shmp.core.errors import ConfigError, DataError, FrameError
from shmp.core.labels import N_AFFORDANCES, N_CLASSES
from shmp.core.options import memory_bytes
from shmp.core.params import check_params, is_int, is_number
from shmp.evaluation.metrics import weighted_fmeasure, weighted_fmeasure_maps
from shmp.geometry import ROI_MODES, backproject, clean_depth, grow_to_labels, region_of_interest, surface_normals
from shmp.io.augment import Augmentation
from shmp.io.frame import Frame
from shmp.model.prediction import Prediction
from shmp.synthetic import RANDOMIZATION_LEVELS, tool_names
from shmp.synthetic.catalog import object_names
from shmp.synthetic.ranges import resolve_part_ranges

__all__ = ["AUTO_CRITERIA", "CNNDetector", "heldout_fmeasure", "OFFSETS", "RECALIBRATION_CRITERIA", "TEMPERATURES"]

#: The ``criterion`` of :meth:`CNNDetector.recalibrate`.
RECALIBRATION_CRITERIA = ("fw", "fw-offset", "fw-affordance", "nll", "auto")
#: The criteria ``"auto"`` chooses among, simplest first (ties go to the simpler).
AUTO_CRITERIA = ("fw", "fw-offset", "fw-affordance")

#: Candidate temperatures of :meth:`CNNDetector.recalibrate` (``"fw"``): 31 log-spaced values
#: ``0.02 * 200**(k / 21)``, ``k = -9 .. 21``, from 0.0021 (near-binary maps) to 4.
TEMPERATURES = tuple(float(0.02 * 200.0 ** (k / 21)) for k in range(-9, 22))

#: Candidate logit offsets of :meth:`CNNDetector.recalibrate` (``"fw-offset"``, ``"fw-affordance"``): an
#: affordance's map is ``sigmoid((z - b) / T)``, so ``b`` moves where it crosses 1/2.
OFFSETS = (-4.0, -3.0, -2.0, -1.5, -1.0, -0.5, -0.25, 0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0)

#: Bytes the torch runtime holds besides the tensors of training (its libraries and allocator), counted
#: in the memory bound.
TORCH_OVERHEAD = 400 * 2**20


class _FwTable:
    """Per-frame F^w (whole frames) of each affordance's map ``sigmoid((z_k - b) / T)`` against labels.

    The searches of :meth:`CNNDetector.recalibrate` score every candidate
    ``(T, b)`` on one network pass's logits; a candidate's table is computed
    once and kept, and each mask's distance transform is computed once per
    batch of candidates (:func:`shmp.evaluation.metrics.weighted_fmeasure_maps`).
    Means are those of :class:`shmp.evaluation.Evaluation` ``("full")``: an
    affordance's over the frames that have it, then over the affordances.
    """

    def __init__(self, logits, labels):
        self.logits, self.labels = logits, labels
        self.masks = [{k: lab == k + 1 for k in range(N_AFFORDANCES) if (lab == k + 1).any()} for lab in labels]
        self._tables = {}  # (T, b) -> (n_frames, 7) F^w, NaN where a frame lacks the affordance

    def fill(self, candidates):
        """Compute the tables of the ``(T, b)`` candidates not yet computed."""
        todo = [c for c in dict.fromkeys(candidates) if c not in self._tables]
        if not todo:
            return
        tables = np.full((len(todo), len(self.logits), N_AFFORDANCES), np.nan)
        for i, (z, masks) in enumerate(zip(self.logits, self.masks)):
            for k, gt in masks.items():
                maps = (expit((z[k] - np.float32(b)) / np.float32(T)) for T, b in todo)
                tables[:, i, k] = weighted_fmeasure_maps(maps, gt)
        self._tables.update(zip(todo, tables))

    def mean(self, frames, temperature: float, offsets=None) -> tuple[float, np.ndarray]:
        """Mean F^w over the seven affordances (-1 when none applies) and each affordance's (NaN where no
        frame has it) over the frames of index ``frames``, affordance ``k`` offset by ``offsets[k]`` (None: 0)."""
        b = np.zeros(N_AFFORDANCES) if offsets is None else np.asarray(offsets, dtype=float)
        self.fill([(float(temperature), float(v)) for v in b])
        per = np.full(N_AFFORDANCES, np.nan)
        for k in range(N_AFFORDANCES):
            col = self._tables[(float(temperature), float(b[k]))][frames, k]
            if np.isfinite(col).any():
                per[k] = np.nanmean(col)
        ok = np.isfinite(per)
        return (float(per[ok].mean()) if ok.any() else -1.0), per


def _best(candidates, scores, distance):
    """The candidate of the highest score (NaN: none), ties broken by the smallest ``distance``."""
    top = np.flatnonzero(scores >= np.nanmax(scores) - 1e-12)
    return candidates[top[np.argmin(distance[top])]]


def _network_bytes(config: CNNConfig, s: int, batch: int) -> int:
    """Bytes of a training step of one Table 3.1 network on ``batch`` crops of ``s`` pixels: activations kept
    for the backward pass and their gradients, weights with their gradients and Adam's two moments."""
    acts = config.in_channels * s * s + 2 * config.n_outputs * s * s + sum(
        c * h * w for _, (c, h, w) in layer_shapes(config, (s, s)))
    c_in, n_params = config.in_channels, 0
    for k, c_out in zip((7, 5, 3, 1), (*config.widths, config.n_outputs)):  # Table 3.1's kernels
        n_params += k * k * c_in * c_out + c_out
        c_in = c_out
    return 4 * (3 * batch * acts + 4 * n_params)


def heldout_fmeasure(model, frames) -> float:
    """Mean F^w (eq. 3.3) over the frames and the affordances present in each, on whole frames."""
    scores = []
    for frame in frames:
        P = model.predict_proba(frame)
        for k in range(1, N_CLASSES):
            gt = frame.labels == k
            if gt.any():
                scores.append(weighted_fmeasure(P[..., k], gt))
    return float(np.mean(scores)) if scores else float("nan")


class CNNDetector(BaseEstimator):
    """The affordance CNN of thesis section 3.5 (Table 3.1) on the geometric maps of section 3.3.

    Parameters
    ----------
    features : str or sequence of str, default "all"
        Input kinds: ``"depth"``, ``"depth+snorm"``, ``"depth+snorm+pcurv"``,
        ``"all"`` (the rows of Table 3.5) or a sequence of ``"depth"``,
        ``"normal"``, ``"curvature"``, ``"sicv"``.
    widths : tuple of 3 int, default (64, 128, 256)
        Channels of conv_1..conv_3 (Table 3.1).
    n_steps : int, default 3000
        Optimiser steps.
    batch_size : int, default 8
        Crops per step.
    crop_size : int, default 96
        Side of the training crops at the working resolution (280 x 210 for
        a 640 x 480 frame), larger than the 51-pixel receptive field.
    learning_rate : float, default 1e-3
        Adam's base rate (warm-up, then cosine decay:
        :func:`shmp.cnn.train.learning_rate_at`).
    weight_decay : float, default 0.0
    synthetic_fraction : float, default 0.5
        Share of crops from synthetic frames rendered on the fly; 1 trains on
        synthetic frames only (``frames`` may then be empty).
    synthetic_tools : sequence of str or None, default None
        Tools the generator renders (None: all 105). Pass the training side
        of a split to keep its test tools unseen.
    randomize : str, default "default"
        Domain randomisation level of the synthetic frames.
    augment_fraction : float, default 0.5
        Share of the given frames' crops taken from a random augmented copy
        (:func:`shmp.io.augment.random_augment`).
    augmentation : Augmentation or None
        Its ranges (None: :class:`~shmp.io.augment.Augmentation` ()).
    positive_fraction : float, default 0.8
        Share of crops centred on an affordance pixel.
    targets : {"label", "rank"}, default "label"
        Binary maps of the top-ranked affordance, or the soft rank targets
        ``2^-(r - 1)`` (:mod:`shmp.cnn.train`).
    stat_frames : int, default 16
        Synthetic frames (besides every given frame) the input mean and
        standard deviation are computed on.
    checkpoint : path-like or None
        Model file rewritten every ``checkpoint_every`` steps with Adam's
        state, to resume from (:meth:`fit` ``resume=``).
    checkpoint_every : int, default 500
    eval_every : int, default 250
        Steps between held-out F^w evaluations (with ``validation`` frames).
    device : {"auto", "cpu", "cuda"}, default "auto"
    progress : bool, default False
        A tqdm bar with the loss and held-out F^w.
    random_state : int, default 0
        Seeds the initial weights and every batch: on the CPU the same seed
        and data give the same weights.
    roi : {None, "auto", "support-plane"}, default None
        The region of interest at prediction: None, the whole frame;
        ``"support-plane"``, the points off the support plane, everything
        outside it background; ``"auto"``, that region grown by the labelled
        regions touching it (:meth:`restrict`) only where it serves, else
        the whole frame (:func:`shmp.geometry.region_of_interest`;
        ``--roi`` of ``shmp predict`` and ``evaluate``; ``Prediction.region``
        says which a frame got). Training is not changed.
    memory : int, str or None, default None
        A bound on training's memory (bytes, or text such as ``"4GB"``): the
        cache of the given frames' input stacks holds at most half of it,
        and :meth:`fit` refuses a batch whose activations (estimated from
        the layer shapes) do not fit beside the cache. None: no bound.
    warm_start : bool, default False
        When the estimator is already fitted, :meth:`fit` starts from its
        network and input standardisation (fine-tuning, e.g. a network
        trained on synthetic frames, then on a few real ones) with a fresh
        optimiser and schedule of ``n_steps``; the features and widths must
        be the fitted ones.
    extended : bool, default False
        Render the synthetic frames of the extended dataset of thesis section
        4.4.1 (material-aware sensor, non-tool objects alone and beside the
        tools; :mod:`shmp.cnn.train`), as ``shmp generate --extended`` writes them.
    synthetic_objects : sequence of str or None, default None
        With ``extended``: the non-tool objects the generator may render (None:
        every one of :func:`shmp.synthetic.catalog.object_names`). Pass the
        training side of a split by object to keep its test objects unseen.
    object_fraction : float, default 0.2
        With ``extended``: share of the synthetic frames that show a non-tool
        object alone.
    part_ranges : PartRanges, dict, path or None, default None
        The part sizes of the synthetic tools rendered during training
        (:class:`shmp.synthetic.ranges.PartRanges`, its dict form or a JSON
        file, as ``shmp generate --part-ranges``; None: the catalogue's
        ranges, from published tool dimensions). The real-data benchmark's
        ``nested`` mode fine-tunes with ranges computed from a fold's
        training frames only.
    capture_fraction : float, default 0.0
        Share of the synthetic frames rendered under capture conditions
        beyond the UMD captures': on a folded cloth or towel instead of the
        board, and with a close-range time-of-flight sensor or the other-lab
        sensor (ripples; parts under 1 cm in front of their background
        missing from the depth), drawn uniformly (:class:`shmp.cnn.train.CropStream`).

    Attributes
    ----------
    kinds_ : tuple of str
    config_ : CNNConfig
    network_ : AffordanceCNN
        In evaluation mode, on the CPU after :meth:`fit` and :meth:`load`.
    input_mean_, input_std_ : ndarray of float32, shape (C,)
        The per-channel standardisation over the training pixels (section 3.5).
    loss_curve_ : ndarray of float32
        The training loss of every step.
    n_steps_done_ : int
    temperature_ : float
        The logits are divided by it before the sigmoids (1 after :meth:`fit`;
        :meth:`recalibrate` refits it).
    affordance_offsets_ : ndarray of float, shape (7,), or None
        A logit offset per affordance (:meth:`recalibrate` ``"fw-affordance"``;
        ``"fw-offset"``: one value seven times): affordance ``k``'s map is ``sigmoid((z_k - b_k) / temperature_)``;
        None: no offsets.
    data_manifest_ : dict
        What the network trained on; with ``warm_start``, ``"init"`` holds
        the starting network's steps and manifest.

    Notes
    -----
    ``predict_proba`` resamples the frame to the working resolution
    (:func:`shmp.cnn.inputs.working_frame`), runs the network and upsamples
    the seven sigmoid maps bilinearly to the frame. Channels 1..7 are the
    independent affordance probabilities (a pixel may have several, as
    the thesis's logistic outputs; they are not normalised), channel 0 the
    probability that none applies, ``prod(1 - p_k)``.

    References
    ----------
    Thesis section 3.5, Table 3.1 (architecture), Table 3.5 (feature sets).
    """

    def __init__(self, features="all", widths=(64, 128, 256), n_steps: int = 3000, batch_size: int = 8,
                 crop_size: int = 96, learning_rate: float = 1e-3, weight_decay: float = 0.0,
                 synthetic_fraction: float = 0.5, synthetic_tools=None, randomize: str = "default",
                 augment_fraction: float = 0.5, augmentation=None, positive_fraction: float = 0.8,
                 targets: str = "label", stat_frames: int = 16, checkpoint=None, checkpoint_every: int = 500,
                 eval_every: int = 250, device: str = "auto", progress: bool = False, random_state: int = 0,
                 roi=None, memory=None, warm_start: bool = False, extended: bool = False, synthetic_objects=None,
                 object_fraction: float = 0.2, part_ranges=None, capture_fraction: float = 0.0):
        self.features = features
        self.widths = widths
        self.n_steps = n_steps
        self.batch_size = batch_size
        self.crop_size = crop_size
        self.learning_rate = learning_rate
        self.weight_decay = weight_decay
        self.synthetic_fraction = synthetic_fraction
        self.synthetic_tools = synthetic_tools
        self.randomize = randomize
        self.augment_fraction = augment_fraction
        self.augmentation = augmentation
        self.positive_fraction = positive_fraction
        self.targets = targets
        self.stat_frames = stat_frames
        self.checkpoint = checkpoint
        self.checkpoint_every = checkpoint_every
        self.eval_every = eval_every
        self.device = device
        self.progress = progress
        self.random_state = random_state
        self.roi = roi
        self.memory = memory
        self.warm_start = warm_start
        self.extended = extended
        self.synthetic_objects = synthetic_objects
        self.object_fraction = object_fraction
        self.part_ranges = part_ranges
        self.capture_fraction = capture_fraction

    #: ``model`` and ``method`` fields of the model file (:mod:`shmp.cnn.file`).
    MODEL_NAME = "CNN"
    METHOD = "cnn"
    #: Whether the network reads RGB channels after the geometric ones (the material stream).
    USES_RGB = False

    # an SRF and a CNN have no CRF (attributes ``shmp predict`` reads)
    crf = False
    crf_weight_ = 0.0

    # ---------------------------------------------------------------- params
    def _validate(self):
        """Check the parameters (:class:`ConfigError` naming the bad one); the kinds."""
        kinds = resolve_kinds(self.features)
        frac = ("synthetic_fraction", "augment_fraction", "positive_fraction", "object_fraction", "capture_fraction")
        checks = [
            ("widths", isinstance(self.widths, (tuple, list)) and len(self.widths) == 3
             and all(is_int(w, 1) for w in self.widths), "3 ints >= 1"),
            ("n_steps", is_int(self.n_steps, 0), "an int >= 0"),
            ("batch_size", is_int(self.batch_size, 1), "an int >= 1"),
            ("crop_size", is_int(self.crop_size, 16), "an int >= 16"),
            ("learning_rate", is_number(self.learning_rate) and self.learning_rate > 0, "a number > 0"),
            ("weight_decay", is_number(self.weight_decay) and self.weight_decay >= 0, "a number >= 0"),
            *[(f, is_number(getattr(self, f)) and 0 <= getattr(self, f) <= 1, "a number in [0, 1]") for f in frac],
            ("randomize", self.randomize in RANDOMIZATION_LEVELS, f"one of {tuple(RANDOMIZATION_LEVELS)}"),
            ("augmentation", self.augmentation is None or isinstance(self.augmentation, Augmentation),
             "None or an Augmentation"),
            ("targets", self.targets in TARGETS, f"one of {TARGETS}"),
            ("stat_frames", is_int(self.stat_frames, 0), "an int >= 0"),
            ("checkpoint_every", is_int(self.checkpoint_every, 0), "an int >= 0"),
            ("eval_every", is_int(self.eval_every, 0), "an int >= 0"),
            ("random_state", is_int(self.random_state, 0), "an int >= 0"),
            ("warm_start", isinstance(self.warm_start, (bool, np.bool_)), "True or False"),
            ("roi", self.roi in ROI_MODES, f"one of {ROI_MODES}"),
            ("extended", isinstance(self.extended, (bool, np.bool_)), "True or False"),
            *self._extra_checks(),
        ]
        check_params(self, checks)
        tools = tool_names() if self.synthetic_tools is None else tuple(self.synthetic_tools)
        unknown = [t for t in tools if t not in tool_names()]
        if unknown:
            raise ConfigError(f"synthetic_tools: unknown tool(s) {unknown[:5]}")
        unknown = [o for o in self._objects() if o not in object_names()]
        if unknown:
            raise ConfigError(f"synthetic_objects: unknown non-tool object(s) {unknown[:5]}")
        self._memory(kinds)
        resolve_part_ranges(self.part_ranges)
        return kinds, tools

    def _extra_checks(self) -> list:
        """More ``(name, ok, what)`` parameter checks of a subclass."""
        return []

    def _objects(self) -> tuple:
        """The non-tool objects the synthetic stream renders (none unless ``extended``)."""
        if not self.extended:
            return ()
        return object_names() if self.synthetic_objects is None else tuple(self.synthetic_objects)

    def _config(self, kinds):
        """The network's architecture for the input ``kinds``."""
        return CNNConfig(input_channels(kinds), tuple(self.widths), N_AFFORDANCES)

    def _new_network(self, config):
        """A freshly initialised network of ``config`` (under the caller's seed)."""
        return AffordanceCNN(config)

    def _loss(self):
        """The training loss (:func:`shmp.cnn.train.fit_network`'s ``loss``; None: the affordance BCE)."""
        return None

    def _step_bytes(self, kinds) -> int:
        """Bytes of one training step's activations and parameters (float32) in :meth:`_memory`'s estimate."""
        return _network_bytes(CNNConfig(input_channels(kinds), tuple(self.widths), N_AFFORDANCES),
                              int(self.crop_size), int(self.batch_size))

    def _memory(self, kinds) -> int | None:
        """The memory bound in bytes (None: none); ConfigError when a training step cannot fit in half of it."""
        budget = memory_bytes(self.memory)
        if budget is None:
            return None
        s = int(self.crop_size)
        need = self._step_bytes(kinds) + TORCH_OVERHEAD
        if need > budget // 2:
            raise ConfigError(f"memory: a training step of {self.batch_size} crops of {s} pixels needs about "
                              f"{need / 2**20:.0f} MiB, more than half of memory={budget / 2**20:.0f} MiB; "
                              "lower batch_size or crop_size, or give more memory")
        return budget // 2

    def _stream(self, frames, kinds, tools) -> CropStream:
        return CropStream(frames, kinds, synthetic_tools=tools if self.synthetic_fraction > 0 else (),
                          synthetic_fraction=self.synthetic_fraction, augment_fraction=self.augment_fraction,
                          augmentation=self.augmentation, crop_size=self.crop_size, batch_size=self.batch_size,
                          positive_fraction=self.positive_fraction, targets=self.targets,
                          randomize=self.randomize, seed=self.random_state, cache_bytes=self._memory(kinds),
                          extended=bool(self.extended), synthetic_objects=self._objects(),
                          object_fraction=float(self.object_fraction), materials=self.USES_RGB,
                          part_ranges=resolve_part_ranges(self.part_ranges),
                          capture_fraction=float(self.capture_fraction))

    # --------------------------------------------------------------- training
    def fit(self, frames=(), y=None, *, validation=None, callback=None, resume=None, manifest=None):
        """Train the network on labelled frames and synthetic frames rendered on the fly.

        Parameters
        ----------
        frames : sequence of Frame, default ()
            Labelled (real) frames, e.g. a :class:`shmp.io.UMDDataset` or
            :class:`~shmp.io.MultiDataset`; empty trains on synthetic
            frames only (``synthetic_fraction`` 1).
        y : None
            Ignored (labels come with the frames).
        validation : sequence of Frame, optional
            Held-out labelled frames: their mean F^w is computed every
            ``eval_every`` steps (progress bar, ``callback``, ``fw_curve_``).
        callback : callable(dict) -> bool or None, optional
            After every step (:func:`shmp.cnn.train.fit_network`); ``False`` stops.
        resume : path-like, optional
            A checkpoint of this estimator with the same parameters (but
            ``device``, ``progress``, ``checkpoint``, ...): training goes on
            from its step and ends with the weights of an uninterrupted run.
        manifest : dict, optional
            Extra data description stored in the model file.

        Returns
        -------
        self

        Raises
        ------
        ConfigError
            A bad parameter, or a checkpoint of other parameters.
        DataError
            No frames and no synthetic stream, or an unlabelled frame.
        MissingDependencyError
            PyTorch is not installed (``pip install 'shmp[cnn]'``).
        """
        t = require_torch()
        kinds, tools = self._validate()
        device = resolve_device(self.device)
        frames = frames if hasattr(frames, "__len__") and hasattr(frames, "__getitem__") else list(frames)
        for i in range(len(frames)):
            fr = frames[i]
            if not isinstance(fr, Frame) or fr.labels is None:
                raise DataError(None, f"training item {i} is not a labelled shmp.io.Frame")
        stream = self._stream(frames, kinds, tools)
        config = self._config(kinds)
        start, opt_state, losses, init = 0, None, [], None
        if self.warm_start and hasattr(self, "network_") and resume is None:
            if tuple(self.kinds_) != kinds or self.config_ != config:
                raise ConfigError(f"warm_start: the fitted network takes {self.kinds_} with widths "
                                  f"{self.config_.widths}, the parameters ask for {kinds} with {config.widths}")
            init = {"n_steps": int(self.n_steps_done_), "data": dict(getattr(self, "data_manifest_", {}))}
        self.kinds_, self.config_ = kinds, config
        deterministic = t.are_deterministic_algorithms_enabled()
        t.use_deterministic_algorithms(True, warn_only=True)
        try:
            if resume is not None:
                saved, opt_state, start = read_cnn(type(self), resume, with_optimizer=True)
                mine, theirs = training_params(self), training_params(saved)
                defaults = training_params(type(self)())  # a parameter newer than the checkpoint: its default
                diff = sorted(k for k in mine if mine[k] != theirs.get(k, defaults.get(k)))
                if diff:
                    raise ConfigError(f"the checkpoint {resume} was written with other parameters: {diff}")
                net, mean, std = saved.network_, saved.input_mean_, saved.input_std_
                losses = list(saved.loss_curve_[:start])
                init = saved.data_manifest_.get("init")
            elif init is not None:
                net, mean, std = copy.deepcopy(self.network_), self.input_mean_, self.input_std_
            else:
                with t.random.fork_rng(devices=[]):
                    t.manual_seed(int(self.random_state))
                    net = self._new_network(config)
                mean, std = channel_stats(stream.stat_stacks(self.stat_frames))
            self.network_, self.input_mean_, self.input_std_ = net, mean, std
            self.data_manifest_ = {"n_frames": len(frames), "synthetic_tools": len(tools)
                                   if self.synthetic_fraction > 0 else 0, **(manifest or {})}
            if init is not None:
                self.data_manifest_["init"] = init
            self.temperature_ = 1.0
            self.affordance_offsets_ = None
            self.fw_curve_ = []

            def save_checkpoint(step, opt, losses):
                self.loss_curve_ = np.asarray(losses, np.float32)
                self.n_steps_done_ = step
                write_cnn(self, self.checkpoint, optimizer=opt, step=step)

            def evaluate(step):
                fw = heldout_fmeasure(self, validation)
                self.fw_curve_.append((step, fw))
                return fw

            losses, stopped = fit_network(
                net, stream, mean, std, n_steps=int(self.n_steps), learning_rate=float(self.learning_rate),
                weight_decay=float(self.weight_decay), device=device, start_step=start, optimizer_state=opt_state,
                checkpoint=save_checkpoint if self.checkpoint is not None else None,
                checkpoint_every=int(self.checkpoint_every), evaluate=evaluate if validation else None,
                eval_every=int(self.eval_every), callback=callback, progress=bool(self.progress), losses=losses,
                loss=self._loss())
        finally:
            t.use_deterministic_algorithms(deterministic)
        net.to("cpu").eval()
        self.loss_curve_ = np.asarray(losses, np.float32)
        self.n_steps_done_ = len(losses)
        self.stopped_ = bool(stopped)
        if self.fw_curve_:
            self.data_manifest_["heldout_fw"] = [[int(a), float(b)] for a, b in self.fw_curve_]
        return self

    # -------------------------------------------------------------- inference
    def _check_frame(self, frame):
        check_is_fitted(self, "network_")
        if not isinstance(frame, Frame):
            raise FrameError(None, f"CNNDetector needs a shmp.io.Frame, got {type(frame).__name__}")
        h, w = frame.shape
        if h < 1 or w < 1:
            raise FrameError(frame.name, f"empty frame ({w}x{h})")

    def _outputs(self, frame: Frame) -> dict:
        """The network's output maps upsampled to the frame, float32 (C, H, W) by name; ``"affordance"``: the
        seven logits before the temperature."""
        t = require_torch()
        self._check_frame(frame)
        work = working_frame(frame, WORKING_FOCAL)
        x = standardize(input_stack(work, self.kinds_, self.USES_RGB), self.input_mean_, self.input_std_)
        h, w = frame.shape
        pad = max(0, MIN_INPUT - min(x.shape[1:]))  # pad frames smaller than the network takes
        if pad:
            x = np.pad(x, ((0, 0), (0, pad), (0, pad)), mode="edge")
        net = self.network_
        dev = next(net.parameters()).device
        scale = (h / work.shape[0], w / work.shape[1])
        with t.no_grad():
            out = self._forward(net, t.from_numpy(x[None]).to(dev))
            return {k: upsample(z, (h, w), scale)[0].cpu().numpy() for k, z in out.items()}

    def _forward(self, net, x) -> dict:
        """The output maps of ``net`` for the input batch ``x``, by name (at the network's output grid)."""
        return {"affordance": net(x)}

    def decision_function(self, frame: Frame) -> np.ndarray:
        """The seven affordance logits ``z_k`` upsampled to the frame, float32 (7, H, W).

        :meth:`predict_proba` is ``sigmoid((z_k - b_k) / temperature_)`` of
        them (``b_k`` the ``affordance_offsets_``, else 0).

        Raises
        ------
        FrameError
            ``frame`` is not a :class:`~shmp.io.Frame`, or is empty.
        sklearn.exceptions.NotFittedError
            Before :meth:`fit`.
        """
        return self._outputs(frame)["affordance"]

    @staticmethod
    def _proba_from_logits(z: np.ndarray, temperature: float, offsets=None) -> np.ndarray:
        """HxWx8 maps of :meth:`predict_proba` from the (7, H, W) logits ``z`` (torch's threads do the maths):
        ``sigmoid((z_k - b_k) / temperature)``, ``b`` the seven ``offsets`` (None: 0)."""
        t = require_torch()
        z = t.from_numpy(z)
        if offsets is not None:
            z = z - t.from_numpy(np.asarray(offsets, np.float32)).view(-1, 1, 1)
        p = t.sigmoid(z / float(temperature))
        P = t.cat([t.prod(1.0 - p, dim=0, keepdim=True), p]).clamp_(0.0, 1.0)
        return np.ascontiguousarray(P.permute(1, 2, 0).numpy())

    def predict_proba(self, frame: Frame) -> np.ndarray:
        """Probability maps, float32 HxWx8 (channel 0 no affordance, 1..7 the independent sigmoids).

        Channel ``k`` is ``sigmoid((z_k - b_k) / temperature_)`` of the network's logit ``z_k`` upsampled to
        the frame, ``b_k`` its offset (``affordance_offsets_``, else 0); channel 0 ``prod(1 - p_k)``.

        Raises
        ------
        FrameError
            ``frame`` is not a :class:`~shmp.io.Frame`.
        sklearn.exceptions.NotFittedError
            Before :meth:`fit`.
        """
        return self._proba(frame)[0]

    def _proba(self, frame: Frame, points=None, logits=None):
        """:meth:`predict_proba` and the region labelled (``Prediction.region``), with the frame's 3D points
        when the caller has them (the region of interest's) and the logits when already computed."""
        z = self.decision_function(frame) if logits is None else logits
        P = self._proba_from_logits(z, float(getattr(self, "temperature_", 1.0)),
                                    getattr(self, "affordance_offsets_", None))
        return self.restrict(P, frame, points)

    def restrict(self, P, frame: Frame, points=None):
        """Probability maps ``P`` of ``frame`` made certain background outside the region of interest (``roi``).

        ``roi="support-plane"``: outside the support plane's region;
        ``roi="auto"``: outside that region grown by every connected region of
        the labels (``argmax P``) that touches it
        (:func:`shmp.geometry.grow_to_labels`: a thin blade joined to its
        handle stays), or nowhere when no region serves; None: nowhere.

        Parameters
        ----------
        P : ndarray (H, W, 8) float32
            Changed in place.
        frame : Frame
        points : ndarray (H, W, 3), optional
            The frame's 3D points, when the caller has them.

        Returns
        -------
        (P, region) : the maps and ``"support-plane"`` or ``"whole-frame"`` (``Prediction.region``).
        """
        if self.roi is None:
            return P, "whole-frame"
        if points is None:
            points = backproject(clean_depth(frame.depth)[0], frame.intrinsics)
        mask, region = region_of_interest(points, frame.rgb, self.roi)
        if mask is not None:  # outside the region of interest: certain background
            if self.roi == "auto":
                mask = grow_to_labels(mask, np.argmax(P, axis=2))
            P[~mask] = np.eye(N_CLASSES, dtype=np.float32)[0]
        return P, region

    def recalibrate(self, frames, *, criterion: str = "fw", temperatures=None):
        """Refit the temperature of the sigmoids on labelled frames (e.g. a few real ones); the network stays.

        Parameters
        ----------
        frames : sequence of Frame
            With ground truth; frames of the domain the model will label.
        criterion : {"fw", "fw-offset", "fw-affordance", "nll", "auto"}
            ``"fw"`` (default): the temperature among ``temperatures`` (and
            the current one) whose probability maps score the highest mean
            F^w over the seven affordances on these frames (each over the
            frames that have it, whole frames; thesis section 3.6.3); ties go
            to the temperature nearest 1. ``"fw-offset"``: that temperature,
            then one logit offset for all seven affordances, the one of
            :data:`OFFSETS` with the highest mean F^w at that temperature
            (ties go to the offset nearest 0; it moves where every map crosses
            1/2, which a temperature cannot). ``"fw-affordance"``: that
            temperature, then a logit offset per affordance, the one of
            :data:`OFFSETS` with the highest F^w of that affordance at that
            temperature (an affordance's F^w depends on its own map only;
            ties go to the offset nearest 0), set in ``affordance_offsets_``;
            an affordance no frame has keeps 0. ``"nll"``: the temperature
            minimising the mean binary cross-entropy of the seven outputs
            against the label maps (bounded search on ``log T`` in
            ``[0.05, 20]``). ``"auto"``: one of :data:`AUTO_CRITERIA`,
            chosen on these frames alone: their tools (``frame.id.tool``; a
            frame without an id is its own tool; augmented copies go with
            their tool) are split in two halves, sorted by name and taken
            alternately, each criterion is fitted on one half and scored
            (mean F^w, whole frames) on the other, both ways, and the one with
            the highest mean is fitted on every frame (ties go to the simpler,
            the earlier in :data:`AUTO_CRITERIA`; fewer than two tools:
            ``"fw"``). ``"fw"`` and ``"nll"`` clear
            ``affordance_offsets_``.
        temperatures : sequence of float, optional
            Candidates of ``"fw"`` (default :data:`TEMPERATURES`).

        Returns
        -------
        self

        Raises
        ------
        ConfigError
            An unknown criterion or non-positive temperatures.
        DataError
            No frames, or a frame without labels.

        Notes
        -----
        The network runs once per frame (:meth:`decision_function`); every
        candidate is scored on those logits. ``recalibration_`` (also in the
        model file's data manifest) holds the criterion applied, the number
        of frames, the temperature before and after and, for ``"fw"``, the
        candidates and their scores; with ``"auto"``, ``"chosen"`` holds the
        choice, the halves' tools and the inner scores (``"inner_fw"``).
        Scaling the logits does not move a pixel's arg-max among the
        affordances, but it moves channel 0 and so may change which pixels
        are labelled.
        """
        check_is_fitted(self, "network_")
        if criterion not in RECALIBRATION_CRITERIA:
            raise ConfigError(f"criterion must be one of {RECALIBRATION_CRITERIA}, got {criterion!r}")
        grid = np.asarray(TEMPERATURES if temperatures is None else temperatures, dtype=float)
        if grid.size == 0 or not np.all(np.isfinite(grid)) or np.any(grid <= 0):
            raise ConfigError("temperatures must be positive finite numbers")
        frames = frames if hasattr(frames, "__len__") and hasattr(frames, "__getitem__") else list(frames)
        if not len(frames):
            raise DataError(None, "no frames to recalibrate on")
        before = float(getattr(self, "temperature_", 1.0))
        logits, labels, tools = [], [], []
        for i in range(len(frames)):
            f = frames[i]
            if not isinstance(f, Frame) or f.labels is None:
                raise DataError(None, f"recalibration item {i} is not a labelled shmp.io.Frame")
            logits.append(self.decision_function(f))
            labels.append(f.labels)
            tools.append(f.id.tool if f.id is not None else f"<frame {i}>")
        table = _FwTable(logits, labels)
        chosen = None
        if criterion == "auto":
            criterion, chosen = self._choose_criterion(table, tools, grid, before)
        temperature, offsets, info = self._fit_calibration(table, np.arange(len(frames)), criterion, grid, before)
        self.temperature_ = temperature
        self.affordance_offsets_ = offsets
        info = {"criterion": criterion, "n_frames": len(frames), "temperature_before": before, **info,
                "temperature": temperature}
        if chosen is not None:
            info["chosen"] = chosen
        self.recalibration_ = info
        self.data_manifest_ = {**getattr(self, "data_manifest_", {}), "recalibration": info}
        return self

    @staticmethod
    def _fit_calibration(table: _FwTable, frames, criterion: str, grid, before: float):
        """The temperature, the seven offsets (None for ``"fw"`` and ``"nll"``) and the search's record of
        :meth:`recalibrate` ``criterion`` on the frames of index ``frames`` of ``table``; nothing is set."""
        if criterion == "nll":
            logits = [table.logits[i] for i in frames]
            targets = [np.stack([table.labels[i] == k for k in range(1, N_AFFORDANCES + 1)]) for i in frames]
            n = sum(z.size for z in logits)

            def bce(log_t):
                T = np.exp(log_t)
                return sum(float(np.sum(np.logaddexp(0.0, z / T) - y * (z / T))) for z, y in zip(logits, targets)) / n

            res = minimize_scalar(bce, bounds=(np.log(0.05), np.log(20.0)), method="bounded")
            return float(np.exp(res.x)), None, {}
        grid = np.unique(np.append(grid, before))
        table.fill([(float(T), 0.0) for T in grid])
        scores = np.asarray([table.mean(frames, float(T))[0] for T in grid])
        temperature = float(_best(grid, scores, np.abs(np.log(grid))))
        info = {"temperatures": grid.tolist(), "scores": scores.tolist()}
        if criterion == "fw":
            return temperature, None, info
        offsets = np.asarray(OFFSETS, dtype=float)
        table.fill([(temperature, float(b)) for b in offsets])
        at = [table.mean(frames, temperature, np.full(N_AFFORDANCES, b)) for b in offsets]
        if criterion == "fw-offset":
            means = np.asarray([m for m, _ in at])
            shared = float(_best(offsets, means, np.abs(offsets)))
            info.update(offset=shared, offsets=offsets.tolist(), offset_scores=means.tolist())
            return temperature, np.full(N_AFFORDANCES, shared), info
        per_aff = np.asarray([per for _, per in at])  # (offsets, 7)
        chosen = np.asarray([_best(offsets, col, np.abs(offsets)) if np.isfinite(col).any() else 0.0
                             for col in per_aff.T], dtype=float)
        info.update(affordance_offsets=chosen.tolist(), offsets=offsets.tolist(),
                    affordance_scores=np.where(np.isfinite(per_aff), per_aff, -1.0).tolist())
        return temperature, chosen, info

    @classmethod
    def _choose_criterion(cls, table: _FwTable, tools, grid, before: float) -> tuple[str, dict]:
        """One of :data:`AUTO_CRITERIA` by halves of the tools (:meth:`recalibrate` ``"auto"``), and the record."""
        names = sorted(set(tools))
        halves = [[i for i, t in enumerate(tools) if names.index(t) % 2 == h] for h in (0, 1)]
        inner = {c: [] for c in AUTO_CRITERIA}
        if len(names) >= 2:
            for fit_on, score_on in ((0, 1), (1, 0)):
                for c in AUTO_CRITERIA:
                    T, offsets, _ = cls._fit_calibration(table, halves[fit_on], c, grid, before)
                    inner[c].append(table.mean(halves[score_on], T, offsets)[0])
        means = [np.mean(inner[c]) if inner[c] else -np.inf for c in AUTO_CRITERIA]
        best = AUTO_CRITERIA[int(np.argmax(means))]  # the first of equal means: the simpler
        return best, {"criterion": best, "inner_fw": inner,
                      "halves": [sorted({tools[i] for i in h}) for h in halves]}

    def describe_calibration(self) -> str:
        """The calibration in words: ``"temperature 0.02"``, with ``" and one logit offset (-0.5) for every
        affordance"`` or ``" and a logit offset per affordance"`` when :meth:`recalibrate` set them."""
        text = f"temperature {float(getattr(self, 'temperature_', 1.0)):.3g}"
        b = getattr(self, "affordance_offsets_", None)
        if b is None:
            return text
        if np.all(np.asarray(b) == b[0]):
            return text + f" and one logit offset ({float(b[0]):g}) for every affordance"
        return text + " and a logit offset per affordance"

    def predict(self, frame: Frame) -> np.ndarray:
        """Pixel labels (uint8 HxW, 0..7): the most probable of the eight maps of :meth:`predict_proba`."""
        return np.argmax(self.predict_proba(frame), axis=2).astype(np.uint8)

    def predict_frame(self, frame: Frame) -> Prediction:
        """Labels, probabilities and 3D points of one frame, as :meth:`shmp.srf.SRFDetector.predict_frame`.

        One "segment" (no superpixels): ``segments`` all 0, ``segment_labels``
        and ``segment_proba`` the frame's majority label and mean probabilities.
        """
        self._check_frame(frame)
        filled, _ = clean_depth(frame.depth)
        points = backproject(filled, frame.intrinsics)
        outs = self._outputs(frame)
        P, region = self._proba(frame, points, outs["affordance"])
        normals = surface_normals(points)
        labels = np.argmax(P, axis=2).astype(np.uint8)
        seg_p = P.reshape(-1, N_CLASSES).mean(axis=0, dtype=np.float64)[None]
        seg_l = np.array([int(np.bincount(labels.ravel(), minlength=N_CLASSES).argmax())], dtype=np.int64)
        return Prediction(labels, P, np.zeros(frame.shape, dtype=np.int32), seg_l, seg_p,
                          np.asarray(points, dtype=np.float32), np.asarray(normals, dtype=np.float32),
                          region=region, **self._prediction_extras(outs))

    def _prediction_extras(self, outputs: dict) -> dict:
        """More :class:`~shmp.model.Prediction` fields from the output maps (a subclass's)."""
        return {}

    # ------------------------------------------------------------ model files
    def predict_parts(self, frame: Frame, min_pixels: int = 20, prediction: Prediction | None = None):
        """Parts a robot can act on (:meth:`Prediction.parts <shmp.model.Prediction.parts>`)."""
        pred = self.predict_frame(frame) if prediction is None else prediction
        return pred.parts(frame.intrinsics, min_pixels)

    def save(self, path) -> str:
        """Write the fitted network to a no-pickle model file; its SHA-256 content hash (:mod:`shmp.cnn.file`)."""
        check_is_fitted(self, "network_")
        return write_cnn(self, path)

    @classmethod
    def load(cls, path) -> CNNDetector:
        """Read a model file (or checkpoint) written by :meth:`save` (verified, no pickle)."""
        return read_cnn(cls, path)
