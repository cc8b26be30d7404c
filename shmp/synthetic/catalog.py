"""The catalogue of the synthetic tools: names, categories, part roles and materials.

Each tool is a handful of parts (handles, blades, heads, shells). Every part
has a *role*, which fixes the rank labels a person would give it
(:data:`ROLE_RANKS`), and a *material*, which fixes colour, texture, gloss
and how the depth sensor fails on it (:data:`MATERIALS`). The tool names and
their categories are those of the UMD dataset's metadata
(:mod:`shmp.io.splits`); the shapes are drawn by
:mod:`shmp.synthetic.builders`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from shmp.core.labels import N_AFFORDANCES, NOT_APPLICABLE_RANK, label_id
from shmp.io import splits
from shmp.synthetic.mesh import Mesh

__all__ = [
    "ROLE_RANKS",
    "MATERIALS",
    "TEXTURES",
    "Part",
    "ToolModel",
    "tool_names",
    "categories",
    "category_affordances",
    "role_label_ranks",
]

#: (1 = most likely, ties allowed); every other affordance gets rank 9.
#: Taken from the real samples (``real_sample/``), e.g. a knife blade is cut
#: 1, support 2, scoop 3; a ladle bowl contain 1, scoop 2, support 3.
ROLE_RANKS: dict[str, dict[str, int]] = {
    "none": {},  # connecting pieces: unlabelled (label 0, ranks 0)
    "handle": {"grasp": 1},
    "handle_pound": {"grasp": 1, "pound": 2},
    "handle_mug": {"grasp": 1, "wrap-grasp": 2},
    "head_pound": {"pound": 1, "grasp": 2},
    "blade_knife": {"cut": 1, "support": 2, "scoop": 3},
    "blade_cut": {"cut": 1},
    "contain": {"contain": 1, "scoop": 2},
    "contain_ladle": {"contain": 1, "scoop": 2, "support": 3},
    "wrap_cup": {"wrap-grasp": 1, "pound": 2},
    "wrap_mug": {"wrap-grasp": 1, "grasp": 2},
    "scoop_head": {"scoop": 1, "contain": 2, "support": 3},
    "support_shovel": {"support": 1, "scoop": 2, "contain": 3},
    "support_turner": {"support": 1, "scoop": 2},
}

#: Texture ids used by the shader.
TEXTURES = {"plain": 0, "wood": 1, "paper": 2, "brushed": 3, "felt": 4, "board": 5, "table": 6,
            "dots": 7, "grip": 8, "wall": 9}

#: Material -> (specular strength, shininess, base depth-dropout rate, default texture).
#: Dark and specular metal loses depth most (see ``sensor.py``).
MATERIALS = {
    "wood": (0.05, 8.0, 0.0, "wood"),
    "plastic": (0.25, 30.0, 0.0, "plain"),
    "rubber": (0.05, 6.0, 0.01, "grip"),
    "ceramic": (0.45, 60.0, 0.0, "plain"),
    "metal": (0.55, 40.0, 0.02, "brushed"),
    "paper": (0.03, 5.0, 0.0, "paper"),
    "felt": (0.02, 4.0, 0.0, "felt"),
    "matte": (0.02, 6.0, 0.0, "plain"),
}


def role_label_ranks(role: str) -> tuple[int, np.ndarray]:
    """Label id and the 7 ranks of a part role.

    The label is the affordance of rank 1 (the argmin of the ranks); roles
    that afford nothing give label 0 and ranks 0, like background.
    """
    spec = ROLE_RANKS[role]
    if not spec:
        return 0, np.zeros(N_AFFORDANCES, np.uint8)
    ranks = np.full(N_AFFORDANCES, NOT_APPLICABLE_RANK, np.uint8)
    for name, r in spec.items():
        ranks[label_id(name) - 1] = r
    return int(np.argmin(ranks)) + 1, ranks


def tool_names() -> tuple[str, ...]:
    """The 105 tool names of the UMD dataset (the shipped ``tool_categories.txt``)."""
    return splits.tool_names()


@lru_cache(maxsize=None)
def categories() -> tuple[str, ...]:
    """The 17 categories in alphabetical order (the row order of ``tool_type.txt``)."""
    return tuple(sorted(splits.categories()))


@lru_cache(maxsize=None)
def category_affordances() -> dict[str, tuple[int, ...]]:
    """Category -> its affordance ids, from the shipped ``tool_type.txt`` (0 padding dropped)."""
    return splits.category_affordances()


@dataclass
class Part:
    """One part of a tool: what it affords and what it is made of.

    Attributes
    ----------
    role : str
        A key of :data:`ROLE_RANKS`.
    material : str
        A key of :data:`MATERIALS`.
    albedo : (r, g, b)
        Base colour in [0, 1].
    texture : str or None
        A key of :data:`TEXTURES`; None: the material's default.
    pattern : tuple of 9 floats or None
        A procedural overlay drawn on top of the texture (domain
        randomisation): ``(kind, freq, contrast, dx, dy, dz, r2, g2, b2)``,
        see :func:`shmp.synthetic.randomize.pattern_row`; None: none.
    """

    role: str
    material: str
    albedo: tuple[float, float, float]
    texture: str | None = None
    pattern: tuple | None = None

    @property
    def label(self) -> int:
        return role_label_ranks(self.role)[0]


@dataclass
class ToolModel:
    """A tool instance: one mesh (face part indices into ``parts``)."""

    name: str
    category: str
    mesh: Mesh
    parts: list[Part]

    @property
    def extent(self) -> float:
        """Plan half-extent radius (m): the tool fits in a disc of this radius."""
        return float(np.sqrt((self.mesh.V[:, :2] ** 2).sum(1).max()))
