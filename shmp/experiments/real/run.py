"""The real-data benchmark's run: every training set, every fold, then the report.

:func:`run_real` checks its settings, reads and codes the frames
(:func:`~shmp.experiments.real.data.load_data`), runs each training set
over the folds (:func:`run_mode`) and writes ``metrics.json`` and
``report.md`` (:func:`~shmp.experiments.real.report.write_report`).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from shmp.experiments.real.cnn import CNNModels, base_network, run_cnn_fold
from shmp.experiments.real.data import RealData, load_data
from shmp.experiments.real.fold import ModeScores, SRFTimes, make_fold, run_shmp_fold, run_srf_fold, srf_spec
from shmp.experiments.real.nested import make_nested_cnn_fold, make_nested_fold
from shmp.experiments.real.report import affordance_text, write_report
from shmp.experiments.real.settings import DEFAULT_MODES, NESTED_MODES, RealSettings
from shmp.resources import REAL_SAMPLE

__all__ = ["RunState", "run_meta", "run_mode", "run_real"]


@dataclasses.dataclass
class RunState:
    """What the training sets of a run share and gather.

    Attributes
    ----------
    t0 : float
        ``time.perf_counter()`` at the start of the run.
    synthetic_models : dict
        Fold index -> the synthetic-only S-HMP, shared by ``synthetic`` and the ``recal`` modes.
    examples : dict
        Stem -> (record, predicted labels) of the last training set's scored frames.
    srf_times : SRFTimes
        The SRF's seconds over all training sets.
    cnn : CNNModels or None
        The CNN's networks (``method="cnn"``).
    nested : dict
        Nested mode -> per fold: its held-out tools, the part ranges its synthetic data was generated with
        (:meth:`~shmp.synthetic.ranges.PartRanges.to_dict`, with the stems they were computed from), the
        data's folder and frames, and the temperature and CRF weight fitted in the fold.
    """

    t0: float
    cnn: CNNModels | None = None
    synthetic_models: dict = dataclasses.field(default_factory=dict)
    examples: dict = dataclasses.field(default_factory=dict)
    srf_times: SRFTimes = dataclasses.field(default_factory=SRFTimes)
    nested: dict = dataclasses.field(default_factory=dict)


def run_mode(s: RealSettings, data: RealData, mode: str, state: RunState) -> dict:
    """Train and score every fold of training set ``mode``; print and return its ``{model: metrics}``."""

    scores = ModeScores(s.names)
    last = mode == s.modes[-1]
    srf_fit = 0.0
    for k, held in enumerate(data.groups):
        fd = None
        if mode in NESTED_MODES and s.use_cnn:
            fold = make_nested_cnn_fold(s, data, mode, k, held)
        elif mode in NESTED_MODES:
            fold, fd = make_nested_fold(s, data, mode, k, held)
        else:
            fold = make_fold(s, data, mode, k, held)
        notes = []
        if s.use_shmp:
            notes += run_shmp_fold(s, data, mode, fold, scores, state.synthetic_models,
                                   state.examples if last else None)
        if s.use_cnn:
            notes += run_cnn_fold(s, data, mode, fold, scores, state.cnn, state.examples if last else None)
        if fold.part_ranges is not None:
            state.nested.setdefault(mode, []).append(
                {"fold": k + 1, "held": sorted(held), "part_ranges": fold.part_ranges.to_dict(),
                 "data": None if fd is None else str(fd.root),
                 "n_synthetic_frames": None if s.use_cnn else len(fold.syn_tr), "notes": list(notes)})
            notes.append(f"part ranges {fold.part_ranges.digest} from {len(fold.part_ranges.frames)} real frames")
        if s.use_srf:
            fit_seconds, note = run_srf_fold(s, data, fold, scores, state.srf_times,
                                             state.examples if last and not s.use_shmp else None)
            srf_fit += fit_seconds
            notes.append(note)
        if fd is not None:  # the fold's own synthetic features: released before the next fold codes its data
            del data.features[id(fd.dataset)]
        if s.progress:
            trained = (f"{len(fold.real_tr)} real frames and synthetic ones rendered on the fly" if s.use_cnn else
                       f"{len(fold.syn_tr)} synthetic + {len(fold.real_tr)} real frames (weight {fold.real_weight:.3g})")
            print(f"  {mode:9s} fold {k + 1}/{len(data.groups)}: trained on {trained}, {', '.join(notes)} "
                  f"({time.perf_counter() - state.t0:.0f} s)", flush=True)
    state.srf_times.fit += srf_fit
    out = {}
    for n in s.names:
        d = out[n] = scores.to_dict(n, srf_fit)
        m = d["mean"]
        hot = d["one_hot"]
        print(f"{mode:9s} {n:9s} F^w {m['fw']:.3f} (one-hot {hot['mean']['fw']:.3f})  R^w {m['rw']:.3f}  "
              f"tau {m['tau']:.3f}  acc {100 * m['class_accuracy']:.1f} %  NLL {d['calibration']['nll_per_pixel']:.3f}"
              f"  (authors' protocol F^w {d['authors_protocol']['mean']['fw']:.3f}, one-hot "
              f"{hot['authors_protocol']['mean']['fw']:.3f})", flush=True)
    return out


def run_meta(s: RealSettings, data: RealData, state: RunState) -> dict:
    """The ``meta`` entry of ``metrics.json``: the run's settings, frames, folds and seconds."""

    meta = {"synthetic": None if s.synthetic is None else str(s.synthetic), "real": str(s.real), "preset": s.preset,
            "folds": [sorted(g) for g in data.groups], "n_real_frames": len(data.real_rec),
            "n_synthetic_frames": len(data.syn_rec), "real_weight": s.real_weight, "augment": int(s.augment),
            "method": s.method, "align_domains": bool(s.align_domains), "adapt_domains": bool(s.adapt_domains),
            "model_params": {k: v for k, v in s.params.items() if k not in ("progress",)},
            "seconds": round(time.perf_counter() - state.t0, 1)}
    if state.nested:
        meta["nested"] = state.nested
    if s.use_cnn:
        base = state.cnn.base
        meta["cnn"] = {"model": base.MODEL_NAME, "base": {"n_steps": int(base.n_steps_done_), "synthetic_tools": len(base.synthetic_tools),
                                "params": s.size.cnn_params(),
                                "file": str(s.cnn_base) if s.cnn_base is not None else None},
                       "fine_tune": {**s.size.cnn_finetune_params(), **(s.cnn_params or {})},
                       "fine_tune_extra": dict(s.cnn_params or {}),
                       "seconds": {k: round(v, 1) for k, v in state.cnn.seconds.items()}}
    if s.use_srf:
        t = state.srf_times
        n = max(t.frames, 1)
        meta["srf"] = {"params": {**s.size.srf_params(), "features": srf_spec().features},
                       "fit_seconds": round(t.fit, 1), "predict_seconds_per_frame": round(t.predict / n, 3),
                       "mean_pixels_per_frame": round(t.pixels / n)}
    return meta


def run_real(synthetic, real=REAL_SAMPLE, out="experiments/runs/real", *, preset: str = "demo", folds: int = 6,
             modes=None, real_weight="balanced", augment: int = 0, n_jobs: int = 2, seed: int = 0,
             cache_dir=None, progress: bool = True, model_params: dict | None = None, method: str = "shmp",
             align_domains: bool = False, adapt_domains: bool = False, cnn_base=None,
             cnn_params: dict | None = None) -> dict:
    """Score every real frame with models that never saw its tool; write the report.

    Parameters
    ----------
    synthetic : path or None
        Synthetic dataset root (UMD layout; its tools carry the real names);
        ``None`` with ``method="cnn"``, which renders its synthetic frames
        while it trains.
    real : path
        Real labelled frames in the UMD layout (default: the shipped ones).
    out : path
        Output folder: ``metrics.json``, ``report.md``, figures.
    preset : {"tiny", "demo", "thesis"}
        Size of every stage (:data:`shmp.experiments.config.SIZE_PRESETS`).
    folds : int
        Groups of real tools (``>= 2``); the number of real tools gives
        leave-one-tool-out.
    modes : sequence of {"synthetic", "real", "both", "recal", "recal-nll", "both-recal", "optimistic", "nested"}, optional
        Training sets to compare (default: :data:`DEFAULT_MODES` of the
        method). ``recal`` trains the ``synthetic`` model (the same one,
        when both are run) and refits its temperature on the fold's real
        training frames (copies included) for the highest F^w of their maps
        (:meth:`~shmp.model.SHMP.recalibrate`); ``recal-nll`` for their
        lowest negative log-likelihood; ``both-recal`` refits that of the
        ``both`` model on the real frames it trained on. The scored frames
        never take part. ``nested`` (the report's headline) generates
        each fold's synthetic data with part ranges computed from the fold's
        training frames (:mod:`shmp.experiments.real.nested`), trains the SVM
        and CRF weight on it and refits the temperature as ``recal`` does
        (the CNN: fine-tunes as ``both`` on synthetic frames drawn with those
        ranges, temperature as ``both-recal``); ``optimistic`` the same with
        part ranges from every real frame, the scored ones included
        (labelled optimistic).
    real_weight : float or "balanced"
        In ``both``, the weight of a real frame's superpixels relative to a
        synthetic frame's; ``"balanced"`` (default, fixed before any real
        frame was scored) gives the real frames of a fold, copies included,
        the same total weight as its synthetic frames.
    augment : int
        Augmented copies of each real training frame (in ``real`` and
        ``both``; see :func:`~shmp.experiments.real.data.augmented_dataset`).
        Copies are never scored.
    n_jobs, seed, cache_dir, progress
        As :func:`shmp.experiments.runner.run_experiment`.
    model_params : dict, optional
        Extra :class:`~shmp.model.SHMP` parameters (for ablations, e.g.
        ``{"segment_reference": None}``).
    method : {"shmp", "srf", "both"}
        S-HMP ("All" and "All + CRF", the default), the structured random
        forest ("SRF": :class:`~shmp.srf.SRFDetector` with the features of
        section 3.3 and the preset's
        :meth:`~shmp.experiments.config.SizePreset.srf_params`), or both,
        trained on the same frames with the same weights in every fold. The
        SRF reads the frames, not the HMP features: ``srf`` alone learns no
        dictionaries. ``"cnn"``: the affordance CNN of section 3.5 alone
        ("CNN", :mod:`shmp.experiments.real.cnn`): a base network trained on
        synthetic frames of tools that no real frame shows, fine-tuned and
        recalibrated per fold.
    align_domains : bool
        In ``both``, map the real frames' features onto the synthetic
        frames' statistics before training and scoring (per dimension:
        ``(x - mean_real) / std_real * std_synthetic + mean_synthetic``,
        the moments taken over the superpixels of the fold's *training*
        frames only; :func:`~shmp.experiments.real.fold.align_moments`).
    adapt_domains : bool
        In ``both``, train the SVM with weights shared by the synthetic and
        real frames plus a deviation that only the real frames train
        (feature augmentation, :mod:`shmp.classify.domains`); the real frames
        are then labelled by the shared weights plus the deviation.
    cnn_base : path, optional
        With ``method="cnn"``: a CNN model file to use as the base network
        instead of training one (refused unless it trained on synthetic
        frames only and rendered none of the real frames' tools).
    cnn_params : dict, optional
        Extra :class:`~shmp.cnn.CNNDetector` parameters of every fold's
        fine-tuning (an ablation, e.g. ``{"capture_fraction": 0.5}``); the
        fold networks' file names carry their digest.

    Returns
    -------
    dict
        ``{mode: {model: Evaluation.to_dict() + calibration}}`` as written
        to ``metrics.json`` (the SRF's entries also hold ``fit_seconds``,
        its training seconds over the folds).

    Raises
    ------
    ShmpError
        For an unknown mode or method, or fewer than two folds.

    References
    ----------
    Thesis section 3.6.4, Table 3.3 (the reference values); section 3.4 (the SRF).
    """

    state = RunState(time.perf_counter())
    modes = DEFAULT_MODES.get(method, DEFAULT_MODES["shmp"]) if modes is None else modes
    s = RealSettings(synthetic, real, out, preset, folds, tuple(modes), real_weight, augment, n_jobs, seed,
                     cache_dir, progress, model_params, method, align_domains, adapt_domains, cnn_base,
                     dict(cnn_params or {}))
    data = load_data(s)
    if s.use_cnn:
        state.cnn = CNNModels(Path(out) / "cnn")
        base_network(s, data, state.cnn)
    results = {mode: run_mode(s, data, mode, state) for mode in s.modes}
    write_report(Path(out), results, run_meta(s, data, state), state.examples, data.rl)
    if progress:
        print("\n" + affordance_text(results))
    return results

