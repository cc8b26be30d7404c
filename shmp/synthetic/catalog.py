"""The catalogue of the synthetic tools: names, categories, part roles and materials.

Each tool is a handful of parts (handles, blades, heads, shells). Every part
has a *role*, which fixes the rank labels a person would give it
(:data:`ROLE_RANKS`), and a *material*, which fixes colour, texture, gloss,
its material label (one of the nine of thesis section 4.4.1,
:data:`shmp.core.labels.MATERIAL_NAMES`) and through that label how the
depth sensor fails on it (:data:`shmp.synthetic.sensor.MATERIAL_DEPTH`);
see :data:`MATERIALS`. The tool names and
their categories are those of the UMD dataset's metadata
(:mod:`shmp.io.splits`); the shapes are drawn by
:mod:`shmp.synthetic.builders`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from shmp.core.labels import N_AFFORDANCES, NOT_APPLICABLE_RANK, label_id, material_id
from shmp.io import splits
from shmp.io.frame import category_of
from shmp.synthetic.mesh import Mesh

__all__ = [
    "ROLE_RANKS",
    "MATERIALS",
    "Material",
    "TEXTURES",
    "Part",
    "ToolModel",
    "tool_names",
    "OBJECT_KINDS",
    "OBJECTS_PER_KIND",
    "object_names",
    "is_object",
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

@dataclass(frozen=True)
class Material:
    """How a rendered material looks and what it is labelled.

    Attributes
    ----------
    specular : float
        Blinn-Phong specular strength (metal and ceramic shine).
    shininess : float
        Blinn-Phong exponent.
    texture : str
        Default texture, a key of :data:`TEXTURES`.
    label : str
        Its material label, a name of :data:`shmp.core.labels.MATERIAL_NAMES`;
        it also selects the depth sensor's dropout rate and noise gain
        (:data:`shmp.synthetic.sensor.MATERIAL_DEPTH`).
    """

    specular: float
    shininess: float
    texture: str
    label: str

    @property
    def id(self) -> int:
        """The material label's id (:func:`shmp.core.labels.material_id`)."""
        return material_id(self.label)


#: Rendered material -> :class:`Material`. The nine materials of thesis
#: section 4.4.1 plus two of the scene: ``felt`` (the board's cloth) and
#: ``matte`` (table, wall, floor paint), labelled ``fabric`` and ``none``; the
#: scene's parts are labelled ``none`` (0) whatever they are rendered as
#: (:func:`shmp.synthetic.render.render_scene`). Dark and specular metal
#: loses depth most (``sensor.py``).
MATERIALS: dict[str, Material] = {
    "wood": Material(0.05, 8.0, "wood", "wood"),
    "plastic": Material(0.25, 30.0, "plain", "plastic"),
    "rubber": Material(0.05, 6.0, "grip", "rubber"),
    "ceramic": Material(0.45, 60.0, "plain", "ceramic"),
    "metal": Material(0.55, 40.0, "brushed", "metal"),
    "paper": Material(0.03, 5.0, "paper", "paper"),
    "felt": Material(0.02, 4.0, "felt", "fabric"),
    "matte": Material(0.02, 6.0, "plain", "none"),
    "fabric": Material(0.02, 4.0, "felt", "fabric"),
    "food": Material(0.30, 20.0, "plain", "food"),
    "sponge": Material(0.01, 3.0, "felt", "sponge"),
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


#: The kinds of non-tool object of the extended dataset (thesis section 4.4.1:
#: "fruits, food boxes, office supplies, and cleaning supplies", and cloth),
#: built by :data:`shmp.synthetic.builders.OBJECT_BUILDERS`; none is a UMD
#: category, so no split file names them.
OBJECT_KINDS: tuple[str, ...] = ("apple", "banana", "box", "cloth", "marker", "notebook", "orange", "sponge",
                                 "spray_bottle", "tape")
#: Instances of each kind: ``apple_01`` .. ``apple_03``.
OBJECTS_PER_KIND = 3


def object_names(per_kind: int = OBJECTS_PER_KIND) -> tuple[str, ...]:
    """Names of the non-tool objects, ``<kind>_<nn>``, ``per_kind`` of each of :data:`OBJECT_KINDS`."""
    return tuple(f"{k}_{i + 1:02d}" for k in OBJECT_KINDS for i in range(int(per_kind)))


def is_object(name: str) -> bool:
    """Whether ``name`` is a non-tool object (its category is one of :data:`OBJECT_KINDS`)."""
    return category_of(name) in OBJECT_KINDS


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
        """The part's affordance label id (rank 1 of its role; 0 for ``none``)."""
        return role_label_ranks(self.role)[0]

    @property
    def material_id(self) -> int:
        """The part's material label id (:data:`shmp.core.labels.MATERIAL_NAMES`)."""
        return MATERIALS[self.material].id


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
