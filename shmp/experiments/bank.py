"""The feature bank: HMP dictionaries and per-frame features, computed once, kept on disk.

An experiment codes the same frames with the same dictionaries again and
again (every model, every rerun, every experiment on the same training
tools): :class:`FeatureBank` learns each encoder and extracts each frame's
superpixels, region graph and pooled HMP features once, and keeps them in
the on-disk cache of :mod:`shmp.experiments.cache`, keyed by the content of
the frames and the configuration.

Extraction is spread over frames with joblib (``n_jobs`` local processes)
or, inside :func:`shmp.core.cluster.use_scheduler` (``--scheduler``), over a
Dask cluster's workers whatever ``n_jobs`` says: the encoder is sent to every
worker once (``scatter(broadcast=True)``), each task codes a few frames and
writes their features into the cache itself (atomically: a killed worker
leaves no partial entry, and its tasks are redone elsewhere), and only the
frames' names and errors come back. The dataset and the cache must then lie
at the same paths on every worker (shared storage).

Entries hold the features compactly (float16, compressed:
:func:`shmp.experiments.cache.pack_features`). ``features(..., lazy=True)``
returns a :class:`CachedFeatures`, a mapping that reads a frame's entry
when it is looked up, and whose :meth:`CachedFeatures.frames` is the
sequence that :meth:`shmp.model.SHMP.fit_features` trains from one frame
at a time (:class:`CachedFrame`, each array read when asked for): an
experiment then holds a few frames' features, never a split's.
"""

from __future__ import annotations

import dataclasses
import os
import time
import warnings
import zipfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from joblib import Parallel, delayed
from tqdm.auto import tqdm

from shmp.core.cluster import cluster_client, cluster_slots
from shmp.core.errors import DataError, FrameError
from shmp.core.parallel import cluster_tasks
from shmp.core.runtime import limit_process_threads
from shmp.crf import pairwise_weights
from shmp.experiments.cache import (
    ArrayStore,
    config_key,
    frame_key,
    pack_features,
    unpack_features,
)
from shmp.hmp import HMPEncoder, get_architecture
from shmp.io import UMDDataset
from shmp.model import SHMP, FrameFeatures
from shmp.superpixels import RegionGraph

__all__ = ["CachedFeatures", "CachedFrame", "FeatureBank", "readable_frames"]

#: The dataset's warning that it assumes the Primesense intrinsics with the
#: principal point at the image centre: every extraction task opens the
#: dataset afresh and would repeat it, once per task, after the bank's own
#: dataset has given it.
_CENTRE_INTRINSICS_WARNING = r".*frames are not 640x480 .*no intrinsics\.json"


def _task_extract(base_params, enc_state, root, records, n_threads):
    """Extract FrameFeatures for some records (a joblib/Dask task; pure)."""

    limit_process_threads(n_threads)
    ds = UMDDataset(root, frames="all")
    model = SHMP(**base_params)
    enc = HMPEncoder.from_state(*enc_state)
    out = []
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=_CENTRE_INTRINSICS_WARNING, category=UserWarning)
        for rec in records:
            try:
                frame = ds.load_labelled(rec)
                ff = model.extract(frame, enc)
                ff.group = rec.tool
                ff.name = rec.stem
                arrays = ff.to_arrays()
                if frame.ranks is not None:
                    arrays["ranks"] = frame.ranks
                out.append((rec, arrays, None))
            except FrameError as e:
                out.append((rec, None, str(e)))
    return out


def _task_extract_to_store(base_params, enc_state, root, records, keys, store_root):
    """A cluster task: extract some records into the store; ``([(stem, error or None)], worker pid)``."""
    store = ArrayStore(store_root)
    out = []
    for rec, arrays, err in _task_extract(base_params, enc_state, root, records, 1):
        if err is None:
            store.save("features", keys[rec.stem], pack_features(arrays), {"frame": rec.stem})
        out.append((rec.stem, err))
    return out, os.getpid()


class FeatureBank:
    """Per-frame features of one encoder, computed once and kept on disk.

    Parameters
    ----------
    dataset : UMDDataset
    base_params : dict
        :class:`~shmp.model.SHMP` parameters for segmentation and coding
        (:meth:`~shmp.experiments.config.SizePreset.model_params`).
    store : ArrayStore
    n_jobs : int
        Worker processes for feature extraction.
    progress : bool

    Attributes
    ----------
    bad : dict
        ``{frame stem: reason}`` of the frames that could not be read or coded;
        they are left out of every split.
    worker_pids : set of int
        The processes of the cluster's workers that ran extraction tasks
        (empty without a cluster).
    """

    def __init__(self, dataset: UMDDataset, base_params: dict, store: ArrayStore, n_jobs: int = 1,
                 progress: bool = True):
        self.dataset = dataset
        self.base_params = dict(base_params)
        self.store = store
        self.n_jobs = n_jobs
        self.progress = progress
        self.bad: dict[str, str] = {}
        self.worker_pids: set[int] = set()

    # encoders --------------------------------------------------------------
    def encoder(self, train: UMDDataset, kinds, seed: int, label: str = ""):
        """HMP dictionaries learned from ``train`` only (cached): ``(encoder, cache key)``."""

        keys = sorted(frame_key(r) for r in train.records)
        arch = get_architecture(self.base_params.get("hmp_preset", "thesis")).to_dict()
        key = config_key("encoder", keys, list(kinds), self.base_params.get("hmp_preset"), arch,
                         self.base_params.get("patch_norm", "bo"), self.base_params.get("dict_frames"), seed)
        hit = self.store.load("encoders", key)
        if hit is not None:
            return HMPEncoder.from_state(*hit), key
        model = SHMP(**{**self.base_params, "features": list(kinds), "random_state": seed,
                        "progress": self.progress})
        t0 = time.perf_counter()
        model.fit_encoder(readable_frames(train, self.bad))
        arrays, meta = model.encoder_.get_state()
        self.store.save("encoders", key, arrays, meta)
        if self.progress:
            print(f"  dictionaries {label}: learned from {len(train)} frames in {time.perf_counter() - t0:.0f} s")
        return model.encoder_, key

    # features --------------------------------------------------------------
    def features(self, records, encoder, enc_key: str, desc: str = "features", lazy: bool = False):
        """``{stem: (FrameFeatures, ranks)}`` for the records (bad frames left out).

        Frames not in the cache are extracted first. ``lazy=False`` reads
        every entry now (all features in memory); ``lazy=True`` returns a
        :class:`CachedFeatures` that reads an entry when it is looked up
        (the same features), and whose ``frames()`` trains a model one
        frame at a time.
        """

        defaults = SHMP().get_params()
        seg_cfg = {k: self.base_params.get(k, defaults[k])
                   for k in ("n_segments", "slic_alpha", "slic_beta", "slic_gamma", "slic_sigma",
                             "segment_reference")}
        if self.base_params.get("roi") is not None:  # ROI features are other features (keys without it unchanged)
            seg_cfg["roi"] = self.base_params["roi"]
        keys = {r.stem: config_key("features", frame_key(r), enc_key, seg_cfg) for r in records}
        todo = [r for r in records if r.stem not in self.bad and not self._usable(keys[r.stem], lazy)]
        if todo:
            self._extract(todo, encoder, keys, desc)
        if lazy:
            good = []
            for r in records:
                if r.stem in self.bad:
                    continue
                if not self._usable(keys[r.stem], True):
                    self.bad[r.stem] = "features could not be computed"
                    continue
                good.append(r)
            return CachedFeatures({r.stem: (self.store.path("features", keys[r.stem]), r.tool) for r in good})
        out = {}
        for r in records:
            if r.stem in self.bad:
                continue
            hit = self.store.load("features", keys[r.stem])
            if hit is None:
                self.bad[r.stem] = "features could not be computed"
                continue
            arrays = unpack_features(hit[0])
            ranks = arrays.pop("ranks", None)
            out[r.stem] = (FrameFeatures.from_arrays(arrays, group=r.tool, name=r.stem), ranks)
        return out

    def _usable(self, key: str, check: bool) -> bool:
        """Whether the entry exists (and, with ``check``, its archive lists the arrays of a frame)."""
        if not self.store.has("features", key):
            return False
        return not check or _entry_ok(self.store.path("features", key))

    def _extract(self, todo, encoder, keys, desc):
        """Extract the features of ``todo`` into the store (bad frames recorded)."""

        enc_state = encoder.get_state()
        params = {**self.base_params, "progress": False, "n_jobs": 1}
        client = cluster_client()
        if client is not None:
            return self._extract_on_cluster(client, todo, enc_state, params, keys, desc)
        n_jobs = max(1, min(int(self.n_jobs), len(todo)))
        # small tasks: each result is cached as soon as it returns (an
        # interrupted run loses little) and a worker never holds many frames
        size = max(1, min(4, -(-len(todo) // (4 * n_jobs))))
        chunks = [todo[i:i + size] for i in range(0, len(todo), size)]
        bar = tqdm(total=len(todo), desc=desc, unit="frame", disable=not self.progress)
        if n_jobs == 1:
            results = (_task_extract(params, enc_state, self.dataset.given_root, [r], 0) for r in todo)
        else:
            results = Parallel(n_jobs=n_jobs, return_as="generator_unordered")(
                delayed(_task_extract)(params, enc_state, self.dataset.given_root, c, 1) for c in chunks)
        for batch in results:
            for rec, arrays, err in batch:
                if err is not None:
                    self.bad[rec.stem] = err
                else:
                    self.store.save("features", keys[rec.stem], pack_features(arrays), {"frame": rec.stem})
                bar.update(1)
        bar.close()

    def _extract_on_cluster(self, client, todo, enc_state, params, keys, desc):
        """:meth:`_extract` on a Dask cluster: the workers write the store, names and errors come back."""

        size = max(1, min(4, -(-len(todo) // (4 * cluster_slots(client)))))
        # absolute paths: a worker's working folder may be another
        todo = [dataclasses.replace(r, folder=Path(r.folder).resolve()) for r in todo]
        chunks = [todo[i:i + size] for i in range(0, len(todo), size)]
        [enc] = client.scatter([enc_state], broadcast=True, hash=False)
        root, store_root = str(self.dataset.given_root.resolve()), str(self.store.root.resolve())
        tasks = ((params, enc, root, c, {r.stem: keys[r.stem] for r in c}, store_root) for c in chunks)
        try:
            with tqdm(total=len(todo), desc=desc, unit="frame", disable=not self.progress) as bar:
                for _, (status, pid) in cluster_tasks(client, _task_extract_to_store, tasks):
                    self.worker_pids.add(pid)
                    for stem, err in status:
                        if err is not None:
                            self.bad[stem] = err
                    bar.update(len(status))
        finally:
            client.cancel([enc])


def readable_frames(ds: UMDDataset, bad: dict) -> UMDDataset:
    """The readable frames of ``ds``, as a dataset (the unreadable ones recorded in ``bad``)."""
    good = []
    for r in ds.records:
        if r.stem in bad:
            continue
        try:
            ds.load(r)
            good.append(r)
        except FrameError as e:
            bad[r.stem] = str(e)
    return ds.with_records(good)


def _entry_ok(path) -> bool:
    """Whether a feature entry's archive opens and lists its features and segments (not decoded)."""
    try:
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
    except (OSError, zipfile.BadZipFile):
        return False
    return "segments.npy" in names and bool({"X16.npy", "X.npy"} & names)


class CachedFrame:
    """A cached frame's :class:`~shmp.model.FrameFeatures`, each array read from its entry when asked for.

    What :meth:`shmp.model.SHMP.fit_features` needs of a frame, attribute
    for attribute (``X``, ``segments``, ``labels``, ``graph``, ``weights``,
    ``active``, ``n_rows``, ``group``, ``name``), without holding any: the
    first pass of training reads the labels and segments, the second the
    features. :meth:`load` reads the whole frame.

    Parameters
    ----------
    path : Path
        The entry (:meth:`~shmp.experiments.cache.ArrayStore.path`).
    group, name : str
        The frame's tool and stem.
    """

    def __init__(self, path, group, name):
        self.path, self.group, self.name = Path(path), group, name

    def _read(self, *names):
        try:
            with np.load(self.path, allow_pickle=False) as z:
                return [z[n] if n in z.files else None for n in names]
        except Exception as e:  # noqa: BLE001 - the entry went bad after it was listed
            raise DataError(self.path, f"feature cache entry unreadable ({e}); delete it and rerun") from None

    @property
    def X(self) -> np.ndarray:
        x16, x = self._read("X16", "X")
        return unpack_features({"X16": x16} if x16 is not None else {"X": x})["X"]

    @property
    def n_rows(self) -> int:
        """Rows of ``X``, from its header (not decoded)."""
        try:
            with zipfile.ZipFile(self.path) as z:
                name = "X16.npy" if "X16.npy" in z.namelist() else "X.npy"
                with z.open(name) as f:
                    fmt = np.lib.format
                    read = fmt.read_array_header_1_0 if fmt.read_magic(f) == (1, 0) else fmt.read_array_header_2_0
                    shape = read(f)[0]
        except Exception as e:  # noqa: BLE001
            raise DataError(self.path, f"feature cache entry unreadable ({e}); delete it and rerun") from None
        return int(shape[0])

    @property
    def segments(self) -> np.ndarray:
        return self._read("segments")[0]

    @property
    def labels(self):
        return self._read("labels")[0]

    @property
    def active(self):
        a = self._read("active")[0]
        return None if a is None else np.asarray(a, dtype=bool)

    @property
    def graph(self):
        names = ("n_segments", "edges", "boundary_length", "n_pixels", "centroid", "mean_lab", "mean_normal")
        kw = dict(zip(names, self._read(*(f"graph_{n}" for n in names))))
        kw["n_segments"] = int(kw["n_segments"])
        return RegionGraph(**kw)

    @property
    def weights(self) -> np.ndarray:
        return pairwise_weights(self.graph)

    def load(self):
        """``(FrameFeatures, ranks)``: the whole entry, read once."""

        try:
            with np.load(self.path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except Exception as e:  # noqa: BLE001
            raise DataError(self.path, f"feature cache entry unreadable ({e}); delete it and rerun") from None
        arrays.pop("__meta__", None)
        arrays = unpack_features(arrays)
        ranks = arrays.pop("ranks", None)
        return FrameFeatures.from_arrays(arrays, group=self.group, name=self.name), ranks


class CachedFeatures(Mapping):
    """``{stem: (FrameFeatures, ranks)}`` of cached frames, each entry read when it is looked up.

    :meth:`FeatureBank.features` with ``lazy=True``. Iterating gives the
    stems; ``fdict[stem]`` and ``items()`` read one entry at a time.

    Parameters
    ----------
    entries : dict
        ``{stem: (entry path, tool)}``, in the records' order.
    """

    def __init__(self, entries: dict):
        self._entries = dict(entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __iter__(self):
        return iter(self._entries)

    def __getitem__(self, stem):
        path, tool = self._entries[stem]
        return CachedFrame(path, tool, stem).load()

    def frame(self, stem) -> CachedFrame:
        """The frame ``stem``, its arrays read when asked for."""
        path, tool = self._entries[stem]
        return CachedFrame(path, tool, stem)

    def frames(self, stems=None) -> list:
        """The frames (all, or ``stems`` in that order): a list of :class:`CachedFrame`."""
        return [self.frame(s) for s in (self._entries if stems is None else stems)]

