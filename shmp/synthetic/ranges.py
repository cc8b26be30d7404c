"""Part ranges: the sizes of the synthetic tools' affordance parts, given to the generator as data.

The builders (:mod:`~shmp.synthetic.builders`) draw each tool instance's
part sizes from the catalogue's ranges, taken from published tool
dimensions (``docs/synthetic_calibration.md``). A :class:`PartRanges`
replaces some of them: per category, a range ``(lo, hi)`` in metres for a
named part dimension (:data:`DIMENSIONS`), drawn uniformly by the builder
instead of its own. :func:`shmp.synthetic.qa.parts.part_ranges_from_frames`
computes one from labelled real frames by a fixed rule; the generator reads
it (``generate(..., part_ranges=...)``) and writes it to the manifest
(:meth:`PartRanges.to_dict`, JSON).

Each dimension is named after the affordance part and the figure of
:func:`shmp.synthetic.qa.parts.part_geometry` that measures it
(``"cut.length"``: the length of the cut part); :data:`DIMENSIONS` says,
per category, which builder parameter it sets and the factor from the
measured figure to that parameter (a round part's 5-95 % extent is 0.896 of
its diameter, :data:`DISC`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math

from shmp.core.errors import ConfigError
from shmp.core.files import read_json

__all__ = ["DIMENSIONS", "DISC", "PartRanges", "resolve_part_ranges"]

#: Measured 5-95 % extent over 0.9 of a uniform disc, per unit of its diameter (the figure of
#: :func:`~shmp.synthetic.qa.parts.part_geometry` for a round part): a round part of diameter ``D`` measures
#: ``0.896 D``.
DISC = 0.896

#: Category -> dimension -> (builder parameter, metres of the parameter per metre of the measured figure).
#: ``"X.length"`` / ``"X.width"``: the extents of affordance part X (m); ``"X.height"``: its height above the
#: board (m). Radii are half the measured diameter over :data:`DISC`.
DIMENSIONS: dict[str, dict[str, tuple[str, float]]] = {
    "bowl": {"contain.length": ("radius", 0.5 / DISC)},
    "cup": {"contain.length": ("top radius", 0.5 / DISC)},
    "hammer": {"pound.length": ("head length", 1.0), "grasp.width": ("handle radius", 0.5)},
    "knife": {"cut.length": ("blade length", 1.0), "cut.width": ("blade width", 1.0),
              "grasp.width": ("handle radius", 0.5)},
    "ladle": {"contain.length": ("bowl radius", 0.5 / DISC), "grasp.width": ("handle half-width", 0.5)},
    "mallet": {"pound.length": ("head length", 1.0), "pound.width": ("head radius", 0.5),
               "grasp.width": ("handle radius", 0.5)},
    "mug": {"contain.length": ("radius", 0.5 / DISC)},
    "pot": {"contain.length": ("top radius", 0.5 / DISC)},
    "saw": {"cut.length": ("blade length", 1.0)},
    "scissors": {"cut.length": ("blade length", 1.0), "grasp.length": ("loop length", 1.0)},
    "scoop": {"scoop.length": ("scoop length", 1.0), "scoop.width": ("scoop radius", 0.5)},
    "shears": {"cut.length": ("blade length", 1.0), "grasp.length": ("handle length", 1.0)},
    "shovel": {"support.length": ("blade length", 1.0), "support.width": ("blade width", 1.0),
               "grasp.width": ("handle radius", 0.5)},
    "spoon": {"scoop.length": ("bowl length", 1.0 / DISC), "scoop.width": ("bowl width", 1.0 / DISC),
              "grasp.width": ("handle half-width", 0.5)},
    "tenderizer": {"pound.length": ("head width", 1.0), "pound.width": ("head length", 1.0)},
    "trowel": {"scoop.length": ("blade length", 1.0), "scoop.width": ("blade width", 1.0),
               "scoop.height": ("blade height above the board", 1.0), "grasp.width": ("handle radius", 0.5)},
    "turner": {"support.length": ("blade length", 1.0), "support.width": ("blade width", 1.0),
               "support.height": ("blade height above the board", 1.0), "grasp.width": ("handle radius", 0.5)},
}


def _canonical(ranges) -> tuple:
    """``{category: {dimension: (lo, hi)}}`` as sorted tuples of floats, checked against :data:`DIMENSIONS`."""
    out = []
    for cat in sorted(ranges):
        if cat not in DIMENSIONS:
            raise ConfigError(f"part ranges: unknown category {cat!r}; choose from {', '.join(DIMENSIONS)}")
        dims = []
        for dim in sorted(ranges[cat]):
            if dim not in DIMENSIONS[cat]:
                raise ConfigError(f"part ranges: {cat} has no dimension {dim!r}; it has {', '.join(DIMENSIONS[cat])}")
            lo, hi = (float(x) for x in ranges[cat][dim])
            if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi < 1.0):
                raise ConfigError(f"part ranges: {cat} {dim} must be 0 <= lo <= hi < 1 m, got ({lo}, {hi})")
            dims.append((dim, (lo, hi)))
        if dims:
            out.append((cat, tuple(dims)))
    return tuple(out)


@dataclasses.dataclass(frozen=True)
class PartRanges:
    """Ranges of part dimensions that replace the catalogue's, per category (hashable, JSON-serialisable).

    Parameters
    ----------
    ranges : dict or tuple
        ``{category: {dimension: (lo, hi)}}`` in metres, the dimensions
        those of :data:`DIMENSIONS` (or the canonical tuple form).
    source : str
        What the ranges were computed from, e.g. ``"rule on 39 real frames"``
        (written to the manifest; not part of the ranges' identity).
    frames : tuple of str
        The stems of the frames they were computed from (recorded, and compared by tests).

    Raises
    ------
    ConfigError
        An unknown category or dimension, or a range that is not ``0 <= lo <= hi < 1``.
    """

    ranges: tuple = ()
    source: str = dataclasses.field(default="", compare=False)
    frames: tuple = dataclasses.field(default=(), compare=False)

    def __post_init__(self):
        r = self.ranges
        if isinstance(r, dict):
            r = _canonical(r)
        else:
            r = _canonical({c: dict(d) for c, d in r})
        object.__setattr__(self, "ranges", r)
        object.__setattr__(self, "frames", tuple(str(f) for f in self.frames))

    def get(self, category: str, dimension: str):
        """The ``(lo, hi)`` range of ``dimension`` for ``category``, or None (the builder's own)."""
        for cat, dims in self.ranges:
            if cat == category:
                for d, rng in dims:
                    if d == dimension:
                        return rng
        return None

    def as_dict(self) -> dict:
        """``{category: {dimension: [lo, hi]}}``."""
        return {cat: {d: list(rng) for d, rng in dims} for cat, dims in self.ranges}

    def to_dict(self) -> dict:
        """The JSON form written to the manifest: ``ranges``, ``source``, ``frames`` and ``digest``."""
        return {"ranges": self.as_dict(), "source": self.source, "frames": list(self.frames), "digest": self.digest}

    @classmethod
    def from_dict(cls, d: dict) -> PartRanges:
        """The inverse of :meth:`to_dict` (a bare ``{category: {dimension: [lo, hi]}}`` also works)."""
        if "ranges" in d:
            return cls(dict(d["ranges"]), str(d.get("source", "")), tuple(d.get("frames", ())))
        return cls(dict(d))

    @property
    def digest(self) -> str:
        """A short SHA-256 of the ranges (not of their source): names the data generated with them."""
        return hashlib.sha256(json.dumps(self.as_dict(), sort_keys=True).encode()).hexdigest()[:12]

    def __bool__(self) -> bool:
        return bool(self.ranges)


def resolve_part_ranges(value) -> PartRanges | None:
    """A :class:`PartRanges` from None (the catalogue's ranges), an instance, a dict or a JSON file path."""
    if value is None or isinstance(value, PartRanges):
        return value or None
    if isinstance(value, dict):
        return PartRanges.from_dict(value) or None
    return PartRanges.from_dict(read_json(value, what="part ranges")) or None
