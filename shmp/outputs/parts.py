"""The parts JSON of ``shmp predict``: the parts a robot can act on (:mod:`shmp.geometry.parts`), one file a frame."""

from __future__ import annotations

import json
from pathlib import Path

from shmp.io.umd import atomic_write_bytes

__all__ = ["write_parts_json"]


def write_parts_json(path, parts, extra: dict | None = None) -> Path:
    """Write parts (objects with ``to_dict()``) and ``extra`` fields as JSON."""
    path = Path(path)
    doc = dict(extra or {})
    doc["parts"] = [p.to_dict() for p in parts]
    atomic_write_bytes(path, (json.dumps(doc, indent=1, allow_nan=False) + "\n").encode("utf-8"))
    return path
