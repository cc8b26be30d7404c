"""Part builders of the 17 UMD tool categories: the shapes of the synthetic tools.

Each builder draws one tool instance's parts (handles, blades, heads, shells)
into a :class:`ToolBuilder`, with sizes, proportions, curvatures and colours
drawn per instance from the catalogue's ranges (typical sizes of the
kitchen and workshop tools, ``docs/synthetic_calibration.md``); a
:class:`~shmp.synthetic.ranges.PartRanges` replaces the ranges of the main part
dimensions it names (:data:`~shmp.synthetic.ranges.DIMENSIONS`), through
:meth:`ToolBuilder.dim`. :data:`BUILDERS` maps a category to its builder.
Every part is added with its material (a key of
:data:`~shmp.synthetic.catalog.MATERIALS`), which fixes its material label.
:data:`OBJECT_BUILDERS` draws the non-tool objects of the extended dataset
(thesis section 4.4.1: fruit, food boxes, office and cleaning supplies,
cloth), whose parts afford nothing (role ``none``: label 0, ranks 0) but
carry their material. Tools are built in their own frame: x along the
tool, z up, lying at rest on the plane z = 0 and centred on the origin in
plan. :func:`shmp.synthetic.tools.build_tool` is the entry point.
"""

from __future__ import annotations

import numpy as np

from shmp.synthetic.catalog import Part, ToolModel
from shmp.synthetic.mesh import Mesh, box, concat, grid, lathe, plate, tube
from shmp.synthetic.ranges import PartRanges

__all__ = ["BUILDERS", "OBJECT_BUILDERS", "ToolBuilder"]


class ToolBuilder:
    """Collects the parts of one tool instance as its builder draws them.

    Parameters
    ----------
    rng : numpy Generator
        Every shape and colour draw of the instance (seeded by ``(seed, name)``).
    category : str, optional
        The tool's category (what :meth:`dim` looks up in ``ranges``).
    ranges : PartRanges, optional
        Ranges that replace the catalogue's for the dimensions they name.
    """

    def __init__(self, rng, category: str | None = None, ranges: PartRanges | None = None):
        self.rng = rng
        self.category = category
        self.ranges = ranges
        self.meshes: list[Mesh] = []
        self.parts: list[Part] = []

    def add(self, mesh: Mesh, role: str, material: str, albedo, texture=None):
        """Add a part: its mesh, role (:data:`ROLE_RANKS`), material and colour."""
        mesh.P[:] = len(self.parts)
        self.meshes.append(mesh)
        self.parts.append(Part(role, material, tuple(float(c) for c in np.clip(albedo, 0, 1)), texture))
        return self

    def u(self, lo, hi):
        """A uniform draw in ``[lo, hi)``."""
        return float(self.rng.uniform(lo, hi))

    def dim(self, dimension: str, lo, hi):
        """A uniform draw of a named part dimension: from ``ranges`` when it has one for the category, else ``[lo, hi)``.

        One draw of the generator either way, so the other draws of the instance keep their values.
        """
        r = self.ranges.get(self.category, dimension) if self.ranges is not None else None
        return self.u(*(r if r is not None else (lo, hi)))

    def choice(self, seq):
        """One element of ``seq``."""
        return seq[int(self.rng.integers(len(seq)))]

    def finish(self, name, category) -> ToolModel:
        """The tool model: parts joined, resting on z = 0, centred on the origin in plan."""
        m = concat(self.meshes)
        V = m.V.copy()
        V[:, 2] -= V[:, 2].min()
        lo, hi = V[:, :2].min(0), V[:, :2].max(0)
        V[:, :2] -= (lo + hi) / 2
        return ToolModel(name, category, Mesh(V, m.N, m.F, m.P), self.parts)


# --- colour palettes --------------------------------------------------------

def _jitter(rng, c, s=0.05):
    return np.clip(np.asarray(c, float) + rng.normal(0, s, 3), 0, 1)


def _colour(b: ToolBuilder, material: str):
    rng = b.rng
    if material == "wood":
        return _jitter(rng, b.choice([(0.72, 0.55, 0.36), (0.62, 0.42, 0.24), (0.80, 0.66, 0.46), (0.45, 0.28, 0.15)]), 0.04)
    if material == "metal":
        return _jitter(rng, b.choice([(0.55, 0.55, 0.57), (0.48, 0.49, 0.52), (0.62, 0.62, 0.64), (0.25, 0.25, 0.27)]), 0.02)
    if material == "rubber":
        return _jitter(rng, b.choice([(0.08, 0.08, 0.08), (0.12, 0.12, 0.14), (0.10, 0.10, 0.10), (0.55, 0.10, 0.08)]), 0.02)
    if material == "paper":
        return _jitter(rng, (0.92, 0.92, 0.90), 0.02)
    if material == "ceramic":
        return _jitter(rng, b.choice([(0.93, 0.93, 0.92), (0.10, 0.55, 0.55), (0.08, 0.08, 0.10), (0.75, 0.40, 0.22),
                                      (0.85, 0.82, 0.70), (0.20, 0.30, 0.60), (0.65, 0.15, 0.15)]), 0.03)
    # plastic / matte
    return _jitter(rng, b.choice([(0.85, 0.12, 0.10), (0.10, 0.55, 0.15), (0.95, 0.85, 0.10), (0.12, 0.12, 0.12),
                                  (0.15, 0.35, 0.75), (0.95, 0.50, 0.10), (0.90, 0.90, 0.88), (0.45, 0.75, 0.65),
                                  (0.55, 0.20, 0.55)]), 0.04)


def _handle(b: ToolBuilder, x0, x1, r, z=None, shape=None, role="handle", material=None, z1=None, n=28):
    """A handle along x from x0 to x1 (round, oval or flat), slightly bulged."""
    shape = shape or b.choice(["round", "oval", "flat"])
    material = material or b.choice(["wood", "plastic", "rubber"])
    s = np.linspace(0, 1, n)
    bulge = 1.0 + b.u(-0.08, 0.15) * np.sin(np.pi * s) + b.u(-0.1, 0.1) * (s - 0.5)
    ry = r * bulge
    if shape == "round":
        rz, sq = ry, 2.0
    elif shape == "oval":
        rz, sq = ry * b.u(0.6, 0.8), 2.0
    else:
        rz, sq = ry * b.u(0.35, 0.5), 3.5
    z = rz.max() if z is None else z
    z1 = z if z1 is None else z1
    path = np.stack([x0 + (x1 - x0) * s, np.zeros(n), z + (z1 - z) * s], 1)
    b.add(tube(path, ry, rz, 16, squareness=sq), role, material, _colour(b, material))
    return rz.max()


def _lathe_shell(b, r_out, z_out, thick, roles, materials, colours, n_around=40, sx=1.0, sy=1.0, rim_role=None,
                 thick_z=None):
    """Shell of revolution from an outer profile (bottom -> rim); inner offset by ``thick``.

    ``roles = (outside_role, inside_role)``.
    """
    r_out = np.asarray(r_out, float)
    z_out = np.asarray(z_out, float)
    tz = thick if thick_z is None else thick_z
    r_in = np.maximum(r_out - thick, 0.0)
    z_in = np.maximum(z_out, z_out[0] + tz)
    r_in[0] = 0.0
    # outer: centre of the foot -> rim; rim; inner: rim -> centre
    ro = np.concatenate([[0.0], r_out])
    zo = np.concatenate([[z_out[0]], z_out])
    ri = r_in[::-1]
    zi = z_in[::-1]
    b.add(lathe(ro, zo, n_around, sx=sx, sy=sy), roles[0], materials[0], colours[0])
    rim = lathe([r_out[-1], r_out[-1] - thick / 2, r_in[-1]], [z_out[-1], z_out[-1] + tz * 0.3, z_in[-1]],
                n_around, sx=sx, sy=sy)
    b.add(rim, rim_role or roles[1], materials[1], colours[1])
    b.add(lathe(ri, zi, n_around, sx=sx, sy=sy), roles[1], materials[1], colours[1])


# --- the 17 categories ------------------------------------------------------

def _bowl(b):
    R, H = b.dim("contain.length", 0.065, 0.10), b.u(0.045, 0.08)
    rf = R * b.u(0.35, 0.5)
    p = b.u(0.8, 1.4)
    a = np.linspace(0, np.pi / 2, 16)
    r = rf + (R - rf) * np.sin(a) ** p
    z = H * (1 - np.cos(a))
    mat = b.choice(["ceramic", "plastic", "metal"])
    c = _colour(b, mat)
    _lathe_shell(b, r, z, b.u(0.003, 0.006), ("contain", "contain"), (mat, mat), (c, c * b.u(0.85, 1.0)))


def _cup(b):
    Rt, H = b.dim("contain.length", 0.033, 0.045), b.u(0.075, 0.11)
    Rb = Rt * b.u(0.65, 0.85)
    s = np.linspace(0, 1, 10)
    mat = b.choice(["paper", "paper", "plastic"])
    c = _colour(b, mat)
    _lathe_shell(b, Rb + (Rt - Rb) * s, H * s, 0.0015, ("wrap_cup", "contain"), (mat, mat), (c, c * 0.97),
                 n_around=36)
    if mat == "paper":
        b.parts[-3].texture = "paper"


def _mug(b):
    R, H = b.dim("contain.length", 0.035, 0.05), b.u(0.08, 0.12)
    taper = b.choice([1.0, 1.0, b.u(0.75, 0.9), b.u(1.05, 1.15)])
    s = np.linspace(0, 1, 10)
    r = R * (taper + (1 - taper) * s)
    mat = b.choice(["ceramic", "ceramic", "plastic"])
    c = _colour(b, mat)
    tex = "dots" if b.rng.random() < 0.3 else None
    cin = c if b.rng.random() < 0.6 else _colour(b, "ceramic")
    _lathe_shell(b, r, H * s, b.u(0.004, 0.006), ("wrap_mug", "contain"), (mat, mat), (c, cin))
    b.parts[-3].texture = tex
    # handle in the xz plane on the +x side
    zt, zb = H * b.u(0.75, 0.88), H * b.u(0.18, 0.32)
    w = b.u(0.025, 0.04)
    xr = R - 0.003
    if b.rng.random() < 0.5:  # round (C shaped)
        t = np.linspace(-np.pi / 2, np.pi / 2, 24)
        zc, hz = (zt + zb) / 2, (zt - zb) / 2
        path = np.stack([xr + w * np.cos(t), np.zeros_like(t), zc - hz * np.sin(t)], 1)
        ry, rz, sq = b.u(0.005, 0.008), b.u(0.004, 0.006), 2.0
    else:  # angular (D shaped with rounded corners)
        pts = np.array([[xr, zt], [xr + w, zt], [xr + w, zb], [xr, zb]])
        seg = [np.linspace(pts[i], pts[i + 1], 8, endpoint=i == 2) for i in range(3)]
        pz = np.concatenate(seg)
        k = np.array([0.25, 0.5, 0.25])
        for _ in range(3):
            pz[1:-1] = k[0] * pz[:-2] + k[1] * pz[1:-1] + k[2] * pz[2:]
        path = np.stack([pz[:, 0], np.zeros(len(pz)), pz[:, 1]], 1)
        ry, rz, sq = b.u(0.006, 0.009), b.u(0.003, 0.005), 3.0
    b.add(tube(path, ry, rz, 12, squareness=sq), "handle_mug", mat, c)


def _pot(b):
    Rt, H = b.dim("contain.length", 0.055, 0.075), b.u(0.08, 0.12)
    Rb = Rt * b.u(0.65, 0.8)
    rim_h = H * b.u(0.12, 0.2)
    s = np.linspace(0, 1, 10)
    r = np.concatenate([Rb + (Rt - Rb) * s * (H - rim_h) / H, [Rt + 0.006, Rt + 0.007]])
    z = np.concatenate([(H - rim_h) * s, [H - rim_h + 0.002, H]])
    mat = b.choice(["ceramic", "plastic"])
    c = _jitter(b.rng, b.choice([(0.72, 0.38, 0.20), (0.10, 0.50, 0.50), (0.25, 0.25, 0.27), (0.80, 0.78, 0.70)]), 0.03)
    _lathe_shell(b, r, z, b.u(0.005, 0.008), ("wrap_mug", "contain"), (mat, mat), (c, c * 0.9))


def _hammer(b):
    L = b.u(0.22, 0.30)
    hr = b.dim("grasp.width", 0.011, 0.015)
    head_r = b.u(0.011, 0.014)
    head_w = head_r  # half-size of the head along the handle (its height when upright)
    head_len = b.dim("pound.length", 0.09, 0.12)
    dark = b.rng.random() < 0.5
    metal_c = np.array((0.22, 0.22, 0.24)) if dark else _colour(b, "metal")
    zh = max(head_r * 1.3, hr * 1.2)  # the handle rests on the board beside the head
    _handle(b, -L / 2, L / 2 - head_w, hr, z=zh, role="handle", z1=zh,
            material=b.choice(["wood", "wood", "rubber", "plastic"]))
    # head across the handle: face on -y, claw on +y
    x = L / 2
    zc = head_r * 1.3
    s = np.linspace(0, 1, 12)
    face = np.stack([np.full(12, x), -head_len * 0.45 * s, np.full(12, zc)], 1)
    b.add(tube(face, head_w * (1 + 0.15 * s), head_r * (1 + 0.15 * s), 16), "head_pound", "metal", metal_c)
    t = np.linspace(0, 1, 14)
    # the claw curves back towards the handle, in the board's plane (the hammer lies on its side)
    claw = np.stack([np.full(14, x) - 0.02 * t ** 2, head_len * 0.55 * t, zc - 0.004 * t ** 2], 1)
    b.add(tube(claw, head_w * (1 - 0.6 * t), head_r * (0.9 - 0.6 * t) + 0.002, 12, squareness=3.0),
          "head_pound", "metal", metal_c)
    b.add(box((2.2 * head_w, 2.4 * head_r, 2.6 * head_r), (x, 0.0, zc)), "head_pound", "metal", metal_c)


def _mallet(b):
    L = b.u(0.20, 0.30)
    hr = b.dim("grasp.width", 0.009, 0.013)
    R = b.dim("pound.width", 0.025, 0.035)
    hl = b.dim("pound.length", 0.08, 0.12)
    _handle(b, -L / 2, L / 2 - R, hr, z=hr, z1=R, shape="round", role="handle",
            material=b.choice(["wood", "wood", "plastic"]))
    mat = b.choice(["wood", "rubber", "plastic"])
    c = _colour(b, mat)
    s = np.linspace(-hl / 2, hl / 2, 10)
    path = np.stack([np.full(10, L / 2), s, np.full(10, R)], 1)
    if b.rng.random() < 0.5:
        b.add(tube(path, R, R, 20), "head_pound", mat, c)
    else:
        b.add(tube(path, R * 0.9, R, 20, squareness=5.0), "head_pound", mat, c)


def _tenderizer(b):
    L = b.u(0.15, 0.22)
    hr = b.u(0.008, 0.012)
    hx, hy, hz = b.dim("pound.width", 0.035, 0.05), b.dim("pound.length", 0.05, 0.07), b.u(0.03, 0.04)
    mat = b.choice(["metal", "metal", "wood"])
    _handle(b, -L / 2, L / 2, hr, z=hz / 2, role="handle",
            material=b.choice(["metal", "plastic", "wood"]), shape=b.choice(["round", "flat"]))
    c = _colour(b, mat)
    b.add(box((hx, hy, hz), (L / 2 + hx / 2, 0.0, hz / 2)), "head_pound", mat, c, texture="grip")


def _knife(b):
    kind = b.choice(["paring", "utility", "chef", "bread"])
    BL = {"paring": (0.08, 0.10), "utility": (0.12, 0.15), "chef": (0.18, 0.22), "bread": (0.20, 0.25)}[kind]
    BW = {"paring": (0.015, 0.02), "utility": (0.018, 0.025), "chef": (0.035, 0.045), "bread": (0.022, 0.03)}[kind]
    L, W = b.dim("cut.length", *BL), b.dim("cut.width", *BW)
    HL = b.u(0.09, 0.13)
    hr = b.dim("grasp.width", 0.009, 0.012)
    hz = _handle(b, -HL, 0.0, hr, shape=b.choice(["oval", "flat"]),
                 material=b.choice(["plastic", "wood", "rubber"]))
    # bolster (unlabelled)
    s = np.linspace(0, 1, 4)
    bol = np.stack([0.012 * s, np.zeros(4), np.full(4, hz)], 1)
    b.add(tube(bol, hr * 0.9, hz * 0.8, 12), "none", "metal", _colour(b, "metal"))
    p = b.u(1.5, 3.0)
    serr = kind == "bread" or b.rng.random() < 0.15
    tooth = b.u(0.003, 0.005)

    def w_edge(u):
        w = W * (1 - u ** p) * 0.7 + 0.0005
        if serr:
            w = w - 0.0012 * np.abs(((u * L / tooth) % 1.0) - 0.5) * 2
        return np.maximum(w, 0.0003)

    def w_back(u):
        return W * 0.3 * (1 - u ** 6) + 0.0003

    t = b.u(0.0015, 0.0025)
    x0 = 0.012
    n_u = 140 if serr else 50
    blade = plate(L, w_back, w_edge, lambda U, V: t * (1 - 0.6 * (V > 0) * V), n_u=n_u, n_v=7,
                  bend=lambda X, Y: hz * (1 - X / L) * 0.8 + t / 2)
    blade.V[:, 0] += x0
    b.add(blade, "blade_knife", "metal", _colour(b, "metal"))


def _saw(b):
    L = b.dim("cut.length", 0.25, 0.35)
    W0, W1 = b.u(0.07, 0.10), b.u(0.025, 0.04)
    tooth = b.u(0.003, 0.005)
    t = 0.001

    def w_edge(u):
        return np.maximum((W0 + (W1 - W0) * u) * 0.5 - 0.0015 * np.abs(((u * L / tooth) % 1) - 0.5) * 2, 0.001)

    def w_back(u):
        return (W0 + (W1 - W0) * u) * 0.5

    blade = plate(L, w_back, w_edge, t, n_u=160, n_v=5, bend=lambda X, Y: np.full_like(X, 0.012))
    b.add(blade, "blade_cut", "metal", _colour(b, "metal"))
    # closed D handle in the plane of the blade (lying flat)
    hl, hw = b.u(0.10, 0.13), W0 * b.u(0.9, 1.2)
    mat = b.choice(["plastic", "wood"])
    tt = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    path = np.stack([-hl / 2 + hl / 2 * np.cos(tt), hw / 2 * np.sin(tt), np.full(40, 0.012)], 1)
    b.add(tube(path, b.u(0.008, 0.012), 0.011, 10, closed=True, squareness=3.0), "handle", mat, _colour(b, mat))


def _scissors_like(b, blade_len, handle_len, loops):
    mat = b.choice(["plastic", "plastic", "rubber"])
    c = _colour(b, mat)
    gap = b.u(0.004, 0.012)
    z = 0.006
    for side in (-1, 1):
        if loops:
            a, bb = handle_len * b.u(0.35, 0.45), b.u(0.012, 0.02)
            tt = np.linspace(0, 2 * np.pi, 32, endpoint=False)
            cx = -handle_len + a
            cy = side * (bb + gap)
            path = np.stack([cx + a * np.cos(tt), cy + bb * np.sin(tt), np.full(32, z)], 1)
            b.add(tube(path, 0.003, 0.004, 8, closed=True), "handle", mat, c)
        else:
            s = np.linspace(0, 1, 20)
            path = np.stack([-handle_len * (1 - s), side * (gap * 2 + 0.012 * (1 - s) ** 0.5), np.full(20, z)], 1)
            b.add(tube(path, 0.008, 0.007, 12, squareness=2.5), "handle", mat, c)
    b.add(tube(np.array([[0.0, 0, 0.0], [0.0, 0, 0.012]]), 0.005, 0.005, 10), "none", "metal", (0.5, 0.5, 0.52))
    W = b.u(0.006, 0.010) * (1.5 if not loops else 1.0)
    mc = _colour(b, "metal")
    for k, side in enumerate((-1, 1)):
        bl = plate(blade_len, lambda u: W * (1 - u ** 2) * 0.5 + 0.0005, lambda u: W * (1 - u ** 2) * 0.5 + 0.0005,
                   0.0015, n_u=30, n_v=5, bend=lambda X, Y, side=side: np.full_like(X, z + 0.001 * side))
        bl.V[:, 1] += side * 0.0015
        b.add(bl, "blade_cut", "metal", mc)


def _scissors(b):
    _scissors_like(b, b.dim("cut.length", 0.07, 0.11), b.dim("grasp.length", 0.07, 0.09), True)


def _shears(b):
    _scissors_like(b, b.dim("cut.length", 0.05, 0.08), b.dim("grasp.length", 0.12, 0.18), False)


def _spoon(b):
    mat = b.choice(["metal", "wood", "plastic"])
    c = _colour(b, mat)
    BL, BW = b.dim("scoop.length", 0.05, 0.075), b.dim("scoop.width", 0.035, 0.05)
    depth = b.u(0.008, 0.015) if mat == "metal" else b.u(0.010, 0.02)
    a = np.linspace(0, np.pi / 2, 12)
    r = 0.5 * np.sin(a) ** 0.8
    z = depth * (1 - np.cos(a))
    _lathe_shell(b, r, z, 0.04, ("scoop_head", "scoop_head"), (mat, mat), (c, c), 36, sx=BL, sy=BW,
                 thick_z=0.002)
    HL = b.u(0.12, 0.19)
    hw = b.dim("grasp.width", 0.006, 0.01)
    s = np.linspace(0, 1, 24)
    path = np.stack([-BL / 2 + 0.004 - HL * s, np.zeros(24), depth * (1 - s) + 0.003 * s], 1)
    b.add(tube(path, hw * (0.7 + 0.5 * s), b.u(0.002, 0.004) + 0.001 * s, 10, squareness=3.0), "handle", mat, c)


def _ladle(b):
    mat = b.choice(["metal", "plastic", "plastic"])
    c = _colour(b, mat)
    R, D = b.dim("contain.length", 0.04, 0.05), b.u(0.035, 0.055)
    a = np.linspace(0, np.pi / 2, 14)
    r = R * np.sin(a) ** 0.7
    z = D * (1 - np.cos(a))
    _lathe_shell(b, r, z, 0.002, ("contain_ladle", "contain_ladle"), (mat, mat), (c, c), 40)
    NL, HL = b.u(0.07, 0.11), b.u(0.12, 0.17)
    s = np.linspace(0, 1, 16)
    neck = np.stack([-R + 0.003 - NL * s, np.zeros(16), D - (D * 0.45) * s], 1)
    b.add(tube(neck, 0.005, 0.0025, 10, squareness=3.0), "none", mat, c)
    z0 = D * 0.55
    gm = b.choice([mat, "rubber", "plastic"])
    path = np.stack([-R - NL - HL * s, np.zeros(16), z0 * (1 - s) + 0.005 * s], 1)
    b.add(tube(path, b.dim("grasp.width", 0.008, 0.012), 0.005, 12, squareness=2.5), "handle", gm, _colour(b, gm))


def _scoop(b):
    mat = b.choice(["metal", "plastic"])
    c = _colour(b, mat)
    L, R = b.dim("scoop.length", 0.08, 0.13), b.dim("scoop.width", 0.03, 0.045)
    th = np.linspace(-np.pi * 0.55, np.pi * 0.55, 17)
    x = np.linspace(0, L, 14)
    taper = 1 - 0.25 * (x / L)
    P = np.stack([np.repeat(x[:, None], 17, 1), R * taper[:, None] * np.sin(th)[None],
                  R - R * taper[:, None] * np.cos(th)[None]], -1)
    P[..., 2] += (1 - taper[:, None]) * R
    b.add(grid(P), "scoop_head", mat, c)
    Pi = P.copy()
    Pi[..., 1:] = P[..., 1:] * 0.96 + np.array([0.0, R * 0.04])
    b.add(grid(Pi[:, ::-1]), "scoop_head", mat, c)
    # closed back wall (half disc)
    rr = np.linspace(0, 1, 5)
    back = np.stack([np.zeros((5, 17)), rr[:, None] * R * np.sin(th)[None], R - rr[:, None] * R * np.cos(th)[None]], -1)
    b.add(grid(back), "scoop_head", mat, c)
    HL = b.u(0.08, 0.14)
    _handle(b, -HL, 0.0, b.u(0.009, 0.013), z=R * 0.6, z1=R * 0.6, role="handle", material=b.choice([mat, "plastic", "wood"]))


def _flat_head(b, role, kind):
    """Turner / shovel / trowel heads: ``(length, material, height of the head's base above its lowest point)``."""
    if kind == "turner":
        L, W = b.dim("support.length", 0.08, 0.11), b.dim("support.width", 0.06, 0.09)
        mat = b.choice(["metal", "plastic", "wood"])
        slotted = b.rng.random() < 0.5 and mat != "wood"
        t = 0.006 if mat == "wood" else 0.002
        wl = lambda u: W / 2 * (0.55 + 0.45 * np.minimum(u * 2.5, 1))
        # flat (catalogue); a height range raises the neck end: the blade rests on its tip and rises
        lift = max(b.dim("support.height", t, t) - t, 0.0)
        bend = lambda X, Y: 0.004 * (X / L) ** 2 + lift * (1 - X / L) + t / 2
        mask = (lambda U, V: ~((np.abs(V) < 0.6) & (U > 0.3) & (U < 0.85) & (((V + 1) * 4) % 1 < 0.5))) if slotted else None
        m = plate(L, wl, wl, t, n_u=30, n_v=17, bend=bend, mask=mask)
        z0 = lift
    elif kind == "shovel":
        L, W = b.dim("support.length", 0.10, 0.14), b.dim("support.width", 0.08, 0.12)
        mat = b.choice(["metal", "plastic"])
        t = 0.003
        wl = lambda u: W / 2 * (0.8 + 0.2 * np.minimum(u * 4, 1)) * (1 - 0.2 * u ** 4)
        c = b.u(2.0, 5.0)
        m = plate(L, wl, wl, t, n_u=20, n_v=13, bend=lambda X, Y: c * Y ** 2 + 0.01 * (1 - X / L) + t)
        z0 = 0.0
    else:  # trowel: pointed, strongly curved
        L, W = b.dim("scoop.length", 0.11, 0.15), b.dim("scoop.width", 0.06, 0.085)
        mat = "metal"
        t = 0.002
        wl = lambda u: W / 2 * np.sin(np.pi * np.clip(0.15 + 0.85 * u, 0, 1) ** 0.8) * (1 - u ** 3) + 0.001
        c = b.u(6.0, 12.0)
        flat = c * (W / 2) ** 2 + t  # the height of the curved blade's edges when it lies flat
        lift = max(b.dim("scoop.height", flat, flat) - flat, 0.0)  # resting on its tip, rising towards the neck
        m = plate(L, wl, wl, t, n_u=24, n_v=13, bend=lambda X, Y: c * Y ** 2 + lift * (1 - X / L) + t)
        z0 = lift
    b.add(m, role, mat, _colour(b, mat))
    return L, mat, z0


def _with_neck_and_handle(b, head_role, kind):
    _, mat, z0 = _flat_head(b, head_role, kind)
    NL = b.u(0.03, 0.06) if mat != "wood" else 0.0
    HL = b.u(0.10, 0.16)
    hr = b.dim("grasp.width", 0.009, 0.014)
    rise = 0.01
    if NL > 0:
        s = np.linspace(0, 1, 10)
        neck = np.stack([0.005 - NL * s, np.zeros(10), 0.004 + z0 + (hr + rise - 0.004 - z0) * s ** 2], 1)
        b.add(tube(neck, 0.005, 0.003, 10, squareness=2.5), "none", "metal", _colour(b, "metal"))
    hm = b.choice(["wood", "plastic", "rubber"]) if mat != "wood" else "wood"
    _handle(b, -NL - HL, -NL, hr, z=hr, z1=hr + rise, role="handle", material=hm)


def _turner(b):
    _with_neck_and_handle(b, "support_turner", "turner")


def _shovel(b):
    _with_neck_and_handle(b, "support_shovel", "shovel")


def _trowel(b):
    _with_neck_and_handle(b, "scoop_head", "trowel")


BUILDERS = {
    "bowl": _bowl, "cup": _cup, "hammer": _hammer, "knife": _knife, "ladle": _ladle, "mallet": _mallet,
    "mug": _mug, "pot": _pot, "saw": _saw, "scissors": _scissors, "scoop": _scoop, "shears": _shears,
    "shovel": _shovel, "spoon": _spoon, "tenderizer": _tenderizer, "trowel": _trowel, "turner": _turner,
}


# --- non-tool objects (thesis section 4.4.1): afford nothing, labelled by material ---

def _sphere_profile(R, squash, n=14):
    a = np.linspace(0, np.pi, n)
    return R * np.sin(a), R * squash * (1 - np.cos(a))


def _apple(b):
    R = b.u(0.033, 0.045)
    r, z = _sphere_profile(R, b.u(0.85, 0.95))
    r = r * (1 + 0.06 * np.sin(np.linspace(0, np.pi, len(r))) ** 4)
    c = _jitter(b.rng, b.choice([(0.70, 0.08, 0.06), (0.45, 0.70, 0.15), (0.85, 0.70, 0.15), (0.60, 0.15, 0.10)]), 0.04)
    b.add(lathe(r, z, 32), "none", "food", c)
    top = z.max()
    b.add(tube(np.array([[0.0, 0.0, top - 0.004], [0.002, 0.0, top + 0.012]]), 0.0018, 0.0018, 6), "none", "food",
          (0.30, 0.20, 0.08))


def _orange(b):
    R = b.u(0.032, 0.042)
    r, z = _sphere_profile(R, b.u(0.92, 1.0))
    c = _jitter(b.rng, b.choice([(0.95, 0.50, 0.05), (0.98, 0.62, 0.10), (0.95, 0.85, 0.20)]), 0.03)
    b.add(lathe(r, z, 32), "none", "food", c, texture="dots")


def _banana(b):
    L, r0 = b.u(0.17, 0.22), b.u(0.015, 0.02)
    t = np.linspace(0, 1, 24)
    bend = b.u(0.03, 0.05)
    path = np.stack([L * (t - 0.5), bend * (1 - (2 * t - 1) ** 2), np.full(24, r0)], 1)
    rr = r0 * (0.35 + 0.65 * np.sin(np.pi * np.clip(t * 1.1 - 0.05, 0, 1)) ** 0.5)
    c = _jitter(b.rng, b.choice([(0.95, 0.85, 0.20), (0.85, 0.80, 0.25), (0.75, 0.80, 0.25)]), 0.03)
    b.add(tube(path, rr, rr * 0.9, 10, squareness=2.6), "none", "food", c)


def _box(b):
    """A food box lying on one of its large faces."""
    w, d, h = b.u(0.16, 0.26), b.u(0.10, 0.19), b.u(0.04, 0.075)
    b.add(box((w, d, h), (0.0, 0.0, h / 2)), "none", "paper", _colour(b, "plastic"), texture="plain")


def _notebook(b):
    w, d, h = b.u(0.18, 0.23), b.u(0.13, 0.17), b.u(0.006, 0.02)
    b.add(box((w, d, h), (0.0, 0.0, h / 2)), "none", "paper", _colour(b, b.choice(["plastic", "paper"])))


def _tape(b):
    """A roll of tape lying flat: a ring."""
    Ro, Ri, H = b.u(0.04, 0.055), b.u(0.018, 0.026), b.u(0.018, 0.05)
    r = np.array([Ri, Ro, Ro, Ri, Ri])
    z = np.array([0.0, 0.0, H, H, 0.0])
    c = _colour(b, "plastic") if b.rng.random() < 0.6 else _jitter(b.rng, (0.75, 0.72, 0.62), 0.03)
    b.add(lathe(r, z, 32), "none", "plastic", c)


def _marker(b):
    L, r = b.u(0.11, 0.145), b.u(0.007, 0.0105)
    body = np.stack([np.linspace(-L / 2, L / 2 - 0.03, 8), np.zeros(8), np.full(8, r)], 1)
    b.add(tube(body, r, r, 12), "none", "plastic", _jitter(b.rng, (0.9, 0.9, 0.88), 0.03))
    cap = np.stack([np.linspace(L / 2 - 0.032, L / 2, 4), np.zeros(4), np.full(4, r)], 1)
    b.add(tube(cap, r * 1.08, r * 1.08, 12), "none", "plastic", _colour(b, "plastic"))


def _sponge(b):
    w, d, h = b.u(0.085, 0.115), b.u(0.055, 0.075), b.u(0.02, 0.035)
    c = _jitter(b.rng, b.choice([(0.95, 0.85, 0.25), (0.90, 0.55, 0.30), (0.55, 0.75, 0.90), (0.95, 0.60, 0.70)]), 0.04)
    b.add(box((w, d, h), (0.0, 0.0, h / 2)), "none", "sponge", c)
    if b.rng.random() < 0.6:  # the scouring layer on top
        t = b.u(0.004, 0.008)
        b.add(box((w, d, t), (0.0, 0.0, h + t / 2)), "none", "sponge", _jitter(b.rng, (0.15, 0.45, 0.20), 0.04))


def _spray_bottle(b):
    """A cleaning spray bottle lying on its side."""
    L, R = b.u(0.15, 0.2), b.u(0.032, 0.042)
    s = np.linspace(0, 1, 12)
    path = np.stack([L * (s - 0.5), np.zeros(12), np.full(12, R)], 1)
    rr = R * (1 - 0.35 * np.clip((s - 0.8) / 0.2, 0, 1))
    b.add(tube(path, rr, rr * b.u(0.75, 1.0), 16, squareness=2.4), "none", "plastic", _colour(b, "plastic"))
    hx = b.u(0.035, 0.05)
    b.add(box((hx, 0.03, 0.045), (L / 2 + hx / 2, 0.0, R)), "none", "plastic", _colour(b, "plastic"))


def _cloth(b):
    """A dish cloth or towel lying on the board in soft folds."""
    W, D = b.u(0.2, 0.32), b.u(0.16, 0.26)
    x = np.linspace(-W / 2, W / 2, 22)
    y = np.linspace(-D / 2, D / 2, 18)
    X, Y = np.meshgrid(x, y, indexing="ij")
    Z = np.full_like(X, 0.002)
    for _ in range(3):  # folds: ridges of random direction and height
        a = b.u(0, np.pi)
        d = np.cos(a) * X + np.sin(a) * Y - b.u(-0.06, 0.06)
        Z += b.u(0.004, 0.02) * np.exp(-(d / b.u(0.01, 0.03)) ** 2)
    c = _jitter(b.rng, b.choice([(0.85, 0.85, 0.82), (0.70, 0.15, 0.15), (0.20, 0.35, 0.70), (0.90, 0.75, 0.40),
                                 (0.35, 0.60, 0.35)]), 0.04)
    b.add(grid(np.stack([X, Y, Z], -1)), "none", "fabric", c, texture="felt")


#: Non-tool object kind -> its builder: fruit (apple, orange, banana), food
#: boxes, office supplies (notebook, tape, marker), cleaning supplies
#: (sponge, spray bottle) and cloth, as in the extended dataset.
OBJECT_BUILDERS = {
    "apple": _apple, "banana": _banana, "box": _box, "cloth": _cloth, "marker": _marker, "notebook": _notebook,
    "orange": _orange, "sponge": _sponge, "spray_bottle": _spray_bottle, "tape": _tape,
}
