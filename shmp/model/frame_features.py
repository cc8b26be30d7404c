"""Per-frame extraction: geometry, superpixels, region graph and pooled HMP features.

Thesis chapter 2 (Fig. 2.1): "An RGB-D image is segmented into superpixels,
where each segment serves as a candidate part surface. For each superpixel,
hierarchical sparse codes are extracted from geometric features such as
depth, surface normal, and curvature information."

:func:`extract_frame_features` does this for one frame with a fitted HMP
encoder and returns a :class:`FrameFeatures`: everything the SVM and the CRF
need, as plain arrays an experiment can cache on disk
(:meth:`FrameFeatures.to_arrays` / :meth:`FrameFeatures.from_arrays`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from joblib import Parallel, delayed
from tqdm.auto import tqdm

from shmp.core.cluster import cluster_client, cluster_slots
from shmp.core.errors import ConfigError, DataError
from shmp.core.parallel import cluster_tasks
from shmp.core.runtime import limit_process_threads
from shmp.crf import pairwise_weights
from shmp.geometry import (
    ROI_MODES,
    backproject,
    clean_depth,
    raw_feature_maps,
    region_of_interest,
    segments_in_roi,
    surface_normals,
)
from shmp.geometry.color import rgb_to_lab
from shmp.io.frame import Frame
from shmp.superpixels import RegionGraph, region_adjacency, rgbd_slic, segments_for_shape
from shmp.superpixels.slic import REFERENCE_SHAPE

__all__ = [
    "FrameFeatures",
    "SpilledFeatures",
    "extract_frame_features",
    "extract_frames",
    "frame_geometry",
    "frame_group",
    "segment_frame",
]


@dataclass(eq=False)
class FrameFeatures:
    """Everything the SVM and CRF need from one frame (cacheable).

    Attributes
    ----------
    X : ndarray of float32, shape (n_segments, n_features)
        Pooled HMP features (all kinds of the encoder that made them).
    segments : ndarray of int32, shape (H, W)
    graph : RegionGraph
    labels : ndarray of uint8, shape (H, W), or None
        Ground truth.
    group : str or None
        The tool, for grouped folds.
    name : str
    active : ndarray of bool, shape (n_segments,), or None
        The segments that were coded (a region of interest, see
        :func:`extract_frame_features`); the others have zero rows and are
        background. None: every segment was coded.
    """

    X: np.ndarray
    segments: np.ndarray
    graph: object
    labels: np.ndarray | None = None
    group: str | None = None
    name: str = ""
    active: np.ndarray | None = None
    _weights: np.ndarray | None = field(default=None, repr=False)

    def to_arrays(self) -> dict:
        """Plain arrays (for ``np.savez``; rebuild with :meth:`from_arrays`)."""
        g = self.graph
        out = {"X": self.X, "segments": self.segments,
               "graph_n_segments": np.int64(len(np.asarray(g.n_pixels))),
               "graph_edges": np.asarray(g.edges), "graph_boundary_length": np.asarray(g.boundary_length),
               "graph_n_pixels": np.asarray(g.n_pixels), "graph_centroid": np.asarray(g.centroid),
               "graph_mean_lab": np.asarray(g.mean_lab), "graph_mean_normal": np.asarray(g.mean_normal)}
        if self.labels is not None:
            out["labels"] = self.labels
        if self.active is not None:
            out["active"] = np.asarray(self.active, dtype=bool)
        return out

    @classmethod
    def from_arrays(cls, arrays, group=None, name="") -> FrameFeatures:
        """Rebuild from :meth:`to_arrays` output (e.g. read back from a cache)."""

        kw = {k[len("graph_"):]: np.asarray(arrays[k]) for k in arrays if k.startswith("graph_")}
        kw["n_segments"] = int(kw["n_segments"])
        labels = np.asarray(arrays["labels"]) if "labels" in arrays else None
        active = np.asarray(arrays["active"], dtype=bool) if "active" in arrays else None
        return cls(np.asarray(arrays["X"]), np.asarray(arrays["segments"]), RegionGraph(**kw), labels, group, name,
                   active)

    @property
    def n_rows(self) -> int:
        """Rows of ``X``: the frame's segment ids."""
        return len(self.X)

    @property
    def weights(self) -> np.ndarray:
        """Edge weights of eq. 2.4 (computed once)."""
        if self._weights is None:
            self._weights = pairwise_weights(self.graph)
        return self._weights


def frame_group(frame: Frame, index: int = 0) -> str:
    """The group of a frame for grouped folds: its tool, or ``frame<index>`` without an id."""
    return frame.id.tool if frame.id is not None else f"frame{index}"


def frame_geometry(frame: Frame):
    """3D points, surface normals and CIELAB colour of a frame: ``(points, normals, lab)``.

    The depth is cleaned first (:func:`shmp.geometry.clean_depth`); points
    are in metres in the camera frame, NaN where depth is missing.

    Raises
    ------
    DataError
        If ``frame`` is not a :class:`~shmp.io.Frame`.
    """

    if not isinstance(frame, Frame):
        raise DataError(None, f"expected a shmp.io.Frame, got {type(frame).__name__}")
    filled, _ = clean_depth(frame.depth)
    points = backproject(filled, frame.intrinsics)
    normals = surface_normals(points)
    lab = rgb_to_lab(frame.rgb)
    return points, normals, lab


def segment_frame(frame: Frame, n_segments: int = 300, slic_alpha: float = 1.0, slic_beta: float = 0.05,
                  slic_gamma: float = 0.125, segment_reference=REFERENCE_SHAPE, slic_sigma: float = 2.0):
    """Superpixels of a frame (section 2.3): ``(segments, graph, points, normals)``.

    Parameters
    ----------
    frame : Frame
    n_segments : int
        Target number of superpixels of a frame of ``segment_reference``
        size (thesis: about 300 for 640x480).
    slic_alpha, slic_beta, slic_gamma : float
        Eq. 2.1 weights of the RGB-D SLIC (thesis: 1, 0.05, 0.125).
    slic_sigma : float, default 2.0
        Gaussian smoothing (pixels) of the CIELAB colour before clustering
        (:func:`shmp.superpixels.rgbd_slic`'s ``sigma``): sensor colour noise
        would otherwise dominate eq. 2.1; 0 is the unsmoothed colour.
    segment_reference : tuple (H, W) or None, default (480, 640)
        Frames of other sizes get superpixels of the same size in pixels
        (:func:`shmp.superpixels.segments_for_shape`), so a crop is
        segmented like the same region of the full frame; None gives every
        frame ``n_segments``.

    Returns
    -------
    segments : ndarray of int32, shape (H, W)
    graph : RegionGraph
        The region adjacency graph with the terms of eq. 2.4.
    points, normals : ndarray, shape (H, W, 3)
        As :func:`frame_geometry`.
    """

    points, normals, lab = frame_geometry(frame)
    n = segments_for_shape(frame.rgb.shape, n_segments, segment_reference)
    segments = rgbd_slic(frame.rgb, points, normals, n_segments=n, alpha=float(slic_alpha),
                         beta=float(slic_beta), gamma=float(slic_gamma), intrinsics=frame.intrinsics, lab=lab,
                         sigma=float(slic_sigma))
    segments = np.ascontiguousarray(segments, dtype=np.int32)
    graph = region_adjacency(segments, points, lab, normals)
    return segments, graph, points, normals


def check_roi(roi):
    """``roi`` if it is one of :data:`~shmp.geometry.ROI_MODES` or an (H, W) bool mask; ConfigError otherwise."""
    if roi is None or (isinstance(roi, str) and roi in ROI_MODES):
        return roi
    if isinstance(roi, np.ndarray) and roi.ndim == 2 and roi.dtype == bool:
        return roi
    raise ConfigError(f"roi must be None, 'auto', 'support-plane' or an (H, W) boolean mask, got {roi!r}")


def _features_and_geometry(frame: Frame, encoder, index: int = 0, roi=None, **segmentation):
    """:func:`extract_frame_features` plus the frame's points and normals (for predictions)."""

    roi = check_roi(roi)
    segments, graph, points, normals = segment_frame(frame, **segmentation)
    maps = raw_feature_maps(frame, tuple(encoder.kinds_), points=points, normals=normals)
    active = None
    if roi is not None:
        mask = region_of_interest(points, frame.rgb, roi)[0] if isinstance(roi, str) else roi
        if mask is not None and mask.shape != segments.shape:
            raise ConfigError(f"roi mask {mask.shape} does not match the frame {segments.shape}")
        active = None if mask is None else segments_in_roi(segments, mask)
    X = np.asarray(encoder.encode(maps, segments, keep=active), dtype=np.float32)
    ff = FrameFeatures(X, segments, graph, frame.labels, frame_group(frame, index), frame.name, active)
    return ff, points, normals


def extract_frame_features(frame: Frame, encoder, *, n_segments: int = 300, slic_alpha: float = 1.0,
                           slic_beta: float = 0.05, slic_gamma: float = 0.125, segment_reference=REFERENCE_SHAPE,
                           index: int = 0, roi=None, slic_sigma: float = 2.0) -> FrameFeatures:
    """Superpixels, region graph and pooled HMP features of one frame.

    Parameters
    ----------
    frame : Frame
    encoder : HMPEncoder
        Fitted; codes every kind in its ``kinds_``.
    n_segments, slic_alpha, slic_beta, slic_gamma, segment_reference, slic_sigma
        Superpixel parameters (:func:`segment_frame`), as the
        :class:`~shmp.model.SHMP` parameters of the same names.
    index : int
        The frame's position, naming its group when it has no tool id.
    roi : None, "auto", "support-plane" or ndarray (H, W) bool
        Code only the superpixels with at least 5 % of their pixels in a
        region of interest (:func:`shmp.geometry.segments_in_roi`): the
        points off the dominant support plane
        (:func:`shmp.geometry.region_of_interest` in that mode: ``"auto"``
        only where the region serves, else the whole frame) or a given mask. Their rows
        are those of the whole frame (:meth:`shmp.hmp.HMPEncoder.encode`
        with ``keep``), the others are zero and marked inactive
        (``FrameFeatures.active``): a model labels them background. None
        (default) codes every superpixel.

    Returns
    -------
    FrameFeatures
        With the frame's ground truth (if any), its tool as ``group`` and its
        name.
    """
    return _features_and_geometry(frame, encoder, index, roi, n_segments=n_segments, slic_alpha=slic_alpha,
                                  slic_beta=slic_beta, slic_gamma=slic_gamma,
                                  segment_reference=segment_reference, slic_sigma=slic_sigma)[0]


def _extract_task(frame, encoder, index, segmentation):
    return _features_and_geometry(frame, encoder, index, **segmentation)[0]  # roi rides in segmentation


def _extract_batch(frames, encoder, start, segmentation):
    """A cluster task of :func:`extract_frames`: frames ``start, start + 1, ...`` on one thread."""

    limit_process_threads(1)
    return [_extract_task(f, encoder, start + k, segmentation) for k, f in enumerate(frames)]


def extract_frames(frames, encoder, *, n_jobs: int = 1, progress: bool = False, start: int = 0,
                   **segmentation) -> list:
    """:func:`extract_frame_features` over a sequence of frames, with a progress bar.

    Parameters
    ----------
    frames : sequence of Frame
    encoder : HMPEncoder
    n_jobs : int
        Worker processes (joblib/loky); 1 extracts here, one frame after the
        other. The result does not depend on it. Inside
        :func:`shmp.core.cluster.use_scheduler` the frames go to the cluster's
        workers instead, whatever ``n_jobs``: the encoder is sent to every
        worker once, the frames in tasks of a few frames each.
    progress : bool
    start : int, default 0
        The position of ``frames[0]`` in a longer sequence (the groups'
        numbering, below), when the frames come in chunks.
    **segmentation
        ``n_segments``, ``slic_alpha``, ``slic_beta``, ``slic_gamma``,
        ``slic_sigma``, ``segment_reference``, and ``roi`` (:func:`extract_frame_features`).

    Returns
    -------
    list of FrameFeatures
        In the order of ``frames``; frame ``i`` without a tool id is in group
        ``frame<start + i>``.

    Raises
    ------
    DataError
        From a frame that cannot be coded (on a cluster, the worker's error).
    """

    n = len(frames)
    bar = {"total": n, "desc": "superpixels + HMP features", "unit": "frame", "disable": not progress}
    client = cluster_client()
    if client is not None and n:
        size = max(1, min(4, -(-n // (4 * cluster_slots(client)))))
        starts = list(range(0, n, size))
        [enc] = client.scatter([encoder], broadcast=True, hash=False)
        out = [None] * n
        with tqdm(**bar) as pbar:
            # frames are read as tasks are submitted: a few tasks' frames in the client at a time
            tasks = (([frames[i] for i in range(s0, min(n, s0 + size))], enc, start + s0, segmentation)
                     for s0 in starts)
            for k, batch in cluster_tasks(client, _extract_batch, tasks):
                out[starts[k]:starts[k] + len(batch)] = batch
                pbar.update(len(batch))
        client.cancel([enc])
        return out
    if n_jobs == 1 or n <= 1:
        return [_extract_task(frames[i], encoder, start + i, segmentation) for i in tqdm(range(n), **bar)]

    par = Parallel(n_jobs=int(n_jobs), backend="loky", return_as="generator")
    return list(tqdm(par(delayed(_extract_task)(frames[i], encoder, start + i, segmentation) for i in range(n)),
                     **bar))


class SpilledFeatures(Sequence):
    """Frames' :class:`FrameFeatures` kept in a folder, one ``.npz`` each, read back when indexed.

    What :meth:`shmp.model.SHMP.fit` trains from under a memory budget:
    the features of every frame are written as they are extracted (at most
    a chunk of frames in memory) and training reads them one at a time.
    The values are stored exactly (float32, compressed), so a model trained
    from them is the one trained from the features in memory.

    Parameters
    ----------
    folder : path-like
        Created if absent; its files are this object's.
    """

    def __init__(self, folder):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self._meta: list = []

    def __len__(self) -> int:
        return len(self._meta)

    def append(self, ff: FrameFeatures) -> None:
        """Write one frame's features (the next index)."""
        arrays = ff.to_arrays()
        np.savez_compressed(self.folder / f"{len(self._meta):07d}.npz", **arrays)
        self._meta.append((ff.group, ff.name))

    def __getitem__(self, i) -> FrameFeatures:
        if not -len(self) <= i < len(self):
            raise IndexError(i)
        i = i % len(self)
        group, name = self._meta[i]
        with np.load(self.folder / f"{i:07d}.npz", allow_pickle=False) as z:
            return FrameFeatures.from_arrays({k: z[k] for k in z.files}, group=group, name=name)

    @classmethod
    def extract(cls, frames, encoder, folder, *, n_jobs: int = 1, progress: bool = False, chunk: int | None = None,
                **segmentation) -> SpilledFeatures:
        """:func:`extract_frames` of ``frames`` into ``folder``, ``chunk`` frames at a time (default 4 per job).

        The result equals ``extract_frames(frames, encoder, ...)`` frame for frame.
        """
        out = cls(folder)
        n = len(frames)
        size = max(1, int(chunk) if chunk else 4 * max(1, int(n_jobs) if n_jobs > 0 else 4))
        with tqdm(total=n, desc="superpixels + HMP features", unit="frame", disable=not progress) as bar:
            for s0 in range(0, n, size):
                part = [frames[i] for i in range(s0, min(n, s0 + size))]
                for ff in extract_frames(part, encoder, n_jobs=n_jobs, progress=False, start=s0, **segmentation):
                    out.append(ff)
                bar.update(len(part))
        return out
