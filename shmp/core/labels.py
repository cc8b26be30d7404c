"""The label table of the UMD RGB-D Part Affordance Dataset.

This module is the only place that names label ids; everything else imports
from here.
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
