"""The affordance CNN in the real-data benchmark: one synthetic base network, fine-tuned and recalibrated per fold.

Nothing fitted with a real frame sees the frames it scores:

* the **base** network (:func:`base_network`) trains on synthetic frames only,
  rendered during training from the generator's tools that are *not* among
  the real frames' tools (for the shipped 47 frames: the 58 other tools), so
  it is the same for every fold and never saw a real frame or a scored tool;
* per fold, ``both`` fine-tunes it (:func:`cnn_fold_model`) on the fold's
  real training frames (the other groups' tools, their augmented copies
  included) mixed with synthetic frames; ``real`` on the real frames only;
* ``recal`` refits the base's temperature
  (:meth:`shmp.cnn.CNNDetector.recalibrate`) on the fold's real training
  frames, ``both-recal`` that of the fine-tuned network, for the highest
  F^w; ``recal-nll`` for the lowest binary cross-entropy.
* ``nested`` (the headline) fine-tunes as ``both`` with the synthetic
  frames' part sizes computed by rule from the fold's training frames
  (:func:`shmp.experiments.real.nested.fold_part_ranges`) and refits the
  temperature on the fold's real training frames, alone, with one logit
  offset for every affordance or with one per affordance, whichever scores
  highest on those frames split by tool
  (:meth:`shmp.cnn.CNNDetector.recalibrate` ``"auto"``); ``optimistic`` the same with ranges
  from every real frame, the scored ones included.

Every network is written under ``<out>/cnn/`` (with checkpoints while it
trains), and a rerun of the benchmark reuses a file written with the same
parameters, so a stopped run goes on where it stopped.
"""

from __future__ import annotations

import copy
import hashlib
import json
from pathlib import Path

import numpy as np

from shmp.cnn import CNNDetector
from shmp.cnn.file import fit_or_reuse
from shmp.core.errors import ShmpError
from shmp.experiments.real.data import FrameList, RealData
from shmp.experiments.real.fold import Fold, ModeScores
from shmp.experiments.real.settings import NESTED_MODES, RECAL_MODES, RealSettings
from shmp.model.prediction import with_roi
from shmp.synthetic import tool_names

__all__ = ["CNNModels", "base_tools", "base_network", "cnn_fold_model", "run_cnn_fold", "weights_digest"]


def base_tools(real_tools) -> tuple:
    """The generator's tools that the base network renders: every tool but the real frames' ones."""
    held = set(real_tools)
    return tuple(t for t in tool_names() if t not in held)


class CNNModels:
    """The networks of a run: the base, and the fine-tuned network of each fold and training set.

    Parameters
    ----------
    folder : Path
        Where the networks and their checkpoints are written.
    """

    def __init__(self, folder):
        self.folder = Path(folder)
        self.base = None
        self.tuned = {}
        self.seconds = {"base": 0.0, "fine_tune": 0.0}


def base_network(s: RealSettings, data: RealData, models: CNNModels) -> CNNDetector:
    """The run's base network: ``s.cnn_base`` if given (checked), else trained on synthetic frames only.

    Raises
    ------
    ShmpError
        A given base that trained on real frames or rendered a real frame's tool.
    """
    real_tools = sorted({r.tool for r in data.real_rec})
    if s.cnn_base is not None:
        base = s.cnn_class.load(s.cnn_base)
        seen = set(base.synthetic_tools or tool_names()) & set(real_tools)
        if base.data_manifest_.get("n_frames", 0) or "init" in base.data_manifest_ or seen:
            raise ShmpError(f"--cnn-base {s.cnn_base}: the base network must train on synthetic frames only and "
                            f"never render a real frame's tool (it trained on "
                            f"{base.data_manifest_.get('n_frames', 0)} given frames and rendered {sorted(seen)[:5]})")
        models.base = base
        return base
    params = {**s.size.cnn_params(), "synthetic_fraction": 1.0, "synthetic_tools": base_tools(real_tools),
              "random_state": s.seed, "progress": s.progress, "checkpoint_every": 250}
    if s.progress:
        print(f"  CNN base: {params['n_steps']} steps on synthetic frames of {len(params['synthetic_tools'])} tools "
              f"(none of the {len(real_tools)} real frames' tools)", flush=True)
    models.base, models.seconds["base"] = fit_or_reuse(s.cnn_class(**params), models.folder / "base.npz", [])
    return models.base


def weights_digest(model: CNNDetector) -> str:
    """A short SHA-256 of a network's weights and input statistics (names the networks fine-tuned from it)."""
    h = hashlib.sha256()
    for k, v in model.network_.state_dict().items():
        h.update(k.encode())
        h.update(v.detach().cpu().numpy().tobytes())
    h.update(np.asarray(model.input_mean_, np.float32).tobytes() + np.asarray(model.input_std_, np.float32).tobytes())
    return h.hexdigest()[:12]


def cnn_fold_model(s: RealSettings, data: RealData, mode: str, fold: Fold, models: CNNModels) -> CNNDetector:
    """The network that scores fold ``fold`` in training set ``mode`` (see the module notes)."""
    base = models.base
    if mode == "synthetic" or (mode in RECAL_MODES and mode != "both-recal"):
        model = base
    else:
        kind = "real" if mode == "real" else mode if mode in NESTED_MODES else "both"
        if (fold.index, kind) not in models.tuned:
            tune = s.size.cnn_finetune_params()
            params = {**base.get_params(), **tune, "synthetic_fraction": 0.0 if kind == "real" else
                      tune["synthetic_fraction"], "warm_start": True, "random_state": s.seed + 1 + fold.index,
                      "progress": s.progress, "checkpoint": None, "checkpoint_every": 250}
            name = f"fold{fold.index + 1}-{kind}-{weights_digest(base)}"
            if s.cnn_params:
                params.update(s.cnn_params)
                name += "-" + hashlib.sha256(json.dumps(s.cnn_params, sort_keys=True).encode()).hexdigest()[:8]
            if kind in NESTED_MODES:
                params["part_ranges"] = fold.part_ranges
                name += f"-ranges-{fold.part_ranges.digest}"
            tuned, seconds = fit_or_reuse(type(base)(**params), models.folder / f"{name}.npz",
                                           FrameList(fold.real_tr), start=base)
            models.tuned[(fold.index, kind)] = tuned
            models.seconds["fine_tune"] += seconds
        model = models.tuned[(fold.index, kind)]
    if fold.calib_tr:
        criterion = "auto" if mode in NESTED_MODES else RECAL_MODES[mode]
        model = copy.deepcopy(model).recalibrate(FrameList(fold.calib_tr), criterion=criterion)
    return model


def run_cnn_fold(s: RealSettings, data: RealData, mode: str, fold: Fold, scores: ModeScores, models: CNNModels,
                 examples: dict | None) -> list[str]:
    """Score the held-out real frames of ``fold`` with its CNN, on the whole frame and on its region of
    interest (``roi="auto"``: the rest background); notes for the progress line."""
    model = cnn_fold_model(s, data, mode, fold, models)
    whole, in_roi = s.names
    for r in fold.scored:
        frame = data.rl.load_labelled(r)
        P = model.predict_proba(frame)
        labels = np.argmax(P, axis=2).astype(np.uint8)
        scores.add(whole, labels, P, frame.labels, frame.ranks, r, region="whole-frame")
        scores.calib[whole].add_pixels(P, frame.labels)
        if examples is not None:
            examples[r.stem] = (r, labels)
        # the same maps with everything off the region of interest certain background, as roi="auto" labels
        P, region = with_roi(model, "auto").restrict(P.copy(), frame)
        labels = np.argmax(P, axis=2).astype(np.uint8)
        scores.add(in_roi, labels, P, frame.labels, frame.ranks, r, region=region)
        scores.calib[in_roi].add_pixels(P, frame.labels)
    notes = [f"CNN {model.n_steps_done_} steps" + (f" after {model.data_manifest_['init']['n_steps']}"
                                                     if "init" in model.data_manifest_ else "")]
    if fold.calib_tr:
        notes.append(f"{model.describe_calibration()} on {len(fold.calib_tr)} real frames")
    return notes
