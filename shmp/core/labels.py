"""The label tables: affordances of the UMD RGB-D Part Affordance Dataset and materials of chapter 4.

This module is the only place that names label ids; everything else imports
from here. Affordance ids are the dataset's (``label.mat``); material ids are
those of the Extended Part Affordance and Material Dataset (thesis section
4.4.1), written as ``<stem>_material.png`` (:func:`shmp.io.umd.read_material_png`).
"""

from __future__ import annotations

__all__ = [
    "LABEL_NAMES",
    "AFFORDANCES",
    "N_CLASSES",
    "N_AFFORDANCES",
    "BACKGROUND",
    "NOT_APPLICABLE_RANK",
    "label_id",
    "LABEL_COLORS",
    "MATERIAL_NAMES",
    "OBJECT_MATERIALS",
    "N_MATERIAL_CLASSES",
    "NO_MATERIAL",
    "MATERIAL_COLORS",
    "material_id",
]

import numpy as np

#: Names by label id: 0 is background, 1..7 the affordances (dataset README).
LABEL_NAMES: tuple[str, ...] = (
    "background",
    "grasp",
    "cut",
    "scoop",
    "contain",
    "pound",
    "support",
    "wrap-grasp",
)
#: The seven affordance names, ids 1..7 in order.
AFFORDANCES: tuple[str, ...] = LABEL_NAMES[1:]
N_CLASSES: int = len(LABEL_NAMES)
N_AFFORDANCES: int = len(AFFORDANCES)
BACKGROUND: int = 0
#: Rank given to an affordance that does not apply to a labelled pixel.
NOT_APPLICABLE_RANK: int = 9


#: RGB colour (uint8) of each label id, shape (8, 3), background black; chosen
#: to stand out on the blue boards of the UMD captures. Every figure uses it.
LABEL_COLORS = np.array(
    [
        (0, 0, 0),        # background
        (230, 25, 75),    # grasp: red
        (255, 215, 0),    # cut: yellow
        (60, 190, 75),    # scoop: green
        (240, 50, 230),   # contain: magenta
        (245, 130, 48),   # pound: orange
        (165, 105, 45),   # support: brown
        (70, 230, 240),   # wrap-grasp: cyan
    ],
    dtype=np.uint8,
)
LABEL_COLORS.setflags(write=False)


def label_id(name: str) -> int:
    """Id of a label given its name (``"wrap-grasp"`` or ``"wrap_grasp"``)."""
    key = name.strip().lower().replace("_", "-")
    try:
        return LABEL_NAMES.index(key)
    except ValueError:
        raise KeyError(f"unknown label {name!r}; known: {', '.join(LABEL_NAMES)}") from None


#: Material names by id (thesis section 4.4.1: "ceramic, fabric, food, metal,
#: paper, plastic, rubber, sponge, and wood"), id 0 ``none``: background and
#: everything that is not an object (table, wall, board, markers).
MATERIAL_NAMES: tuple[str, ...] = (
    "none",
    "ceramic",
    "fabric",
    "food",
    "metal",
    "paper",
    "plastic",
    "rubber",
    "sponge",
    "wood",
)
#: The nine material names, ids 1..9 in order.
OBJECT_MATERIALS: tuple[str, ...] = MATERIAL_NAMES[1:]
#: Material ids 0..9 (``none`` included), as ``N_CLASSES`` counts background.
N_MATERIAL_CLASSES: int = len(MATERIAL_NAMES)
NO_MATERIAL: int = 0

#: RGB colour (uint8) of each material id, shape (10, 3), ``none`` black.
MATERIAL_COLORS = np.array(
    [
        (0, 0, 0),        # none
        (250, 190, 212),  # ceramic: pink
        (145, 30, 180),   # fabric: purple
        (210, 245, 60),   # food: lime
        (128, 128, 128),  # metal: grey
        (255, 250, 200),  # paper: beige
        (0, 130, 200),    # plastic: blue
        (40, 40, 40),     # rubber: near black
        (255, 225, 25),   # sponge: yellow
        (170, 110, 40),   # wood: brown
    ],
    dtype=np.uint8,
)
MATERIAL_COLORS.setflags(write=False)


def material_id(name: str) -> int:
    """Id of a material given its name (``"metal"``; ``"none"`` is 0)."""
    key = name.strip().lower()
    try:
        return MATERIAL_NAMES.index(key)
    except ValueError:
        raise KeyError(f"unknown material {name!r}; known: {', '.join(MATERIAL_NAMES)}") from None
