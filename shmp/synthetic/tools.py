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
from shmp.synthetic.builders import BUILDERS, OBJECT_BUILDERS, ToolBuilder
from shmp.synthetic.catalog import (  # noqa: F401 - re-exported, see __all__
    MATERIALS,
    OBJECT_KINDS,
    ROLE_RANKS,
    TEXTURES,
    Material,
    Part,
    ToolModel,
    categories,
    category_affordances,
    is_object,
    object_names,
    role_label_ranks,
    tool_names,
)
from shmp.synthetic.ranges import PartRanges
from shmp.synthetic.seeding import rng_for

#: The catalogue's names, re-exported (this module was their home), and the entry point.
__all__ = [*catalog.__all__, "build_tool"]


@lru_cache(maxsize=256)
def build_tool(name: str, seed: int = 0, part_ranges: PartRanges | None = None) -> ToolModel:
    """Build the parametric model of one tool instance, or of a non-tool object.

    Parameters
    ----------
    name : str
        One of :func:`tool_names` (``"mug_03"``) or of :func:`object_names`
        (``"apple_01"``, thesis section 4.4.1: every part of it affords
        nothing); any ``<category>_<id>`` of a known category or object kind
        also works.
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
    builder = BUILDERS.get(cat) or OBJECT_BUILDERS.get(cat)
    if builder is None:
        raise ConfigError(f"unknown tool {name!r}: category {cat!r} is not one of {', '.join(BUILDERS)} "
                          f"nor an object kind ({', '.join(OBJECT_BUILDERS)})")
    b = ToolBuilder(rng_for(seed, "tool", name), cat, part_ranges or None)
    builder(b)
    model = b.finish(name, cat)
    allowed = ({0} if cat in OBJECT_BUILDERS else set(category_affordances().get(cat, ()))) | {0}
    bad = {p.label for p in model.parts} - allowed
    if bad:  # a programming error in the builders, caught at build time
        raise ConfigError(f"{name}: part labels {sorted(bad)} are not affordances of {cat} in tool_type.txt")
    return model

