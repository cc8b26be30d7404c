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
``shmp predict`` (``*_label.png``, ``*_overlay.png``) are never taken as
colour images. An RGB file without its depth partner is a bad input.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from shmp.data.frame import Intrinsics

__all__ = ["PredictItem", "discover_inputs", "folder_intrinsics"]

_IMAGE_EXT = (".jpg", ".jpeg", ".png")
_NOT_RGB_SUFFIXES = ("_depth.png", "_label.png", "_overlay.png")


@dataclass(frozen=True)
class PredictItem:
    """One frame to label: its output stem and files, or why it cannot run."""

    stem: str
    rgb: Path
    depth: Path | None
    error: str | None = None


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
        a path that does not exist, carries an ``error``. Stems that repeat
        across folders are made unique with their parent folders' names.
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
    # unique output stems
    counts: dict[str, int] = {}
    for it in items:
        counts[it.stem] = counts.get(it.stem, 0) + 1
    out = []
    for it in items:
        if counts[it.stem] > 1:
            parent = it.rgb.parent
            if parent.name.lower() == "rgb":
                parent = parent.parent
            stem = f"{parent.name}__{it.stem}"
            it = PredictItem(stem, it.rgb, it.depth, it.error)
        out.append(it)
    return out


def folder_intrinsics(item: PredictItem) -> Intrinsics | None:
    """A dataset's ``intrinsics.json`` in an ancestor of the RGB file (up to 4 levels), or None."""
    d = item.rgb.parent
    for _ in range(4):
        f = d / "intrinsics.json"
        if f.is_file():
            return Intrinsics.from_json(f)
        if d.parent == d:
            break
        d = d.parent
    return None
