"""Geometry stage: depth clean-up, 3D points, normals, curvature and the raw feature maps.

Pure functions, arrays in and arrays out (thesis sections 2.4, 2.7.1 and 3.3).
Conventions: depth in metres with NaN for missing; 3D points in the camera
frame (x right, y down, z forward), metres; images are HxW[xC] float32.

Pipeline of a frame::

    filled, measured = clean_depth(frame.depth)
    points = backproject(filled, frame.intrinsics)
    normals = surface_normals(points)
    k1, k2 = principal_curvatures(points, normals)
    maps = raw_feature_maps(frame)          # what HMP codes

Modules: :mod:`~shmp.geometry.depth` (:func:`clean_depth`,
:func:`backproject`, :func:`hog_depth`), :mod:`~shmp.geometry.normals`
(:func:`surface_normals`), :mod:`~shmp.geometry.curvature`
(:func:`principal_curvatures`, :func:`shape_index`, :func:`curvedness`; the
curvature sign convention is stated there) and :mod:`~shmp.geometry.maps`
(:func:`raw_feature_maps`); :mod:`~shmp.geometry.roi`
(:func:`support_plane_roi`) finds the points off the support plane, and
:func:`region_of_interest` decides whether a frame's detector labels them or the whole frame;
:mod:`~shmp.geometry.capture` (:func:`capture_problems`) tells a frame captured unlike the training data. Their numba kernels sit beside them in
``_depth_kernels``, ``_normal_kernels``, ``_curvature_kernels``,
``_quadric_kernels`` and ``_window_kernels``, each with its numpy twin.

The raw feature kinds live in :mod:`shmp.core.features` and the colour
conversions in :mod:`shmp.geometry.color`; both are re-exported here, where users
already import them from.
"""

from __future__ import annotations

from shmp.core.features import RAW_FEATURE_CHANNELS, RAW_FEATURE_KINDS
from shmp.geometry.capture import capture_problems, registration_offset
from shmp.geometry.color import rgb_to_gray, rgb_to_lab
from shmp.geometry.curvature import curvedness, principal_curvatures, shape_index
from shmp.geometry.depth import backproject, clean_depth, hog_depth
from shmp.geometry.maps import CURVATURE_SCALE, raw_feature_maps
from shmp.geometry.normals import surface_normals
from shmp.geometry.parts import Part, extract_parts
from shmp.geometry.roi import (
    ROI_MODES,
    fit_support_plane,
    grow_to_labels,
    region_of_interest,
    segments_in_roi,
    support_plane_roi,
)

__all__ = [
    "ROI_MODES",
    "capture_problems",
    "clean_depth",
    "Part",
    "extract_parts",
    "backproject",
    "surface_normals",
    "principal_curvatures",
    "shape_index",
    "curvedness",
    "hog_depth",
    "rgb_to_gray",
    "rgb_to_lab",
    "raw_feature_maps",
    "RAW_FEATURE_KINDS",
    "RAW_FEATURE_CHANNELS",
    "CURVATURE_SCALE",
    "fit_support_plane",
    "grow_to_labels",
    "region_of_interest",
    "registration_offset",
    "support_plane_roi",
    "segments_in_roi",
]
