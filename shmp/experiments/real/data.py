"""The frames of the real-data benchmark: tool folds, augmented copies, and the features of every frame.

:func:`load_data` reads the synthetic and real datasets of a run, codes
their frames with dictionaries learned on the synthetic frames only (when
S-HMP is scored) and deals the real tools into folds.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

from shmp.core.errors import FrameError
from shmp.core.features import CHAPTER2_KINDS
from shmp.core.files import read_json
from shmp.experiments.bank import FeatureBank
from shmp.experiments.cache import ArrayStore, default_cache_dir, file_digest
from shmp.experiments.real.settings import RealSettings
from shmp.io import UMDDataset
from shmp.io.augment import Augmentation, augment_frame
from shmp.io.frame import FrameId
from shmp.io.umd import atomic_write_bytes, write_frame

__all__ = ["FrameList", "RealData", "augmented_dataset", "load_data", "readable_records", "tool_folds"]


def tool_folds(tools, n_folds: int) -> list[list[str]]:
    """Deal the sorted tool names into ``n_folds`` groups, round robin.

    ``n_folds`` equal to the number of tools is leave-one-tool-out.
    """
    tools = sorted(set(tools))
    n = max(1, min(int(n_folds), len(tools)))
    return [tools[i::n] for i in range(n)]


def augmented_dataset(real, n_copies: int, seed: int, folder):
    """``n_copies`` augmented copies of every real frame, written once in the UMD layout.

    Copies (:func:`shmp.io.augment.augment_frame`) keep their source's tool
    name, so a held-out tool's copies are held out with it; frame numbers
    ``1_000_000 * k + frame`` keep the stems apart. The folder is reused
    when its ``manifest.json`` says it holds the same copies.

    Returns
    -------
    UMDDataset
    """

    folder = Path(folder)
    src = UMDDataset(real, frames="labelled")
    want = {"source": str(Path(real).resolve()), "copies": int(n_copies), "seed": int(seed),
            "augmentation": Augmentation().to_dict(),
            "frames": sorted(file_digest(p) for r in src.records for p in (r.paths.get("rgb"), r.paths.get("depth"))
                             if p is not None)}
    man = folder / "manifest.json"
    saved = read_json(man, what="manifest of augmented copies") if man.is_file() else None
    if not (isinstance(saved, dict) and saved.get("augmented") == want):
        for rec in src.records:
            frame = src.load_labelled(rec)
            for k, dup in enumerate(augment_frame(frame, n_copies, seed=[int(seed), rec.frame])):
                dup.id = FrameId(rec.tool, 1_000_000 * (k + 1) + rec.frame)
                write_frame(dup, folder / "tools" / rec.tool)
        atomic_write_bytes(man, json.dumps({"augmented": want}).encode())
    return UMDDataset(folder, frames="all")


class FrameList:
    """The labelled frames of ``(dataset, record)`` pairs, read one at a time (what the SRF trains on).

    Parameters
    ----------
    pairs : iterable of (UMDDataset, record)
    """

    def __init__(self, pairs):
        self.pairs = list(pairs)
        self.records = [r for _, r in self.pairs]

    def __len__(self):
        return len(self.pairs)

    def __getitem__(self, i):
        ds, rec = self.pairs[i]
        return ds.load_labelled(rec)


def readable_records(ds) -> list:
    """The records of ``ds`` whose frames can be read with their labels (the others left out, said once)."""
    good, bad = [], []
    for r in ds.records:
        try:
            ds.load_labelled(r)
            good.append(r)
        except FrameError as e:
            bad.append(str(e))
    if bad:
        print(f"  {len(bad)} frame(s) of {ds.given_root} left out, e.g. {bad[0]}", file=sys.stderr)
    return good


@dataclasses.dataclass
class RealData:
    """The datasets of a run, the frames both methods train on and score, their features and the folds.

    Attributes
    ----------
    syn, rl, aug : UMDDataset or None
        The synthetic frames (``None`` for the CNN, which renders its own), the real frames and their
        augmented copies (``None`` without ``augment``).
    syn_rec, real_rec, aug_rec : list
        Their records that take part: the frames S-HMP could code (or, for the SRF alone, could read).
    features : dict
        ``id(dataset) -> {stem: (FrameFeatures, ranks)}`` (empty dicts when S-HMP is not scored).
    encoder : HMPEncoder or None
        The dictionaries learned on the synthetic frames.
    encoder_key : str or None
        Their cache key (codes other synthetic data with the same dictionaries).
    groups : list of list of str
        The real tools of each fold (:func:`tool_folds`).
    """

    syn: object
    rl: object
    aug: object
    syn_rec: list
    real_rec: list
    aug_rec: list
    features: dict
    encoder: object
    groups: list
    encoder_key: str | None = None

    @property
    def real_features(self) -> dict:
        """``{stem: (FrameFeatures, ranks)}`` of the real frames."""
        return self.features[id(self.rl)]

    def frame_features(self, pairs) -> list:
        """The FrameFeatures of ``(dataset, record)`` pairs."""
        return [self.features[id(d)][r.stem][0] for d, r in pairs]


def load_data(s: RealSettings) -> RealData:
    """Read the datasets of ``s``, code their frames (S-HMP) and deal the real tools into folds."""

    params = s.params
    store = ArrayStore(s.cache_dir or default_cache_dir())
    syn = UMDDataset(s.synthetic, frames="labelled") if s.synthetic is not None else None
    rl = UMDDataset(s.real, frames="labelled")
    aug = None
    if s.augment:
        aug = augmented_dataset(s.real, int(s.augment), s.seed,
                                store.root / "augmented" / f"{Path(s.real).name}-{s.augment}")
    syn_feats, real_feats, aug_feats, encoder, enc_key = {}, {}, {}, None, None
    if s.use_shmp:
        syn_bank = FeatureBank(syn, params, store, n_jobs=s.n_jobs, progress=s.progress)
        real_bank = FeatureBank(rl, params, store, n_jobs=s.n_jobs, progress=s.progress)
        encoder, enc_key = syn_bank.encoder(syn, list(CHAPTER2_KINDS), s.seed, label="synthetic (all tools)")
        syn_feats = syn_bank.features(syn.records, encoder, enc_key, desc="synthetic features")
        real_feats = real_bank.features(rl.records, encoder, enc_key, desc="real features")
        if aug is not None:
            aug_feats = FeatureBank(aug, params, store, n_jobs=s.n_jobs, progress=s.progress).features(
                aug.records, encoder, enc_key, desc="augmented real features")
        # both methods train on and score the frames S-HMP could code
        syn_rec = [r for r in syn.records if r.stem in syn_feats]
        real_rec = [r for r in rl.records if r.stem in real_feats]
        aug_rec = [r for r in aug.records if r.stem in aug_feats] if aug is not None else []
    else:
        syn_rec, real_rec = (readable_records(syn) if syn is not None else []), readable_records(rl)
        aug_rec = readable_records(aug) if aug is not None else []
    return RealData(syn, rl, aug, syn_rec, real_rec, aug_rec,
                    {id(syn): syn_feats, id(rl): real_feats, id(aug): aug_feats}, encoder,
                    tool_folds([r.tool for r in real_rec], s.folds), enc_key)
