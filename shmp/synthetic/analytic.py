"""Analytic RGB-D scenes with known geometry, for tests and benchmarks.

Unlike the rendered tools of :mod:`shmp.synthetic.generator`, these
scenes are closed-form: every pixel's depth is a ray-surface intersection, so
what a stage should find (a depth edge, a crease, a sphere's curvature) is
known exactly.
"""

from __future__ import annotations

import numpy as np

from shmp.io.frame import Frame, Intrinsics

__all__ = ["plane_and_sphere"]


def plane_and_sphere(noise: float = 0.0, seed: int = 0, h: int = 480, w: int = 640) -> Frame:
    """A grey sphere before a grey plane, with Gaussian colour noise.

    The sphere (radius 0.2 m, centre 0.9 m ahead) stands before a plane
    tilted away from the camera (1.2 m deep at the centre row), seen by a
    Primesense camera of the frame's size; both are mid grey (120) plus
    uint8 noise of standard deviation ``noise``. The sphere's outline is a
    depth edge and a normal edge with no colour edge: what RGB-D SLIC must
    follow when colour noise is strong (thesis section 2.3).

    Returns
    -------
    Frame
        ``labels`` 1 on the sphere, 0 on the plane.
    """
    k = Intrinsics.primesense(w, h)
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    ray = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)], axis=-1)
    z_plane = 1.2 / (1 - 0.4 * ray[..., 1])
    c, r = np.array([0.0, 0.0, 0.9]), 0.2
    a = np.sum(ray * ray, axis=-1)
    b = -2 * ray @ c
    disc = b * b - 4 * a * (c @ c - r * r)
    t = np.where(disc > 0, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), np.inf)
    sphere = t < z_plane
    depth = np.where(sphere, t, z_plane).astype(np.float32)
    rgb = 120 + np.random.default_rng(seed).normal(0, noise, (h, w, 3))
    rgb = np.clip(np.round(rgb), 0, 255).astype(np.uint8)
    return Frame(rgb, depth, k, labels=sphere.astype(np.uint8))
