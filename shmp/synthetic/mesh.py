"""Triangle meshes built from parametric primitives.

Every primitive is a grid surface ``P[i, j]`` (rows along one parameter,
columns along the other) cut into two triangles per cell; tubes, lathes
(surfaces of revolution), plates and boxes are grids with the right
parametrisation. Vertex normals are the area-weighted mean of the face
normals of each grid, so a grid is smooth and the seams between grids are
sharp, as on a real tool.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Mesh", "grid", "tube", "lathe", "plate", "box", "concat", "rot_z"]


@dataclass
class Mesh:
    """A triangle mesh with one part index per face.

    Attributes
    ----------
    V : float64 (n, 3)   vertex positions
    N : float64 (n, 3)   unit vertex normals
    F : int32 (m, 3)     triangles
    P : int32 (m,)       part index of each face (local to the tool)
    """

    V: np.ndarray
    N: np.ndarray
    F: np.ndarray
    P: np.ndarray


def _vertex_normals(V, F):
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    fn = np.cross(b - a, c - a)
    N = np.zeros_like(V)
    for k in range(3):
        np.add.at(N, F[:, k], fn)
    n = np.linalg.norm(N, axis=1, keepdims=True)
    N = np.where(n > 1e-20, N / np.maximum(n, 1e-20), np.array([0.0, 0.0, 1.0]))
    return N


def grid(P, part=0, wrap_u=False, wrap_v=False, mask=None) -> Mesh:
    """Triangulate a grid of points ``P`` (nu, nv, 3).

    Parameters
    ----------
    P : array (nu, nv, 3)
    part : int or array (nu-1, nv-1)
        Part index of each cell.
    wrap_u, wrap_v : bool
        Close the grid along rows / columns (tubes, lathes).
    mask : bool array of cells or None
        Cells to keep (slots and holes are cells left out).
    """
    P = np.asarray(P, np.float64)
    nu, nv = P.shape[:2]
    idx = np.arange(nu * nv).reshape(nu, nv)
    if wrap_u:
        idx = np.concatenate([idx, idx[:1]], 0)
    if wrap_v:
        idx = np.concatenate([idx, idx[:, :1]], 1)
    a = idx[:-1, :-1]
    b = idx[1:, :-1]
    c = idx[1:, 1:]
    d = idx[:-1, 1:]
    cu, cv = a.shape
    part = np.broadcast_to(np.asarray(part, np.int32), (cu, cv))
    keep = np.ones((cu, cv), bool) if mask is None else np.broadcast_to(mask, (cu, cv))
    t1 = np.stack([a, b, c], -1)[keep]
    t2 = np.stack([a, c, d], -1)[keep]
    F = np.concatenate([t1, t2], 0).astype(np.int32)
    FP = np.concatenate([part[keep], part[keep]]).astype(np.int32)
    V = P.reshape(-1, 3)
    return Mesh(V, _vertex_normals(V, F), F, FP)


def concat(meshes) -> Mesh:
    """One mesh from several (face indices offset, parts kept)."""
    Vs, Ns, Fs, Ps = [], [], [], []
    off = 0
    for m in meshes:
        Vs.append(m.V)
        Ns.append(m.N)
        Fs.append(m.F + off)
        Ps.append(m.P)
        off += m.V.shape[0]
    return Mesh(np.concatenate(Vs), np.concatenate(Ns), np.concatenate(Fs).astype(np.int32),
                np.concatenate(Ps).astype(np.int32))


def _frames(path):
    """Rotation-minimising frames (tangent, normal, binormal) along a polyline."""
    path = np.asarray(path, np.float64)
    t = np.gradient(path, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    ref = np.array([0.0, 0.0, 1.0])
    if abs(t[0] @ ref) > 0.9:
        ref = np.array([0.0, 1.0, 0.0])
    n = ref - (ref @ t[0]) * t[0]
    n /= np.linalg.norm(n)
    ns = [n]
    for i in range(1, len(path)):
        n = ns[-1] - (ns[-1] @ t[i]) * t[i]
        nn = np.linalg.norm(n)
        n = n / nn if nn > 1e-12 else ns[-1]
        ns.append(n)
    N = np.array(ns)
    B = np.cross(t, N)
    return t, N, B


def tube(path, ry, rz, n_around=16, part=0, caps=True, squareness=2.0, closed=False) -> Mesh:
    """Sweep a (super)ellipse cross-section along a polyline.

    Parameters
    ----------
    path : (k, 3) polyline
    ry, rz : float or (k,) semi-axes of the cross-section; ``rz`` lies along
        the frame normal (world up for a path in the horizontal plane).
    squareness : float
        Superellipse exponent: 2 is an ellipse, larger is a rounded
        rectangle (flat handles, boxy heads).
    closed : bool
        The path is a loop (rings, torus handles).
    """
    path = np.asarray(path, np.float64)
    k = len(path)
    ry = np.broadcast_to(np.asarray(ry, np.float64), (k,))
    rz = np.broadcast_to(np.asarray(rz, np.float64), (k,))
    if closed:
        ext = np.concatenate([path[-1:], path, path[:1]])
        t, N, B = _frames(ext)
        t, N, B = t[1:-1], N[1:-1], B[1:-1]
    else:
        t, N, B = _frames(path)
    th = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    c, s = np.cos(th), np.sin(th)
    e = 2.0 / squareness
    cc = np.sign(c) * np.abs(c) ** e
    ss = np.sign(s) * np.abs(s) ** e
    P = (path[:, None, :] + ry[:, None, None] * cc[None, :, None] * B[:, None, :]
         + rz[:, None, None] * ss[None, :, None] * N[:, None, :])
    meshes = [grid(P, part, wrap_u=closed, wrap_v=True)]
    if caps and not closed:
        for i, sign in ((0, -1.0), (k - 1, 1.0)):
            ring = P[i]
            centre = np.repeat(path[i][None], n_around, 0)
            g = grid(np.stack([centre, ring], 0) if sign > 0 else np.stack([ring, centre], 0), part, wrap_v=True)
            g.N[:] = sign * t[i]
            meshes.append(g)
    return concat(meshes)


def lathe(r, z, n_around=40, part=0, sx=1.0, sy=1.0) -> Mesh:
    """Surface of revolution of the profile ``(r(s), z(s))`` about the z axis.

    ``part`` may be an array of one index per profile segment (inside,
    outside, rim). ``sx, sy`` squash the result into an elliptic plan (spoon
    and ladle bowls).
    """
    r = np.asarray(r, np.float64)
    z = np.asarray(z, np.float64)
    th = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    P = np.stack([sx * r[:, None] * np.cos(th)[None], sy * r[:, None] * np.sin(th)[None],
                  np.repeat(z[:, None], n_around, 1)], -1)
    part = np.asarray(part, np.int32)
    if part.ndim == 1:
        part = np.repeat(part[:, None], n_around, 1)
    return grid(P, part, wrap_v=True)


def plate(length, w_left, w_right, thickness, n_u=60, n_v=9, part=0, bend=None, mask=None) -> Mesh:
    """A thin plate along x (blades, turner and shovel heads, saw blades).

    Parameters
    ----------
    length : float
    w_left, w_right : callables of u in [0, 1] -> half-width on the -y / +y side
        (a serrated edge is a saw-tooth added to one side).
    thickness : float or callable of (u, v)
    bend : callable (x, y) -> z offset (curved trowel and scoop heads), or None
    mask : callable (U, V) -> bool for the cells to keep (slots), or None
    """
    u = np.linspace(0, 1, n_u)
    v = np.linspace(-1, 1, n_v)
    U, Vv = np.meshgrid(u, v, indexing="ij")
    wl, wr = w_left(u)[:, None], w_right(u)[:, None]
    X = U * length
    Y = np.where(Vv < 0, Vv * wl, Vv * wr)
    Z0 = bend(X, Y) if bend is not None else np.zeros_like(X)
    th = thickness(U, Vv) if callable(thickness) else np.full_like(X, thickness)
    top = np.stack([X, Y, Z0 + th / 2], -1)
    bot = np.stack([X, Y, Z0 - th / 2], -1)
    cm = None
    if mask is not None:
        Uc = 0.5 * (U[1:, 1:] + U[:-1, :-1])
        Vc = 0.5 * (Vv[1:, 1:] + Vv[:-1, :-1])
        cm = mask(Uc, Vc)
    meshes = [grid(top, part, mask=cm), grid(bot[:, ::-1], part, mask=None if cm is None else cm[:, ::-1])]
    # side strip around the outline
    ring = np.concatenate([top[:, 0], top[-1, 1:], top[::-1, -1][1:], top[0, ::-1][1:-1]])
    ringb = np.concatenate([bot[:, 0], bot[-1, 1:], bot[::-1, -1][1:], bot[0, ::-1][1:-1]])
    meshes.append(grid(np.stack([ring, ringb], 1), part, wrap_u=True))
    return concat(meshes)


def box(size, centre=(0.0, 0.0, 0.0), part=0) -> Mesh:
    """An axis-aligned box (six flat faces with sharp edges)."""
    sx, sy, sz = np.asarray(size, np.float64) / 2
    cx, cy, cz = centre
    faces = []
    for axis in range(3):
        for sgn in (-1.0, 1.0):
            a, b = [i for i in range(3) if i != axis]
            s = np.array([sx, sy, sz])
            g = np.zeros((2, 2, 3))
            for i, ua in enumerate((-1, 1)):
                for j, ub in enumerate((-1, 1)):
                    p = np.zeros(3)
                    p[axis] = sgn * s[axis]
                    p[a] = ua * s[a]
                    p[b] = ub * s[b]
                    g[i, j] = p + (cx, cy, cz)
            m = grid(g, part)
            n = np.zeros(3)
            n[axis] = sgn
            m.N[:] = n
            faces.append(m)
    return concat(faces)


def rot_z(a):
    """Rotation by ``a`` radians about the z axis (3x3)."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
