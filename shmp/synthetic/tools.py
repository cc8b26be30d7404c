"""Parametric part models of the 17 UMD tool categories (105 tool names).

Each tool is a handful of parts (handles, blades, heads, shells) whose sizes,
proportions, curvatures and colours are drawn per instance from ranges that
fit real tools. Every part has a *role*, which fixes the rank labels a person
would give it (:data:`ROLE_RANKS`), and a *material*, which fixes colour,
texture, gloss and how the depth sensor fails on it (:data:`MATERIALS`).

:func:`build_tool` is the entry point; the catalogue (names, roles,
materials) is :mod:`~shmp.synthetic.catalog`, the shapes of each
category :mod:`~shmp.synthetic.builders`.
"""

from __future__ import annotations

from functools import lru_cache

from shmp.core.errors import ConfigError
from shmp.io.frame import category_of
from shmp.synthetic import catalog
from shmp.synthetic.builders import BUILDERS, ToolBuilder
from shmp.synthetic.catalog import (  # noqa: F401 - re-exported, see __all__
    MATERIALS,
    ROLE_RANKS,
    TEXTURES,
    Part,
    ToolModel,
    categories,
    category_affordances,
    role_label_ranks,
    tool_names,
)
from shmp.synthetic.ranges import PartRanges
from shmp.synthetic.seeding import rng_for

#: The catalogue's names, re-exported (this module was their home), and the entry point.
__all__ = [*catalog.__all__, "build_tool"]


@lru_cache(maxsize=256)
def build_tool(name: str, seed: int = 0, part_ranges: PartRanges | None = None) -> ToolModel:
    """Build the parametric model of one tool instance.

    Parameters
    ----------
    name : str
        One of :func:`tool_names` (``"mug_03"``); any ``<category>_<id>`` of a
        known category also works.
    seed : int
        Dataset seed; the instance's shape depends only on ``(seed, name)``
        and ``part_ranges``.
    part_ranges : PartRanges, optional
        Ranges of part dimensions that replace the catalogue's
        (:mod:`~shmp.synthetic.ranges`); None: the catalogue's.

    Returns
    -------
    ToolModel
        Cached: the same object for the same ``(name, seed, part_ranges)``; do not modify.

    Raises
    ------
    ConfigError
        For an unknown category.
    """
    cat = category_of(name)
    if cat not in BUILDERS:
        raise ConfigError(f"unknown tool {name!r}: category {cat!r} is not one of {', '.join(BUILDERS)}")
    b = ToolBuilder(rng_for(seed, "tool", name), cat, part_ranges or None)
    BUILDERS[cat](b)
    model = b.finish(name, cat)
    allowed = set(category_affordances().get(cat, ())) | {0}
    bad = {p.label for p in model.parts} - allowed
    if bad:  # a programming error in the builders, caught at build time
        raise ConfigError(f"{name}: part labels {sorted(bad)} are not affordances of {cat} in tool_type.txt")
    return model

