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
  temperature on the fold's real training frames, with or without a logit
  offset per affordance, whichever scores higher on those frames split by
  tool (:func:`nested_recalibration`); ``optimistic`` the same with ranges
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
from shmp.evaluation import Evaluation
from shmp.experiments.real.data import FrameList, RealData
from shmp.experiments.real.fold import Fold, ModeScores
from shmp.experiments.real.settings import NESTED_MODES, RECAL_MODES, RealSettings
from shmp.model.prediction import with_roi
from shmp.synthetic import tool_names

__all__ = ["CNNModels", "base_tools", "base_network", "cnn_fold_model", "nested_recalibration", "run_cnn_fold",
           "weights_digest"]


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
        if mode in NESTED_MODES:
            return nested_recalibration(model, fold.calib_tr)
        model = copy.deepcopy(model).recalibrate(FrameList(fold.calib_tr), criterion=RECAL_MODES[mode])
    return model


def _mean_fw(model: CNNDetector, frames) -> float:
    """Mean F^w (whole frames) of ``model``'s probability maps on labelled ``frames`` (-1 when none applies)."""
    ev = Evaluation("full")
    for i in range(len(frames)):
        f = frames[i]
        P = model.predict_proba(f)
        ev.add(np.argmax(P, axis=2).astype(np.uint8), P, f.labels)
    fw = ev.to_dict()["mean"]["fw"]
    return -1.0 if fw is None else float(fw)


def nested_recalibration(model: CNNDetector, pairs, temperatures=None) -> CNNDetector:
    """``model`` recalibrated on the real frames ``pairs``, the criterion chosen on those frames alone.

    One temperature for all affordances (``"fw"``), or that and a logit
    offset per affordance (``"fw-affordance"``, :meth:`shmp.cnn.CNNDetector.recalibrate`): the
    frames' tools are split in two halves (sorted by name, alternately;
    augmented copies go with their frame), each criterion is fitted on one
    half and scored (mean F^w, whole frames) on the other, both ways, and
    the one with the higher mean is refitted on every frame (ties: ``"fw"``,
    the simpler). With fewer than two tools, ``"fw"``. The choice and the
    inner scores are in ``recalibration_["chosen"]`` (and the model's data
    manifest). ``temperatures``: the candidates (default
    :data:`shmp.cnn.detector.TEMPERATURES`).
    """
    pairs = list(pairs)
    tools = sorted({r.tool for _, r in pairs})
    halves = [[p for p in pairs if tools.index(p[1].tool) % 2 == h] for h in (0, 1)]
    inner = {"fw": [], "fw-affordance": []}
    if len(tools) >= 2:
        for fit_on, score_on in ((halves[0], halves[1]), (halves[1], halves[0])):
            per = copy.deepcopy(model).recalibrate(FrameList(fit_on), criterion="fw-affordance",
                                                   temperatures=temperatures)
            one = copy.deepcopy(per)
            one.affordance_offsets_ = None  # "fw-affordance" fits the common temperature of "fw" first
            test = FrameList(score_on)
            inner["fw"].append(_mean_fw(one, test))
            inner["fw-affordance"].append(_mean_fw(per, test))
    chosen = "fw-affordance" if inner["fw"] and np.mean(inner["fw-affordance"]) > np.mean(inner["fw"]) else "fw"
    out = copy.deepcopy(model).recalibrate(FrameList(pairs), criterion=chosen, temperatures=temperatures)
    out.recalibration_["chosen"] = {"criterion": chosen, "inner_fw": inner, "halves": [
        sorted({r.tool for _, r in h}) for h in halves]}
    out.data_manifest_["recalibration"] = out.recalibration_
    return out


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
        r = model.recalibration_
        notes.append(f"temperature {r['temperature']:.3g}" + (" and offsets per affordance" if r["criterion"] ==
                                                               "fw-affordance" else "")
                     + f" on {len(fold.calib_tr)} real frames")
    return notes
