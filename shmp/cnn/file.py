"""The CNN layout of the shmp model file (:mod:`shmp.model.file`: arrays plus JSON, never pickle).

Arrays: ``cnn/<name>`` for every tensor of the network's ``state_dict``
(float32: ``cnn/conv_1.weight``, ``cnn/conv_1.bias``, ...), ``cnn/input_mean``
and ``cnn/input_std`` (float32, one per input channel: the standardisation
of section 3.5) and ``cnn/loss`` (float32, the training loss of every step).
A checkpoint adds Adam's state, ``optim/<i>/exp_avg``, ``optim/<i>/exp_avg_sq``
and ``optim/<i>/step`` per parameter. Metadata: ``model`` (``"CNN"``),
``method`` (``"cnn"``), ``params`` (the estimator's), ``config`` (the
:class:`~shmp.cnn.network.CNNConfig`), ``kinds``, ``n_steps_done``, ``temperature`` (of the sigmoids),
``affordance_offsets`` (seven logit offsets, where :meth:`~shmp.cnn.CNNDetector.recalibrate`
fitted one per affordance), ``data`` and, in a checkpoint, ``checkpoint`` (``{"step": ...}``). A
checkpoint is also a model file: :meth:`CNNDetector.load` reads it as the
network of that step. Weights are read into a network built from
``config`` (never ``torch.load``).

The two-stream network of thesis section 4.3 (:class:`~shmp.cnn.CNNMaterialDetector`)
has the same layout with ``model`` ``"CNN-material"``, ``method``
``"cnn-material"``, ``config`` a :class:`~shmp.cnn.network.MaterialCNNConfig`
and the tensors of both streams and of the fusion (``cnn/geometry.conv_1.weight``,
``cnn/material.conv_1.weight``, ``cnn/fuse_material.weight``, ...);
``cnn/input_mean`` and ``cnn/input_std`` then cover the geometric channels and RGB.
"""

from __future__ import annotations

import copy
import time
import warnings
from pathlib import Path

import numpy as np

from shmp.cnn._torch import require_torch
from shmp.cnn.inputs import resolve_kinds
from shmp.cnn.train import optimizer_arrays
from shmp.core.errors import ConfigError, ModelFileError, ShmpError
from shmp.core.labels import N_AFFORDANCES
from shmp.io.augment import Augmentation
from shmp.io.modelfile import jsonable, load_model, save_model
from shmp.synthetic.ranges import PartRanges, resolve_part_ranges

__all__ = ["write_cnn", "read_cnn", "json_params", "params_from_json", "training_params", "fit_or_reuse",
           "RUNTIME_PARAMS"]

#: Parameters that say where and how visibly a network trains, or what it labels, not what it learns: a
#: checkpoint resumed, or a network reused, may differ in them.
RUNTIME_PARAMS = ("device", "progress", "checkpoint", "checkpoint_every", "eval_every", "memory", "roi")




def json_params(model) -> dict:
    """The estimator's parameters as JSON values."""
    p = model.get_params()
    p.pop("memory", None)  # a resource of training, not of the model
    if isinstance(p.get("augmentation"), Augmentation):
        p["augmentation"] = p["augmentation"].to_dict()
    if p.get("part_ranges") is not None:
        ranges = resolve_part_ranges(p["part_ranges"])  # None when empty: the catalogue's ranges
        p["part_ranges"] = None if ranges is None else ranges.to_dict()
    if not isinstance(p["random_state"], (int, type(None))):
        p["random_state"] = None
    return jsonable(p)


def training_params(model) -> dict:
    """The JSON parameters that decide what the network learns: :func:`json_params` but :data:`RUNTIME_PARAMS`."""
    return {k: v for k, v in json_params(model).items() if k not in RUNTIME_PARAMS}


def fit_or_reuse(model, path, frames=(), *, start=None, manifest=None):
    """``model`` fitted on ``frames`` and written to ``path``, or the network there if it trained the same way.

    The file at ``path`` is reused when its :func:`training_params` are
    ``model``'s; the caller names ``path`` by what else decides the weights
    (the training frames). While it trains, the network is checkpointed to
    ``<path>.ckpt.npz`` every ``model.checkpoint_every`` steps (250 when
    the model's is 0), and a checkpoint left there by a stopped run with the
    same parameters is resumed: the weights are those of an uninterrupted
    run. A damaged file or checkpoint is trained over, with a warning
    naming it. The file's data manifest records ``"train_seconds"``, the
    time the run that finished it spent training.

    Parameters
    ----------
    model : CNNDetector
        Unfitted (or the parameters of the fine-tuning, with ``start``).
    path : path-like
        The model file (its folder is created).
    frames : sequence of Frame, default ()
        The labelled frames of :meth:`~shmp.cnn.CNNDetector.fit`.
    start : CNNDetector, optional
        A fitted network to fine-tune (``warm_start``) with ``model``'s parameters.
    manifest : dict, optional
        :meth:`~shmp.cnn.CNNDetector.fit`'s ``manifest``.

    Returns
    -------
    model : CNNDetector
        Fitted, with its checkpoint parameter cleared.
    seconds : float
        Training time (0 when the file was reused).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ckpt = path.with_name(path.name + ".ckpt.npz")
    mine = training_params(model)
    if path.is_file():
        try:
            saved = type(model).load(path)
        except ShmpError as e:
            warnings.warn(f"{path}: not reused, trained again ({e})", stacklevel=2)
        else:
            if training_params(saved) == mine:
                return saved, 0.0
    if start is not None:
        model = copy.deepcopy(start).set_params(**model.get_params())
    model.set_params(checkpoint=ckpt, checkpoint_every=int(model.checkpoint_every) or 250)
    resume = None
    if ckpt.is_file():
        try:
            resume = ckpt if training_params(type(model).load(ckpt)) == mine else None
        except ShmpError as e:
            warnings.warn(f"{ckpt}: not resumed ({e})", stacklevel=2)
    t0 = time.perf_counter()
    model.fit(frames, resume=resume, manifest=manifest)
    seconds = time.perf_counter() - t0
    model.set_params(checkpoint=None)
    model.data_manifest_["train_seconds"] = round(seconds, 1)
    model.save(path)
    ckpt.unlink(missing_ok=True)
    return model, seconds


def params_from_json(params: dict) -> dict:
    """Inverse of :func:`json_params`."""
    p = dict(params)
    if isinstance(p.get("augmentation"), dict):
        p["augmentation"] = Augmentation(**p["augmentation"])
    if isinstance(p.get("part_ranges"), dict):
        p["part_ranges"] = PartRanges.from_dict(p["part_ranges"])
    for k in ("widths", "material_widths", "synthetic_tools", "synthetic_objects"):
        if isinstance(p.get(k), list):
            p[k] = tuple(p[k])
    return p


def write_cnn(model, path, *, optimizer=None, step=None) -> str:
    """Write a fitted :class:`~shmp.cnn.CNNDetector` (and, for a checkpoint, Adam's state); its content hash."""
    arrays = {f"cnn/{k}": v.detach().cpu().numpy().astype(np.float32)
              for k, v in model.network_.state_dict().items()}
    arrays["cnn/input_mean"] = np.asarray(model.input_mean_, np.float32)
    arrays["cnn/input_std"] = np.asarray(model.input_std_, np.float32)
    arrays["cnn/loss"] = np.asarray(model.loss_curve_, np.float32)
    meta = {
        "model": model.MODEL_NAME,
        "method": model.METHOD,
        "params": json_params(model),
        "config": model.config_.to_dict(),
        "kinds": list(model.kinds_),
        "n_steps_done": int(model.n_steps_done_),
        "temperature": float(getattr(model, "temperature_", 1.0)),
        "data": jsonable(model.data_manifest_),
    }
    if getattr(model, "affordance_offsets_", None) is not None:
        meta["affordance_offsets"] = [float(v) for v in model.affordance_offsets_]
    if optimizer is not None:
        arrays.update(optimizer_arrays(optimizer))
        meta["checkpoint"] = {"step": int(step), "optimizer": "adam"}
    return save_model(path, arrays, meta)


def read_cnn(cls, path, *, with_optimizer: bool = False):
    """A fitted ``cls`` (:class:`~shmp.cnn.CNNDetector`) from a file of :func:`write_cnn`.

    With ``with_optimizer``: ``(model, optimizer_arrays, step)``, for resuming.

    Raises
    ------
    ModelFileError
        As :func:`shmp.io.modelfile.load_model`; a file of another model; or
        content that does not make the network its ``config`` describes
        (missing or extra tensors, other shapes, NaN, bad statistics).
    """
    return cnn_from_content(cls, *load_model(path), path, with_optimizer=with_optimizer)


def cnn_from_content(cls, arrays: dict, meta: dict, path, *, with_optimizer: bool = False):
    """A fitted ``cls`` from the arrays and metadata of a CNN model file (:func:`read_cnn`)."""
    t = require_torch()
    if meta.get("model") != cls.MODEL_NAME:
        raise ModelFileError(path, f"holds a {meta.get('model')!r}, not a {cls.MODEL_NAME} model")

    def bad(problem):
        return ModelFileError(path, f"invalid CNN model: {problem}")

    try:
        model = cls(**params_from_json(meta["params"]))
        kinds = resolve_kinds(model.features)
        if tuple(meta["kinds"]) != kinds:
            raise bad(f"features {model.features!r} are {kinds}, the file says {meta['kinds']}")
        config = model._config(kinds)
        if config.to_dict() != dict(meta["config"]):
            raise bad("the network config does not match the parameters")
        net = model._new_network(config)
        sd = net.state_dict()
        stored = {k[4:]: v for k, v in arrays.items() if k.startswith("cnn/") and k[4:] in sd}
        others = {k for k in arrays if k.startswith("cnn/")} - {f"cnn/{k}" for k in sd} - {
            "cnn/input_mean", "cnn/input_std", "cnn/loss"}
        if set(stored) != set(sd) or others:
            raise bad(f"tensors {sorted(set(sd) ^ set(stored)) + sorted(others)} missing or unexpected")
        for k, v in stored.items():
            if v.shape != tuple(sd[k].shape) or v.dtype != np.float32 or not np.all(np.isfinite(v)):
                raise bad(f"tensor {k} is {v.dtype} {v.shape}, expected finite float32 {tuple(sd[k].shape)}")
        net.load_state_dict({k: t.from_numpy(np.array(v)) for k, v in stored.items()})
        net.eval()
        mean = np.asarray(arrays["cnn/input_mean"], np.float32)
        std = np.asarray(arrays["cnn/input_std"], np.float32)
        if mean.shape != (config.in_channels,) or std.shape != mean.shape or not (
                np.all(np.isfinite(mean)) and np.all(np.isfinite(std)) and np.all(std > 0)):
            raise bad("the input statistics do not match the network's input channels")
    except ModelFileError:
        raise
    except (KeyError, TypeError, ValueError, ConfigError) as e:
        raise ModelFileError(path, f"model content is inconsistent: {type(e).__name__}: {e}") from None
    model.kinds_ = kinds
    model.config_ = config
    model.network_ = net
    model.input_mean_ = mean
    model.input_std_ = std
    model.loss_curve_ = np.asarray(arrays.get("cnn/loss", np.zeros(0, np.float32)), np.float32)
    model.n_steps_done_ = int(meta.get("n_steps_done", 0))
    temperature = meta.get("temperature", 1.0)
    if isinstance(temperature, bool) or not isinstance(temperature, (int, float)) or not (
            np.isfinite(temperature) and temperature > 0):
        raise ModelFileError(path, f"invalid CNN model: temperature {temperature!r} is not a positive number")
    model.temperature_ = float(temperature)
    per = meta.get("affordance_offsets")
    if per is not None and not (isinstance(per, list) and len(per) == N_AFFORDANCES and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) for v in per)):
        raise ModelFileError(path, f"invalid CNN model: affordance_offsets {per!r} is not {N_AFFORDANCES} numbers")
    model.affordance_offsets_ = None if per is None else np.asarray(per, dtype=float)
    model.data_manifest_ = meta.get("data", {})
    model.model_meta_ = meta
    if not with_optimizer:
        return model
    opt = {k: v for k, v in arrays.items() if k.startswith("optim/")}
    if "checkpoint" not in meta:
        raise ModelFileError(path, "not a checkpoint (no optimizer state): cannot resume from it")
    return model, opt, int(meta["checkpoint"]["step"])
