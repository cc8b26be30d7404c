"""Nested S-HMP folds: everything fitted with real frames is fitted inside the fold.

In the ``nested`` training set, no real frame that a fold scores takes part
in anything the fold's model is made of:

* **the synthetic data's part sizes** are computed by code from the fold's
  training frames (the other groups' real frames, copies not counted):
  :func:`fold_part_ranges` applies the fixed rule of
  :func:`shmp.synthetic.qa.parts.part_ranges_from_frames`, and the fold's
  synthetic data is generated with those ranges (:func:`fold_dataset`),
  rendering only the fold's training tools, at the preset, views, seed and
  randomisation of the run's synthetic dataset (read from its manifest);
* **the HMP dictionaries** are those of the run, learned on the run's
  synthetic dataset, which has the catalogue's part ranges (published tool
  dimensions) and so never depended on a real frame;
* **the SVM and the CRF weight** are fitted on the fold's synthetic frames
  only (the CRF weight by cross-validation over its synthetic tools,
  :func:`shmp.crf.select_crf_weight`; thesis sections 2.6 and 3.6);
* **the temperature** is refitted on the fold's real training frames and
  their augmented copies for the highest F^w
  (:meth:`shmp.model.SHMP.recalibrate`), as in ``recal``.

The recipe itself (this sequence, the preset's SLIC and HMP parameters) is
fixed: it is not chosen inside the fold.

For the CNN (``method="cnn"``), the nested modes fine-tune the base network
per fold on the fold's real training frames and on synthetic frames rendered
during training with the fold's part ranges (:func:`make_nested_cnn_fold`);
its temperature (alone, with one logit offset or with one per affordance, chosen on those frames alone:
:meth:`shmp.cnn.CNNDetector.recalibrate` ``"auto"``) is refitted on the same real frames.

``optimistic`` runs the same pipeline with part ranges computed from *every*
real frame, the scored ones included: the by-code form of the fit that
generator 2.1.0 made by hand on the same 47 frames, and the figure that
``make real`` used to report. It is labelled optimistic in the report.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from shmp.core.errors import ShmpError
from shmp.core.files import read_json
from shmp.experiments.bank import FeatureBank
from shmp.experiments.cache import ArrayStore, default_cache_dir
from shmp.experiments.real.data import RealData
from shmp.experiments.real.fold import Fold, make_fold
from shmp.experiments.real.settings import NESTED_MODES, RealSettings
from shmp.io import UMDDataset
from shmp.synthetic import GENERATOR_VERSION, RANDOMIZATION_LEVELS, Preset, Randomization, generate, tool_names
from shmp.synthetic.qa.parts import part_ranges_from_frames
from shmp.synthetic.ranges import PartRanges

__all__ = ["FoldData", "fold_dataset", "fold_part_ranges", "make_nested_cnn_fold", "make_nested_fold",
           "synthetic_preset"]


def fold_part_ranges(real: UMDDataset, records, held, scope: str = "train") -> PartRanges:
    """The part ranges of a fold: the rule on its training frames (``scope="train"``) or on all (``"all"``).

    Parameters
    ----------
    real : UMDDataset
        The real labelled frames.
    records : sequence
        Their records that take part in the run.
    held : iterable of str
        The fold's held-out tools.
    scope : {"train", "all"}
        ``"train"``: only the frames of the other tools (``nested``);
        ``"all"``: every frame, the held-out ones included (``optimistic``).
    """
    if scope not in ("train", "all"):
        raise ShmpError(f"unknown part-range scope {scope!r}")
    held = set(held)
    use = [r for r in records if scope == "all" or r.tool not in held]
    return part_ranges_from_frames(real.load_labelled(r) for r in use)


def synthetic_preset(root) -> tuple[Preset, int]:
    """The :class:`~shmp.synthetic.Preset` and seed a generated dataset was written with (from its manifest).

    Raises
    ------
    ShmpError
        ``root`` was not written by :func:`shmp.synthetic.generate`.
    """
    man = read_json(Path(root) / "manifest.json", what="synthetic manifest")
    if not isinstance(man, dict) or "preset_definition" not in man:
        raise ShmpError(f"{root}: the nested modes need a synthetic dataset written by shmp generate "
                        "(its manifest names the preset to render the folds' data with)")
    d = dict(man["preset_definition"])
    d = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items() if k in
         {f.name for f in dataclasses.fields(Preset)}}
    level = man.get("randomization", "default")
    if level in RANDOMIZATION_LEVELS:
        rz = level
    else:
        rz = Randomization(**{k: (tuple(v) if isinstance(v, list) else v)
                              for k, v in man["randomization_definition"].items()})
    return Preset(**{**d, "randomize": rz}), int(man.get("seed", 0))


@dataclasses.dataclass
class FoldData:
    """A fold's own synthetic data: its part ranges, dataset, records and features."""

    ranges: PartRanges
    root: Path
    dataset: UMDDataset
    records: list
    features: dict


def fold_dataset(s: RealSettings, data: RealData, ranges: PartRanges, tools, folder: Path) -> FoldData:
    """Generate (or reuse) the synthetic data of ``tools`` with ``ranges`` in ``folder``, and code its frames.

    The run's preset, views, seed and randomisation are read from its
    synthetic dataset's manifest (:func:`synthetic_preset`); a folder whose
    complete manifest has the same generator version, ranges, seed, preset
    and tools is reused. The frames are coded with the run's dictionaries.
    """
    preset, seed = synthetic_preset(s.synthetic)
    tools = tuple(sorted(tools))
    man = folder / "manifest.json"
    saved = read_json(man, what="fold manifest") if man.is_file() else None
    same = (isinstance(saved, dict) and saved.get("status") == "complete"
            and saved.get("generator_version") == GENERATOR_VERSION and saved.get("seed") == seed
            and (saved.get("part_ranges") or {}).get("digest") == ranges.digest
            and tuple(saved.get("preset_definition", {}).get("tools") or ()) == tools
            and saved.get("preset_definition", {}).get("views_per_tool") == preset.views_per_tool)
    if not same:
        generate(preset, folder, seed=seed, progress=False, jobs=max(int(s.n_jobs), 1), overwrite=True,
                 part_ranges=ranges, tools=tools)
    ds = UMDDataset(folder, frames="labelled")
    store = ArrayStore(s.cache_dir or default_cache_dir())
    feats = FeatureBank(ds, s.params, store, n_jobs=s.n_jobs, progress=False).features(
        ds.records, data.encoder, data.encoder_key, desc="fold synthetic features")
    return FoldData(ranges, folder, ds, [r for r in ds.records if r.stem in feats], feats)


def make_nested_fold(s: RealSettings, data: RealData, mode: str, index: int, held) -> tuple[Fold, FoldData]:
    """Fold ``index`` of a nested mode (:data:`NESTED_MODES`): its own synthetic data, and real frames to recalibrate.

    The synthetic training frames are the fold's own data (:func:`fold_dataset`,
    part ranges by :func:`fold_part_ranges`), held-out tools never rendered;
    the real training frames (copies included) only refit the temperature.
    Registers the fold's features in ``data.features``.
    """
    held = set(held)
    ranges = fold_part_ranges(data.rl, data.real_rec, held, NESTED_MODES[mode])
    preset, _ = synthetic_preset(s.synthetic)
    tools = [t for t in (preset.tools or tool_names()) if t not in held]
    store = ArrayStore(s.cache_dir or default_cache_dir())
    folder = store.root / "nested" / f"{Path(s.synthetic).name}-{ranges.digest}-{len(tools)}tools-{index + 1}"
    fd = fold_dataset(s, data, ranges, tools, folder)
    data.features[id(fd.dataset)] = fd.features
    syn_tr = [(fd.dataset, r) for r in fd.records if r.tool not in held]
    calib_tr = ([(data.rl, r) for r in data.real_rec if r.tool not in held]
                + [(data.aug, r) for r in data.aug_rec if r.tool not in held])
    scored = [r for r in data.real_rec if r.tool in held]
    return Fold(index, syn_tr, [], calib_tr, 1.0, np.ones(len(syn_tr)), scored, ranges), fd


def make_nested_cnn_fold(s: RealSettings, data: RealData, mode: str, index: int, held) -> Fold:
    """Fold ``index`` of a nested mode for the CNN: the frames of ``both-recal``, and the fold's part ranges.

    The CNN renders its synthetic frames while it trains, so no dataset is
    generated: the fold's network is fine-tuned from the base on its real
    training frames (copies included) and on synthetic frames drawn with
    the part ranges of :func:`fold_part_ranges`, and its temperature is
    refitted on the same real frames (:func:`shmp.experiments.real.cnn.cnn_fold_model`).
    """
    ranges = fold_part_ranges(data.rl, data.real_rec, held, NESTED_MODES[mode])
    return dataclasses.replace(make_fold(s, data, "both-recal", index, held), part_ranges=ranges)
