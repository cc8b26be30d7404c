"""RGB-D frames in plain folders: what ``shmp predict`` accepts as input.

Each path given is a file or a folder, searched recursively, holding

* UMD dataset folders: ``<stem>_rgb.jpg`` with ``<stem>_depth.png`` (uint16
  millimetres, 0 = missing) beside it;
* plain folders of RGB-D pairs, in any of three namings:
  ``<stem>_rgb.jpg|png`` + ``<stem>_depth.png``;
  ``<stem>.jpg|png`` + ``<stem>_depth.png``;
  ``rgb/<stem>.jpg|png`` + ``depth/<stem>.png`` (sibling folders);
* single RGB files, whose depth partner is found by the same rules.

Files named ``*_depth.png``, files inside a ``depth/`` folder, and outputs of
``shmp predict`` (``*_label.png``, ``*_overlay.png``) and material maps of a
synthetic extended dataset (``*_material.png``) are never taken as colour
images. An RGB file without its depth partner is a bad input.

Each frame's output name (:func:`output_name`) depends on its RGB file
alone: the stem (non-ASCII and unsafe characters replaced, never a leading
``-``) and a short hash
of the file's absolute path, so two inputs never share outputs (``f_rgb.jpg``
beside ``f.png``, or ``A/cam/f`` and ``B/cam/f``) and a frame keeps its name
whatever else is in the batch.
"""

from __future__ import annotations

import hashlib
import os
import re
from dataclasses import dataclass
from pathlib import Path

from shmp.io.frame import Intrinsics

__all__ = ["PredictItem", "discover_inputs", "folder_intrinsics", "intrinsics_file", "output_name"]

_IMAGE_EXT = (".jpg", ".jpeg", ".png")
_NOT_RGB_SUFFIXES = ("_depth.png", "_label.png", "_overlay.png", "_material.png")
_UNSAFE = re.compile(r"[^A-Za-z0-9._+-]+")


def output_name(rgb_path, stem: str | None = None) -> str:
    """The output name of the frame whose colour image is ``rgb_path``.

    ``<stem>-<10 hex digits>``: the stem with every run of characters other
    than ASCII letters, digits and ``._+-`` replaced by ``_`` and leading or
    trailing ``.`` and ``_`` removed, ``_`` put before a stem that starts
    with ``-`` (so no output name reads as a command-line option), at most
    80 characters kept, then the first 10 hex digits of the SHA-256 of the
    file's absolute path (symbolic links resolved). It depends on this input
    alone, so it is the same in every batch and unique among inputs.

    Parameters
    ----------
    rgb_path : path-like
    stem : str, optional
        The frame's stem (default: the file name without ``_rgb`` and the
        extension, as :func:`discover_inputs` finds it).
    """
    p = Path(rgb_path)
    try:
        key = p.resolve()
    except (OSError, RuntimeError):
        key = Path(os.path.abspath(p))
    if stem is None:
        stem = _partner(p)[0] if p.suffix.lower() in _IMAGE_EXT else (p.stem or p.name)
    safe = _UNSAFE.sub("_", stem).strip("._") or "frame"
    if safe.startswith("-"):  # `rm -x-3fa2...` would read it as options
        safe = "_" + safe
    digest = hashlib.sha256(os.fsencode(str(key))).hexdigest()[:10]
    return f"{safe[:80]}-{digest}"


@dataclass(frozen=True)
class PredictItem:
    """One frame to label, or why it cannot run.

    Attributes
    ----------
    stem : str
        The input's own stem (``f`` of ``f_rgb.jpg``).
    rgb : Path
    depth : Path or None
    error : str or None
        Why the frame cannot run (missing input, no depth partner).
    name : str
        The output name (:func:`output_name`): ``<name>_label.png``, ...
    """

    stem: str
    rgb: Path
    depth: Path | None
    error: str | None = None
    name: str = ""

    def __post_init__(self):
        if not self.name:
            object.__setattr__(self, "name", output_name(self.rgb, self.stem))


def _is_rgb_candidate(p: Path) -> bool:
    name = p.name.lower()
    if p.suffix.lower() not in _IMAGE_EXT or name.startswith("."):
        return False
    if any(name.endswith(s) for s in _NOT_RGB_SUFFIXES):
        return False
    return p.parent.name.lower() != "depth"


def _partner(p: Path) -> tuple[str, Path]:
    """(stem, depth path) of an RGB file under the accepted namings."""
    name = p.name
    low = name.lower()
    for ext in _IMAGE_EXT:
        if low.endswith("_rgb" + ext):
            stem = name[: -len("_rgb" + ext)]
            return stem, p.with_name(f"{stem}_depth.png")
    stem = p.stem
    if p.parent.name.lower() == "rgb":
        d = p.parent.parent / "depth" / f"{stem}.png"
        if d.exists() or not p.with_name(f"{stem}_depth.png").exists():
            return stem, d
    return stem, p.with_name(f"{stem}_depth.png")


def discover_inputs(paths, exclude=None) -> list[PredictItem]:
    """Frames named by ``paths`` (files or folders, see the module docstring).

    Parameters
    ----------
    paths : sequence of path-like
    exclude : path-like, optional
        A folder never searched (the output folder).

    Returns
    -------
    list of PredictItem
        In a deterministic order; an item whose depth partner is missing, or
        a path that does not exist, carries an ``error``. Each has its own
        output name (:func:`output_name`), whatever else is in the batch.
    """
    exclude = Path(exclude).resolve() if exclude is not None else None
    found: list[tuple[Path, str | None]] = []
    for raw in paths:
        p = Path(raw)
        if not p.exists():
            found.append((p, "input not found"))
            continue
        if p.is_file():
            if not _is_rgb_candidate(p) and p.suffix.lower() not in _IMAGE_EXT:
                found.append((p, f"not an image file ({p.suffix or 'no extension'})"))
            else:
                found.append((p, None))
            continue
        for dirpath, dirnames, filenames in os.walk(p):
            d = Path(dirpath)
            if exclude is not None and (d.resolve() == exclude or exclude in d.resolve().parents):
                dirnames[:] = []
                continue
            dirnames[:] = sorted(x for x in dirnames if not x.startswith("."))
            for fn in sorted(filenames):
                fp = d / fn
                if _is_rgb_candidate(fp):
                    found.append((fp, None))
    items = []
    seen_rgb = set()
    for p, err in found:
        key = str(p.resolve()) if p.exists() else str(p)
        if key in seen_rgb:
            continue
        seen_rgb.add(key)
        if err is not None:
            items.append(PredictItem(p.stem or p.name, p, None, err))
            continue
        stem, depth = _partner(p)
        if not depth.exists():
            items.append(PredictItem(stem, p, None, f"depth partner missing: {depth}"))
        else:
            items.append(PredictItem(stem, p, depth))
    return items


def intrinsics_file(item: PredictItem) -> Path | None:
    """The ``intrinsics.json`` of a dataset in an ancestor of the RGB file (up to 4 levels), or None."""
    d = item.rgb.parent
    for _ in range(4):
        f = d / "intrinsics.json"
        if f.is_file():
            return f
        if d.parent == d:
            break
        d = d.parent
    return None


def folder_intrinsics(item: PredictItem) -> Intrinsics | None:
    """The intrinsics of :func:`intrinsics_file` (:meth:`Intrinsics.from_json`), or None."""
    f = intrinsics_file(item)
    return None if f is None else Intrinsics.from_json(f)
