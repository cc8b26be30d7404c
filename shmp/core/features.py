"""Raw feature kinds and the named feature sets: the one home of both.

The raw per-pixel features of thesis section 2.7.1 (RGB, grayscale, depth,
surface normals, curvature) are each coded by their own HMP paths; the named
sets of section 2.7.2 (*Appearance*, *Geometry*, *All*) select which of them
a model concatenates. Every stage that needs a kind's name, its channel count
or a set's members imports it from here.
"""

from __future__ import annotations

from shmp.core.errors import ConfigError

__all__ = [
    "RAW_FEATURE_KINDS",
    "RAW_FEATURE_CHANNELS",
    "CHAPTER2_KINDS",
    "FEATURE_SETS",
    "APPEARANCE_KINDS",
    "GEOMETRY_KINDS",
    "resolve_features",
    "feature_family",
]

#: The raw per-pixel features of thesis section 2.7.1, in the thesis's order.
#: ``"sicv"`` is chapter 3's shape index and curvedness (section 3.3.3, eq. 3.1),
#: the two kinds Table 3.3's S-HMP adds to depth, normals and curvature.
RAW_FEATURE_KINDS = ("rgb", "gray", "depth", "normal", "curvature", "sicv")
#: The raw features of chapter 2 (section 2.7.1): what the experiments code by
#: default, so that every chapter-2 experiment shares one encoder and cache.
CHAPTER2_KINDS = RAW_FEATURE_KINDS[:5]
#: Number of channels of each raw feature map.
RAW_FEATURE_CHANNELS = {"rgb": 3, "gray": 1, "depth": 1, "normal": 3, "curvature": 2, "sicv": 2}

#: Named raw-feature sets of thesis section 2.7.2.
FEATURE_SETS = {
    "all": ("gray", "depth", "normal", "curvature"),
    "appearance": ("rgb", "gray"),
    "geometry": ("depth", "normal", "curvature"),
    # Table 3.3's S-HMP (section 3.3): depth, surface normals, principal
    # curvatures, shape index and curvedness
    "chapter3": ("depth", "normal", "curvature", "sicv"),
}
#: The kinds the thesis calls appearance and geometry features (section 2.7.2).
APPEARANCE_KINDS = FEATURE_SETS["appearance"]
GEOMETRY_KINDS = FEATURE_SETS["geometry"]

_ALIASES = {"grayscale": "gray", "normals": "normal", "si_cv": "sicv", "shape_index": "sicv"}


def resolve_features(features) -> tuple[str, ...]:
    """Raw feature kinds of a ``features`` option.

    ``"all"`` is (gray, depth, normal, curvature), the thesis's *All*
    (section 2.7.2: "we find grayscale, depth, normal, and curvature to be
    the most effective features. We concatenate these M-HMP features and
    refer to this final feature representation as All"); ``"appearance"``
    is (rgb, gray); ``"geometry"`` (depth, normal, curvature);
    ``"chapter3"`` (depth, normal, curvature, sicv), the S-HMP of Table 3.3
    (section 3.3: "depth, surface normals, principal curvatures, shape
    index and curvedness"); a single kind
    name, a comma-separated string or a list of kinds is taken as given
    (duplicates dropped, order kept).

    Raises
    ------
    ConfigError
        For an unknown set or kind name, or an empty selection.
    """
    if isinstance(features, str):
        key = features.strip().lower()
        if key in FEATURE_SETS:
            return FEATURE_SETS[key]
        kinds = [k.strip() for k in key.split(",") if k.strip()]
    else:
        try:
            kinds = [str(k).strip().lower() for k in features]
        except TypeError:
            raise ConfigError(f"features must be a name or a list of kinds, got {features!r}") from None
    kinds = list(dict.fromkeys(kinds))
    bad = [k for k in kinds if k not in RAW_FEATURE_KINDS]
    if not kinds or bad:
        raise ConfigError(f"unknown feature kind(s) {bad or features!r}; use 'all', 'appearance', 'geometry' "
                          f"or kinds from {RAW_FEATURE_KINDS}")
    return tuple(kinds)


def feature_family(name: str) -> str:
    """``"appearance"``, ``"geometry"`` or ``"other"`` for a kind or set name
    (the colour families of the thesis's Fig. 2.4)."""
    key = _ALIASES.get(str(name).strip().lower(), str(name).strip().lower())
    if key in APPEARANCE_KINDS or key == "appearance":
        return "appearance"
    if key in GEOMETRY_KINDS or key in ("geometry", "sicv", "chapter3"):
        return "geometry"
    return "other"
