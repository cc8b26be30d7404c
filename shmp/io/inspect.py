"""What a dataset in the UMD layout holds: the statistics behind ``shmp inspect``.

Tools and frames per category, labelled pixels per affordance, depth range
and hole fraction, and every bad frame with its reason. The command itself
is :mod:`shmp.cli.inspect`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
from tqdm.auto import tqdm

from shmp.core.errors import DataError
from shmp.core.labels import LABEL_NAMES, N_CLASSES
from shmp.io.dataset import UMDDataset

__all__ = ["DatasetSummary", "summarize", "format_summary"]


@dataclass
class DatasetSummary:
    """What :func:`summarize` found; ``to_dict`` gives plain JSON types."""

    root: str
    manifest: dict
    n_frames: int = 0
    n_labelled: int = 0
    n_read: int = 0
    sizes: dict = field(default_factory=dict)
    per_category: dict = field(default_factory=dict)  # cat -> {"tools": set, "frames": n, "labelled": n}
    label_pixels: np.ndarray = field(default_factory=lambda: np.zeros(N_CLASSES, np.int64))
    depth_min: float = np.inf
    depth_max: float = -np.inf
    depth_p1: list = field(default_factory=list)
    depth_p99: list = field(default_factory=list)
    hole_fractions: list = field(default_factory=list)
    bad: list = field(default_factory=list)
    intrinsics: dict | None = None
    notes: list = field(default_factory=list)  # warnings raised while reading, once each

    def to_dict(self) -> dict:
        holes = np.asarray(self.hole_fractions, float)
        return {
            "root": self.root,
            "manifest": self.manifest,
            "frames": self.n_frames,
            "frames_labelled": self.n_labelled,
            "frames_read": self.n_read,
            "image_sizes": {f"{w}x{h}": n for (w, h), n in sorted(self.sizes.items())},
            "intrinsics": self.intrinsics,
            "categories": {
                c: {"tools": sorted(v["tools"]), "frames": v["frames"], "labelled": v["labelled"]}
                for c, v in sorted(self.per_category.items())
            },
            "labelled_pixels": {LABEL_NAMES[i]: int(n) for i, n in enumerate(self.label_pixels)},
            "depth_m": {
                "min": _f(self.depth_min), "max": _f(self.depth_max),
                "p1_median": _f(np.median(self.depth_p1)) if self.depth_p1 else None,
                "p99_median": _f(np.median(self.depth_p99)) if self.depth_p99 else None,
            },
            "hole_fraction": {
                "mean": _f(holes.mean()) if holes.size else None,
                "min": _f(holes.min()) if holes.size else None,
                "max": _f(holes.max()) if holes.size else None,
            },
            "bad_frames": [{"frame": s, "reason": r} for s, r in self.bad],
        }


def _f(x):
    return None if x is None or not np.isfinite(x) else round(float(x), 4)


def summarize(root, frames: str = "all", max_frames: int | None = None, progress: bool = False,
              include_clutter: bool = True) -> DatasetSummary:
    """Read a dataset's frames once and gather its statistics.

    Parameters
    ----------
    root : path-like
    frames : {"all", "labelled"}
        Which frames to list (see :class:`~shmp.io.dataset.UMDDataset`).
    max_frames : int, optional
        Read at most this many frames, evenly spread (listing counts all).
    include_clutter : bool
        List ``clutter/`` scenes too.

    Raises
    ------
    DataError
        As :class:`~shmp.io.dataset.UMDDataset`; or, naming the folders
        listed, when they hold no frame
        (``<tool>/<tool>_<frame:08d>_rgb.jpg``), or none with reference
        labels for ``frames="labelled"``.
    """

    ds = UMDDataset(root, frames=frames, include_clutter=include_clutter)
    labelled = UMDDataset(root, frames="labelled", include_clutter=include_clutter)
    labelled_stems = {r.stem for r in labelled.records}
    if not ds.records:
        subs = ("tools", "clutter") if include_clutter else ("tools",)
        listed = [ds.root / sub for sub in subs if (ds.root / sub).is_dir()] or [ds.root / "tools"]
        where = " and ".join(map(str, listed))
        if frames == "labelled" and UMDDataset(root, frames="all", include_clutter=include_clutter).records:
            raise DataError(where, "no frame has reference labels (--frames labelled); try --frames all")
        raise DataError(where, "holds no frames (<tool>/<tool>_<frame:08d>_rgb.jpg): an empty dataset")
    s = DatasetSummary(str(ds.given_root), ds.manifest, n_frames=len(ds), n_labelled=len(labelled_stems))
    for r in ds.records:
        d = s.per_category.setdefault(r.category, {"tools": set(), "frames": 0, "labelled": 0})
        d["tools"].add(r.tool)
        d["frames"] += 1
        d["labelled"] += r.stem in labelled_stems
    idx = np.arange(len(ds))
    if max_frames is not None and len(ds) > max_frames:
        idx = np.unique(np.linspace(0, len(ds) - 1, max_frames).round().astype(int))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for i in tqdm(idx, desc="inspect", unit="frame", disable=not progress):
            rec = ds.records[i]
            try:
                f = ds.load(rec)
            except Exception as e:  # report every bad frame, go on with the rest
                s.bad.append((rec.stem, str(e)))
                continue
            s.n_read += 1
            h, w = f.depth.shape
            s.sizes[(w, h)] = s.sizes.get((w, h), 0) + 1
            if s.intrinsics is None:
                s.intrinsics = f.intrinsics.to_dict()
            valid = np.isfinite(f.depth)
            s.hole_fractions.append(1.0 - valid.mean())
            if valid.any():
                dv = f.depth[valid]
                s.depth_min = min(s.depth_min, float(dv.min()))
                s.depth_max = max(s.depth_max, float(dv.max()))
                p1, p99 = np.percentile(dv, [1, 99])
                s.depth_p1.append(p1)
                s.depth_p99.append(p99)
            if f.labels is not None and rec.stem in labelled_stems:
                s.label_pixels += np.bincount(f.labels.ravel(), minlength=N_CLASSES)[:N_CLASSES]
    s.notes = sorted({str(w.message) for w in caught})
    return s


def format_summary(s: DatasetSummary) -> str:
    """A plain-text report of a :class:`DatasetSummary`."""
    d = s.to_dict()
    lines = [f"dataset: {d['root']}"]
    if s.manifest:
        keys = ", ".join(f"{k}={s.manifest[k]}" for k in ("generator", "version", "preset", "seed") if k in s.manifest)
        lines.append(f"manifest: {keys or 'present'}")
    lines.append(f"frames: {d['frames']} listed, {d['frames_labelled']} with reference labels, "
                 f"{d['frames_read']} read, {len(s.bad)} bad")
    lines.append("image sizes: " + (", ".join(f"{k} ({v})" for k, v in d["image_sizes"].items()) or "-"))
    if s.intrinsics:
        i = s.intrinsics
        lines.append(f"intrinsics: fx={i['fx']:.1f} fy={i['fy']:.1f} cx={i['cx']:.1f} cy={i['cy']:.1f} (0-based)")
    for note in s.notes:
        lines.append(f"note: {note}")
    lines.append("")
    lines.append(f"{'category':<12} {'tools':>5} {'frames':>7} {'labelled':>8}  tools")
    for c, v in d["categories"].items():
        names = ", ".join(v["tools"][:6]) + (" ..." if len(v["tools"]) > 6 else "")
        lines.append(f"{c:<12} {len(v['tools']):>5} {v['frames']:>7} {v['labelled']:>8}  {names}")
    lines.append("")
    total = sum(d["labelled_pixels"].values()) or 1
    lines.append("labelled pixels (frames with reference labels):")
    for name, n in d["labelled_pixels"].items():
        lines.append(f"  {name:<11} {n:>12,d}  {100.0 * n / total:5.1f}%")
    dm, hf = d["depth_m"], d["hole_fraction"]
    lines.append("")
    if dm["min"] is not None:
        lines.append(f"depth: {dm['min']:.3f} .. {dm['max']:.3f} m (median of per-frame 1st/99th percentiles: "
                     f"{dm['p1_median']:.3f} / {dm['p99_median']:.3f} m)")
    if hf["mean"] is not None:
        lines.append(f"missing depth: {100 * hf['mean']:.1f}% of pixels on average "
                     f"(per frame {100 * hf['min']:.1f}% .. {100 * hf['max']:.1f}%)")
    if s.bad:
        lines.append("")
        lines.append(f"bad frames ({len(s.bad)}):")
        for stem, reason in s.bad:
            lines.append(f"  {stem}: {reason}")
    return "\n".join(lines)
