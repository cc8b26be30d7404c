"""A dataset folder in the UMD layout, listed lazily and read one frame at a time.

Layout (with or without a ``part-affordance-tools/`` prefix)::

    <root>/tools/<tool>/<tool>_<frame:08d>_rgb.jpg
                        <tool>_<frame:08d>_depth.png
                        <tool>_<frame:08d>_label.mat
                        <tool>_<frame:08d>_label_rank.mat
                        <tool>_<frame:08d>_material.png   optional: material ids (thesis 4.4.1)
    <root>/clutter/scene_0N/scene_0N_<frame:08d>_...
    <root>/intrinsics.json      optional: {"fx", "fy", "cx", "cy"}, 0-based
    <root>/manifest.json        optional: {"all_frames_labelled": true, ...}
    <root>/<split files>        optional: override the shipped official copies
"""

from __future__ import annotations

import os
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

from tqdm.auto import tqdm

from shmp.core.errors import ConfigError, DataError, FrameError
from shmp.core.files import read_json
from shmp.io.frame import Frame, Intrinsics, category_of
from shmp.io.splits import Split, load_split
from shmp.io.umd import SUFFIXES, read_frame

__all__ = ["FrameRecord", "UMDDataset", "default_label_rule", "find_dataset_root", "data_manifest"]

_STEM = re.compile(r"^(?P<tool>.+)_(?P<frame>\d{8})_rgb\.jpg$")


def default_label_rule(frame: int) -> bool:
    """Frames with human labels in the real dataset: ``frame % 3 == 1``."""
    return frame % 3 == 1


@dataclass(frozen=True)
class FrameRecord:
    """A frame's identity and file paths; reading it is :meth:`UMDDataset.load`."""

    tool: str
    frame: int
    folder: Path
    scene: bool = False
    paths: dict = field(default_factory=dict, compare=False, hash=False, repr=False)

    @property
    def category(self) -> str:
        return "clutter" if self.scene else category_of(self.tool)

    @property
    def stem(self) -> str:
        return f"{self.tool}_{self.frame:08d}"

    def path(self, kind: str) -> Path:
        return self.folder / f"{self.stem}{SUFFIXES[kind]}"


def find_dataset_root(root) -> Path:
    """The folder holding ``tools/`` or ``clutter/`` (accepts the prefix form)."""
    root = Path(root)
    if not root.exists():
        raise DataError(root, "dataset folder not found")
    if not root.is_dir():
        raise DataError(root, "not a folder")
    for cand in (root, root / "part-affordance-tools"):
        if (cand / "tools").is_dir() or (cand / "clutter").is_dir():
            return cand
    raise DataError(root, "no 'tools/' or 'clutter/' folder: not a dataset in the UMD layout")


class UMDDataset:
    """A dataset in the UMD RGB-D Part Affordance layout.

    Listing reads directory entries only; frames are read on access, one at a
    time.

    Parameters
    ----------
    root : path-like
        Dataset folder (``tools/`` and/or ``clutter/`` inside, optionally under
        ``part-affordance-tools/``).
    frames : {"labelled", "all"}
        ``"labelled"`` keeps the frames with reference (human) labels: every
        frame with a label file when ``manifest.json`` says
        ``"all_frames_labelled": true`` (synthetic data, hand-picked frames),
        otherwise those for which ``label_rule(frame)`` holds and a label file
        exists. ``"all"`` keeps every frame found, labelled or not.
    label_rule : callable int -> bool, optional
        Which frame numbers carry human labels; default ``frame % 3 == 1``
        (the real dataset's convention).
    include_clutter : bool
        List ``clutter/scene_0N`` frames too.
    intrinsics : Intrinsics, optional
        Overrides ``intrinsics.json`` and the Primesense default.

    Attributes
    ----------
    root : Path
    records : list of FrameRecord
    manifest : dict
    """

    def __init__(self, root, frames: str = "labelled", label_rule: Callable[[int], bool] | None = None,
                 include_clutter: bool = True, intrinsics: Intrinsics | None = None):
        if frames not in ("labelled", "all"):
            raise ConfigError(f"frames must be 'labelled' or 'all', got {frames!r}")
        self.given_root = Path(root)
        self.root = find_dataset_root(root)
        self.frames = frames
        self.label_rule = label_rule or default_label_rule
        self.include_clutter = include_clutter
        self.manifest = self._read_manifest()
        self._intrinsics_override = intrinsics
        self._intrinsics_file = self._read_intrinsics_file()
        self._warned_centre = False
        self.records = self._list()

    # ------------------------------------------------------------------ listing
    def _read_manifest(self) -> dict:
        """``manifest.json`` (a JSON object, :func:`shmp.core.files.read_json`), or ``{}`` without one.

        Raises
        ------
        DataError
            Naming the manifest: not a regular file, too large or deep, not a
            JSON object, or ``"status": "incomplete"`` (an interrupted
            ``shmp generate``).
        """
        for folder in (self.root, self.given_root):
            p = folder / "manifest.json"
            if os.path.lexists(p):
                m = read_json(p, what="manifest", limit=1 << 24)
                if not isinstance(m, dict):
                    raise DataError(p, f"manifest is not a JSON object (got a {type(m).__name__})")
                if m.get("status") == "incomplete":
                    raise DataError(p, "the dataset is marked incomplete: the shmp generate that wrote it did not "
                                       "finish (frames, intrinsics or split files may be missing); run it again")
                return m
        return {}

    def _read_intrinsics_file(self) -> Intrinsics | None:
        for folder in (self.root, self.given_root):
            p = folder / "intrinsics.json"
            if os.path.lexists(p):  # a FIFO or device there is refused, not skipped
                return Intrinsics.from_json(p)
        return None

    @property
    def all_frames_labelled(self) -> bool:
        return bool(self.manifest.get("all_frames_labelled", False))

    @property
    def synthetic(self) -> bool:
        """Whether the frames were rendered: ``manifest.json`` names a ``generator`` (``shmp generate`` does)."""
        return bool(self.manifest.get("generator"))

    def _list(self) -> list[FrameRecord]:
        groups = [("tools", False)] + ([("clutter", True)] if self.include_clutter else [])
        out = []
        for sub, scene in groups:
            top = self.root / sub
            if not top.is_dir():
                continue
            for tool_dir in sorted(os.scandir(top), key=lambda e: e.name):
                if not tool_dir.is_dir():
                    continue
                names = sorted(e.name for e in os.scandir(tool_dir.path))
                present = set(names)
                for name in names:
                    m = _STEM.match(name)
                    if m is None:
                        continue
                    tool, frame = m.group("tool"), int(m.group("frame"))
                    rec = FrameRecord(tool, frame, Path(tool_dir.path), scene)
                    if self.frames == "labelled":
                        if f"{rec.stem}{SUFFIXES['label']}" not in present:
                            continue
                        if not self.all_frames_labelled and not self.label_rule(frame):
                            continue
                    out.append(rec)
        return out

    # ---------------------------------------------------------------- selection
    def with_records(self, records) -> "UMDDataset":
        """The same dataset (root, manifest, intrinsics) holding only ``records``.

        Every selection (:meth:`select`, :meth:`subsample`, :meth:`split`,
        slicing) goes through here; no folder is listed again.
        """
        new = object.__new__(UMDDataset)
        new.__dict__.update(self.__dict__)
        new.records = list(records)
        return new

    def __len__(self) -> int:
        return len(self.records)

    def __repr__(self) -> str:
        return f"UMDDataset({str(self.given_root)!r}, {len(self)} frames, {len(self.tools)} tools)"

    @property
    def tools(self) -> tuple[str, ...]:
        """Tool and scene names present, in listing order."""
        return tuple(dict.fromkeys(r.tool for r in self.records))

    @property
    def categories(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(r.category for r in self.records))

    def select(self, tools=None, categories=None) -> "UMDDataset":
        """The frames of the given tools and/or categories."""
        recs = self.records
        if tools is not None:
            keep = set(tools)
            recs = [r for r in recs if r.tool in keep]
        if categories is not None:
            keep = set(categories)
            recs = [r for r in recs if r.category in keep]
        return self.with_records(recs)

    def subsample(self, per_tool: int | None = None, step: int = 1) -> "UMDDataset":
        """Every ``step``-th frame of each tool, at most ``per_tool`` of them."""
        counts: dict[str, int] = {}
        out = []
        for r in self.records:
            i = counts.get(r.tool, 0)
            counts[r.tool] = i + 1
            if i % step == 0 and (per_tool is None or i // step < per_tool):
                out.append(r)
        return self.with_records(out)

    def split(self, split) -> tuple["UMDDataset", "UMDDataset"]:
        """Train and test sides of ``split`` (a :class:`Split` or its name).

        The dataset's own split files override the shipped ones. For ``all``
        both sides hold every frame, clutter scenes included.
        """
        if isinstance(split, str):
            split = load_split(split, self.root)
        if not isinstance(split, Split):
            raise ConfigError(f"split must be a name or a Split, got {type(split).__name__}")
        if split.name == "all":
            return self.with_records(self.records), self.with_records(self.records)
        return self.select(split.train), self.select(split.test)

    def describe(self) -> dict:
        """What the frames are, for a model file's data manifest.

        ``n_frames``, ``dataset`` (the folder name), ``tools`` (sorted) and,
        when the folder has one, its ``manifest``.
        """
        m = {"n_frames": len(self), "dataset": self.root.name, "tools": sorted({r.tool for r in self.records})}
        if self.manifest:
            m["manifest"] = self.manifest
        return m

    # ------------------------------------------------------------------ reading
    def intrinsics_for(self, width: int, height: int) -> Intrinsics:
        """Intrinsics of a frame of this size in this dataset."""
        if self._intrinsics_override is not None:
            return self._intrinsics_override
        if self._intrinsics_file is not None:
            return self._intrinsics_file
        if (width, height) != (640, 480) and not self._warned_centre:
            self._warned_centre = True
            warnings.warn(
                f"{self.root}: frames are not 640x480 (first seen: {width}x{height}) and there is no intrinsics.json; "
                "using f = 570.3 px with the principal point at the image centre",
                stacklevel=3,
            )
        return Intrinsics.primesense(width, height)

    @property
    def intrinsics(self) -> Intrinsics | None:
        """The dataset-wide intrinsics if fixed by an override or ``intrinsics.json``."""
        return self._intrinsics_override or self._intrinsics_file

    def load(self, record: FrameRecord, load_labels: bool = True) -> Frame:
        """Read one frame; raises :class:`FrameError` naming the bad file."""
        f = read_frame(record.path("rgb"), tool=record.tool, frame=record.frame, load_labels=load_labels,
                       intrinsics=self.intrinsics)
        if self.intrinsics is None:
            h, w = f.depth.shape
            f.intrinsics = self.intrinsics_for(w, h)
        return f

    def load_labelled(self, record: FrameRecord) -> Frame:
        """:meth:`load`, refusing a frame without ground truth (FrameError)."""
        frame = self.load(record)
        if frame.labels is None:
            raise FrameError(record.path("label"), "no ground-truth labels")
        return frame

    def __getitem__(self, i) -> Frame:
        if isinstance(i, slice):
            return self.with_records(self.records[i])
        return self.load(self.records[i])

    def __iter__(self) -> Iterator[Frame]:
        """Frames in order; a bad frame raises :class:`FrameError`."""
        for r in self.records:
            yield self.load(r)

    def iter_frames(self, errors: str = "raise", bad: list | None = None) -> Iterator[Frame]:
        """Frames in order, one in memory at a time.

        Parameters
        ----------
        errors : {"raise", "skip"}
            On a bad frame: raise, or skip it (and append ``(record, message)``
            to ``bad`` when given).
        """
        if errors not in ("raise", "skip"):
            raise ConfigError(f"errors must be 'raise' or 'skip', got {errors!r}")
        for r in self.records:
            try:
                yield self.load(r)
            except FrameError as e:
                if errors == "raise":
                    raise
                if bad is not None:
                    bad.append((r, str(e)))
                warnings.warn(f"skipping bad frame: {e}", stacklevel=2)

    def scan(self, progress: bool = False):
        """Read every frame once: ``(good_records, [(record, reason), ...])``."""

        good, bad = [], []
        for r in tqdm(self.records, desc="scan", unit="frame", disable=not progress):
            try:
                self.load(r)
                good.append(r)
            except FrameError as e:
                bad.append((r, str(e)))
        return good, bad


def data_manifest(frames) -> dict:
    """What a model was trained on, for the model file.

    ``frames.describe()`` when the frames have it (:class:`~shmp.io.UMDDataset`,
    :class:`~shmp.io.MultiDataset`: the datasets, their weights and
    augmentation); otherwise the frame count and what the frames tell.
    """
    describe = getattr(frames, "describe", None)
    if callable(describe):
        return dict(describe())
    m = {"n_frames": len(frames)}
    root = getattr(frames, "root", None)
    if root is not None:
        m["dataset"] = Path(root).name
    recs = getattr(frames, "records", None)
    if recs is not None:
        m["tools"] = sorted({r.tool for r in recs})
    man = getattr(frames, "manifest", None)
    if isinstance(man, dict) and man:
        m["manifest"] = man
    return m
