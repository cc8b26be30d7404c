"""The parts JSON of ``shmp predict``: the parts a robot can act on (:mod:`shmp.geometry.parts`), one file a frame."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from shmp.core.labels import MATERIAL_NAMES, N_MATERIAL_CLASSES
from shmp.io.umd import atomic_write_bytes

__all__ = ["write_parts_json", "part_material"]


def part_material(mask, materials) -> dict:
    """The material of a part: the majority material id over its pixels, its name and its share of them.

    ``{"id": 4, "name": "metal", "share": 0.93}``; ties go to the lower id.
    """
    ids = np.asarray(materials)[np.asarray(mask, bool)]
    if ids.size == 0:
        return {"id": 0, "name": MATERIAL_NAMES[0], "share": 0.0}
    counts = np.bincount(ids.astype(np.int64), minlength=N_MATERIAL_CLASSES)
    k = int(np.argmax(counts))
    return {"id": k, "name": MATERIAL_NAMES[k], "share": round(float(counts[k] / ids.size), 4)}


def write_parts_json(path, parts, extra: dict | None = None, materials=None) -> Path:
    """Write parts (objects with ``to_dict()``) and ``extra`` fields as JSON.

    With ``materials`` (uint8 HxW material ids, a model with a material
    stream), each part also gets ``material``: :func:`part_material` over its mask.
    """
    path = Path(path)
    doc = dict(extra or {})
    doc["parts"] = [p.to_dict() for p in parts]
    if materials is not None:
        for d, p in zip(doc["parts"], parts):
            d["material"] = part_material(p.mask, materials)
    atomic_write_bytes(path, (json.dumps(doc, indent=1, allow_nan=False) + "\n").encode("utf-8"))
    return path
