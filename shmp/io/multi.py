"""Training frames from several datasets at once, each with a weight and augmented copies.

:class:`MultiDataset` puts the frames of several :class:`~shmp.io.UMDDataset`
folders (e.g. the synthetic data, then a folder of real frames) in one
sequence that :meth:`shmp.model.SHMP.fit` takes as it takes one dataset::

    data = MultiDataset([UMDDataset(synthetic), UMDDataset(real)], weights=[1.0, 5.0])
    train, _ = data.split("category_split")       # the same tools kept in both
    train = train.augmented(4, seed=0)            # 4 copies of every real frame
    model.fit(train, frame_weight=train.frame_weight)

- One split applies to every dataset **by tool name**: the synthetic tools
  carry the real tool names, so ``category_split`` keeps the real test tools
  unseen in both.
- A dataset's weight multiplies the SVM sample weight of every superpixel of
  its frames (``frame_weight`` per frame, given to ``fit``); the weights are
  part of :meth:`MultiDataset.describe`, which the model file stores as its
  data manifest.
- Augmented copies (:mod:`shmp.io.augment`) are made when a frame is read,
  deterministically from the seed, the dataset's position and the frame's
  stem; they keep their source's tool name, so grouped cross-validation puts
  a frame, its copies and every other dataset's frames of the same tool in
  one group.
- Frames of different datasets may have any sizes.
"""

from __future__ import annotations

import math
import zlib
from typing import Iterator

import numpy as np

from shmp.core.errors import ConfigError, DataError
from shmp.io.augment import Augmentation, augment_frame
from shmp.io.dataset import UMDDataset
from shmp.io.frame import Frame
from shmp.io.splits import Split, load_split, meta_path

__all__ = ["MultiDataset", "check_weights", "check_augment", "MIN_WEIGHT", "MAX_WEIGHT"]


#: The range of a dataset's weight (``--data-weight``): beyond it the SVM's sample weights under- or overflow.
MIN_WEIGHT, MAX_WEIGHT = 1e-6, 1e6


def check_weights(weights, n: int, name: str = "weights") -> tuple[float, ...]:
    """One positive, finite weight per dataset (all 1 when ``weights`` is None).

    Parameters
    ----------
    weights : sequence of float or None
    n : int
        The number of datasets.
    name : str
        How the message names the parameter (e.g. ``"--data-weight"``).

    Raises
    ------
    ConfigError
        Naming ``name``: a count other than ``n``, or a weight that is not a
        number in :data:`MIN_WEIGHT` .. :data:`MAX_WEIGHT`.
    """
    if weights is None:
        return (1.0,) * n
    weights = list(weights)
    if len(weights) != n:
        raise ConfigError(f"{name}: {len(weights)} weight(s) for {n} dataset(s); give one weight per dataset, "
                          "in the same order")
    out = []
    for w in weights:
        try:
            v = float(w)
        except (TypeError, ValueError):
            raise ConfigError(f"{name} must be a positive number, got {w!r}") from None
        if isinstance(w, bool) or not math.isfinite(v) or v <= 0:
            raise ConfigError(f"{name} must be a positive number, got {w!r}")
        if not MIN_WEIGHT <= v <= MAX_WEIGHT:  # 1e-320 weighs every sample to zero: an all-background SVM
            raise ConfigError(f"{name} must lie in {MIN_WEIGHT:g} .. {MAX_WEIGHT:g}, got {w!r}")
        out.append(v)
    return tuple(out)


def check_augment(augment, datasets, name: str = "augment") -> tuple[int, ...]:
    """Augmented copies per frame of each dataset.

    Parameters
    ----------
    augment : int or sequence of int
        An int: that many copies of every frame of each *real* dataset
        (:attr:`UMDDataset.synthetic` false), none of the synthetic ones; a
        sequence: one count per dataset.
    datasets : sequence of UMDDataset
    name : str
        How the message names the parameter (e.g. ``"--augment"``).

    Raises
    ------
    ConfigError
        Naming ``name``: a negative or non-integer count, or a sequence of
        another length than ``datasets``.
    """
    def count(v):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise ConfigError(f"{name} must be an int >= 0, got {v!r}")
        return int(v)

    if isinstance(augment, (int, np.integer)) and not isinstance(augment, bool):
        k = count(augment)
        return tuple(0 if ds.synthetic else k for ds in datasets)
    if isinstance(augment, (str, bytes)) or not hasattr(augment, "__len__"):
        raise ConfigError(f"{name} must be an int or one int per dataset, got {augment!r}")
    if len(augment) != len(datasets):
        raise ConfigError(f"{name}: {len(augment)} count(s) for {len(datasets)} dataset(s)")
    return tuple(count(v) for v in augment)


def _as_dataset(d) -> UMDDataset:
    return d if isinstance(d, UMDDataset) else UMDDataset(d)


class MultiDataset:
    """The frames of several datasets as one sequence, with per-dataset weights.

    Parameters
    ----------
    datasets : sequence of UMDDataset or path-like
        In order; a path is opened as ``UMDDataset(path)`` (labelled frames).
    weights : sequence of float, optional
        One positive weight per dataset (default 1 each): it multiplies the
        sample weight of every superpixel of that dataset's frames
        (:attr:`frame_weight`, given to :meth:`shmp.model.SHMP.fit`).
    augment : int or sequence of int
        Augmented copies of each frame (:func:`check_augment`: an int counts
        for the real datasets only). Usually set on the training side with
        :meth:`augmented`.
    seed : int
        Seeds the augmentation (>= 0).
    augmentation : Augmentation, optional
        The ranges of the random augmentation (default ``Augmentation()``).

    Attributes
    ----------
    datasets : tuple of UMDDataset
    weights : tuple of float
    augment : tuple of int
    seed : int
    augmentation : Augmentation

    Notes
    -----
    The sequence lists each dataset's frames in turn, each frame followed
    by its augmented copies; ``len`` counts them all. Frames are read (and
    augmented) on access, one at a time.
    """

    def __init__(self, datasets, weights=None, *, augment=0, seed: int = 0, augmentation: Augmentation | None = None):
        self.datasets = tuple(_as_dataset(d) for d in datasets)
        if not self.datasets:
            raise ConfigError("datasets: give at least one dataset")
        self.weights = check_weights(weights, len(self.datasets))
        self.augment = check_augment(augment, self.datasets)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ConfigError(f"seed must be an int >= 0, got {seed!r}")
        self.seed = int(seed)
        self.augmentation = Augmentation() if augmentation is None else augmentation
        if not isinstance(self.augmentation, Augmentation):
            raise ConfigError(f"augmentation must be an Augmentation, got {type(self.augmentation).__name__}")
        self._index = [(d, r, k) for d, ds in enumerate(self.datasets)
                       for r in range(len(ds.records)) for k in range(1 + self.augment[d])]

    def _with(self, datasets=None, augment=None, seed=None, augmentation=None) -> "MultiDataset":
        return MultiDataset(self.datasets if datasets is None else datasets, self.weights,
                            augment=self.augment if augment is None else augment,
                            seed=self.seed if seed is None else seed,
                            augmentation=self.augmentation if augmentation is None else augmentation)

    # ------------------------------------------------------------- sequence
    def __len__(self) -> int:
        return len(self._index)

    def __repr__(self) -> str:
        parts = ", ".join(f"{ds.given_root.name}: {len(ds)} x{1 + a} w={w:g}"
                          for ds, w, a in zip(self.datasets, self.weights, self.augment))
        return f"MultiDataset([{parts}], {len(self)} frames)"

    def source(self, i: int):
        """``(dataset position, FrameRecord, copy)`` of frame ``i``; copy 0 is the frame itself."""
        d, r, k = self._index[i]
        return d, self.datasets[d].records[r], k

    def load(self, i: int) -> Frame:
        """Frame ``i``: read from its dataset, augmented when it is a copy."""
        d, rec, k = self.source(i)
        frame = self.datasets[d].load(rec)
        if k == 0:
            return frame
        entropy = [self.seed, d, zlib.crc32(rec.stem.encode()), k]
        return augment_frame(frame, 1, seed=np.random.SeedSequence(entropy), config=self.augmentation)[0]

    def __getitem__(self, i) -> Frame:
        if isinstance(i, slice):
            raise ConfigError("MultiDataset does not slice; use select, subsample or split")
        n = len(self)
        i = int(i)
        if not -n <= i < n:
            raise IndexError(f"frame {i} of {n}")
        return self.load(i % n)

    def __iter__(self) -> Iterator[Frame]:
        for i in range(len(self)):
            yield self.load(i)

    # ----------------------------------------------------------- per frame
    @property
    def frame_weight(self) -> np.ndarray:
        """Each frame's weight (its dataset's), float64 of shape ``(len(self),)``."""
        return self._per_frame(np.asarray(self.weights, dtype=np.float64))

    def _per_frame(self, values: np.ndarray) -> np.ndarray:
        """``values`` (one per dataset) for every frame, in order."""
        return values[np.array([d for d, _, _ in self._index], dtype=np.int64)] if self._index else values[:0]

    @property
    def frame_domain(self) -> np.ndarray:
        """Each frame's domain, int64 of shape ``(len(self),)``: 0 for a synthetic dataset's, 1 for a real one's.

        What :meth:`shmp.model.SHMP.fit` takes as ``frame_domain`` to learn
        weights shared by both and a deviation for the real frames
        (``shmp train --adapt-domains``); augmented copies are of their
        dataset's domain.
        """
        return self._per_frame(np.array([0 if ds.synthetic else 1 for ds in self.datasets], dtype=np.int64))

    @property
    def groups(self) -> np.ndarray:
        """Each frame's tool (its cross-validation group), str of shape ``(len(self),)``."""
        return np.array([self.datasets[d].records[r].tool for d, r, _ in self._index], dtype=str)

    @property
    def tools(self) -> tuple[str, ...]:
        """Tool and scene names of every dataset, in order of first appearance."""
        return tuple(dict.fromkeys(t for ds in self.datasets for t in ds.tools))

    # ------------------------------------------------------------ selection
    def select(self, tools=None, categories=None) -> "MultiDataset":
        """The frames of the given tools and/or categories, in every dataset."""
        return self._with([ds.select(tools, categories) for ds in self.datasets])

    def subsample(self, per_tool: int | None = None, step: int = 1) -> "MultiDataset":
        """:meth:`UMDDataset.subsample` in every dataset (before augmentation)."""
        return self._with([ds.subsample(per_tool, step) for ds in self.datasets])

    def balanced(self) -> "MultiDataset":
        """The same frames, weighted so that every dataset weighs as much in total as the first.

        Dataset ``i`` with ``n_i`` frames (augmented copies included) gets
        the weight ``n_0 / n_i``: a few real frames beside many synthetic
        ones then count as much as all of those together.

        Raises
        ------
        ConfigError
            If a dataset has no frames.
        """
        counts = [len(ds) * (1 + a) for ds, a in zip(self.datasets, self.augment)]
        if min(counts) == 0:
            raise ConfigError("balanced weights need frames in every dataset")
        weights = [counts[0] / c for c in counts]
        return MultiDataset(self.datasets, weights, augment=self.augment, seed=self.seed,
                            augmentation=self.augmentation)

    def augmented(self, n, seed: int | None = None, augmentation: Augmentation | None = None) -> "MultiDataset":
        """The same frames with ``n`` augmented copies each (:func:`check_augment`).

        Parameters
        ----------
        n : int or sequence of int
            An int: copies of every frame of each real dataset; a sequence:
            one count per dataset.
        seed : int, optional
            Default: this set's seed.
        augmentation : Augmentation, optional
            Default: this set's ranges.
        """
        return self._with(augment=n, seed=seed, augmentation=augmentation)

    def split(self, split) -> tuple["MultiDataset", "MultiDataset"]:
        """Train and test sides of ``split`` in every dataset, by tool name.

        Parameters
        ----------
        split : str or Split
            A name (:func:`~shmp.io.load_split`), read from the first
            dataset's split files (or the shipped ones); the same tools are
            then selected in every dataset.

        Returns
        -------
        train, test : MultiDataset
            The test side has no augmented copies.

        Raises
        ------
        ConfigError
            An unknown split name.
        DataError
            When another dataset's own split file puts some tool on the
            other side than the first dataset's.
        """
        if isinstance(split, str):
            split = self._load_split(split)
        if not isinstance(split, Split):
            raise ConfigError(f"split must be a name or a Split, got {type(split).__name__}")
        sides = [ds.split(split) for ds in self.datasets]
        train = self._with([tr for tr, _ in sides])
        test = self._with([te for _, te in sides], augment=[0] * len(self.datasets))
        return train, test

    def _load_split(self, name: str) -> Split:
        first = load_split(name, self.datasets[0].root)
        if first.name == "all":
            return first
        fname = "category_10_fold.txt" if first.name.startswith("fold:") else f"{first.name}.txt"
        for ds in self.datasets[1:]:
            other = load_split(name, ds.root)
            clash = (set(first.train) & set(other.test)) | (set(first.test) & set(other.train))
            if clash:
                raise DataError(meta_path(fname, ds.root),
                                f"puts {len(clash)} tool(s) on the other side of {first.name!r} than "
                                f"{meta_path(fname, self.datasets[0].root)} (e.g. {min(clash)}); one split "
                                "applies to every dataset by tool name")
        return first

    # ------------------------------------------------------------- manifest
    def describe(self) -> dict:
        """What the frames are, for a model file's data manifest.

        One dataset of weight 1 without augmentation is described as that
        dataset alone (:meth:`UMDDataset.describe`). Otherwise:
        ``n_frames`` (augmented copies included), ``tools`` (every
        dataset's), and ``datasets``: per dataset its folder name
        (``dataset``, ``data_root``), ``weight``, ``augment`` (copies per
        frame), ``n_frames`` (without copies), ``synthetic``, ``tools`` and
        its ``manifest.json``; with augmentation also ``augmentation`` (the
        ranges and the seed).
        """
        if len(self.datasets) == 1 and self.weights[0] == 1.0 and self.augment[0] == 0:
            return self.datasets[0].describe()
        entries = []
        for ds, w, a in zip(self.datasets, self.weights, self.augment):
            e = ds.describe()
            e.update({"data_root": ds.given_root.resolve().name, "weight": float(w), "augment": int(a),
                      "synthetic": bool(ds.synthetic)})
            entries.append(e)
        out = {"n_frames": len(self), "tools": sorted({t for e in entries for t in e["tools"]}), "datasets": entries}
        if any(self.augment):
            out["augmentation"] = dict(self.augmentation.to_dict(), seed=self.seed)
        return out
