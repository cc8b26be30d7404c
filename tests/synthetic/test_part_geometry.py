"""Tests of the part-geometry statistic of the synthetic-data calibration (calibration.part_geometry)."""

from __future__ import annotations

import numpy as np
import pytest

from shmp.geometry.depth import backproject
from shmp.io import Intrinsics
from shmp.io.frame import Frame, FrameId
from shmp.synthetic.qa.parts import (
    board_plane,
    part_geometry,
    part_rows,
    part_table,
)


def _rotation(tilt_deg, yaw_deg):
    """World -> camera: a camera looking down at the board (world z up), tilted by ``tilt_deg`` from vertical."""
    t, y = np.radians(tilt_deg), np.radians(yaw_deg)
    # camera looking straight down: x_cam = x, y_cam = -y, z_cam = -z
    down = np.diag([1.0, -1.0, -1.0])
    rx = np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return rx @ down @ rz


def _boxes_frame(boxes, tilt=0.0, yaw=0.0, dist=0.7, size=(320, 240), f=570.3):
    """Ray-cast the tops of boxes lying on the board z = 0; label each box's top face.

    ``boxes``: ``(label, x0, x1, y0, y1, height)`` in metres, world frame. Side walls are not
    drawn (their pixels see the board), so a box is its top face at its height.
    """
    W, H = size
    K = Intrinsics(f, f, (W - 1) / 2.0, (H - 1) / 2.0)
    R = _rotation(tilt, yaw)
    # camera centre: ``dist`` along the optical axis from the world origin
    axis_w = R.T @ np.array([0.0, 0.0, 1.0])
    C = -dist * axis_w
    vv, uu = np.mgrid[:H, :W]
    r_cam = np.stack([(uu - K.cx) / f, (vv - K.cy) / f, np.ones((H, W))], -1)
    r_w = r_cam @ R  # R^T r for each pixel
    depth = -C[2] / r_w[..., 2]  # the board; r_cam z = 1 so the ray parameter is the depth
    labels = np.zeros((H, W), np.uint8)
    for lab, x0, x1, y0, y1, h in sorted(boxes, key=lambda b: b[5]):
        t = (h - C[2]) / r_w[..., 2]
        P = C + t[..., None] * r_w
        hit = (P[..., 0] >= x0) & (P[..., 0] <= x1) & (P[..., 1] >= y0) & (P[..., 1] <= y1) & (t < depth)
        depth = np.where(hit, t, depth)
        labels[hit] = lab
    rgb = np.zeros((H, W, 3), np.uint8)
    return Frame(rgb, depth.astype(np.float32), K, labels, None, FrameId("knife_01", 1))


@pytest.mark.parametrize("tilt,yaw", [(0.0, 0.0), (35.0, 20.0)])
def test_part_geometry_of_boxes_matches_their_size(tilt, yaw):
    # a 12 x 2.4 cm handle, 2 cm high, and an 8 x 4 cm blade, 5 mm high, beside it
    boxes = [(1, -0.10, 0.02, -0.012, 0.012, 0.02), (2, 0.03, 0.11, -0.02, 0.02, 0.005)]
    rows = {r["label"]: r for r in part_geometry(_boxes_frame(boxes, tilt, yaw))}
    assert set(rows) == {1, 2}
    g, c = rows[1], rows[2]
    assert g["affordance"] == "grasp" and c["affordance"] == "cut"
    # 1 px is about 1.2 mm at 0.7 m: extents within 2.5 mm, heights within 0.5 mm, areas within 6 %
    assert g["length_cm"] == pytest.approx(12.0, abs=0.25) and g["width_cm"] == pytest.approx(2.4, abs=0.25)
    assert c["length_cm"] == pytest.approx(8.0, abs=0.25) and c["width_cm"] == pytest.approx(4.0, abs=0.25)
    assert g["height_mm"] == pytest.approx(20.0, abs=0.5) and c["height_mm"] == pytest.approx(5.0, abs=0.5)
    assert g["area_cm2"] == pytest.approx(12.0 * 2.4, rel=0.06)
    assert c["area_cm2"] == pytest.approx(8.0 * 4.0, rel=0.06)
    assert c["length_to_grasp"] == pytest.approx(c["length_cm"] / g["length_cm"])
    assert c["area_to_grasp"] == pytest.approx(32.0 / 28.8, rel=0.08)
    assert g["length_to_grasp"] == 1.0


def test_board_plane_recovers_a_tilted_board():
    fr = _boxes_frame([(1, -0.05, 0.05, -0.02, 0.02, 0.01)], tilt=40.0, yaw=10.0)
    n, d = board_plane(backproject(fr.depth, fr.intrinsics).astype(np.float64), fr.labels)
    R = _rotation(40.0, 10.0)
    up_cam = R @ np.array([0.0, 0.0, 1.0])  # world up in the camera frame
    assert np.allclose(n, up_cam, atol=1e-6)
    # the world origin lies on the board, 0.7 m along the optical axis
    assert n @ np.array([0.0, 0.0, 0.7]) + d == pytest.approx(0.0, abs=1e-6)


def test_part_geometry_ignores_missing_depth_in_extents_but_keeps_area():
    fr = _boxes_frame([(1, -0.06, 0.06, -0.015, 0.015, 0.004)])
    full = part_geometry(fr)[0]
    v, u = np.nonzero(fr.labels == 1)
    holes = (u - u.min()) % 3 == 0  # a third of the columns without depth
    fr.depth[v[holes], u[holes]] = np.nan
    cut = part_geometry(fr)[0]
    assert cut["length_cm"] == pytest.approx(full["length_cm"], abs=0.3)
    # holes take the board's depth, 4 mm further: their pixels cover (0.7 / 0.696)^2 more area
    assert cut["area_cm2"] == pytest.approx(full["area_cm2"], rel=0.01)


def test_no_labels_or_no_board_give_no_rows():
    fr = _boxes_frame([(1, -0.06, 0.06, -0.015, 0.015, 0.004)])
    fr.labels[:] = 0
    assert part_geometry(fr) == []
    fr = _boxes_frame([(1, -0.06, 0.06, -0.015, 0.015, 0.004)])
    fr.depth[fr.labels == 0] = np.nan
    assert part_geometry(fr) == []


def test_part_table_compares_medians_per_category():
    a = _boxes_frame([(1, -0.10, 0.02, -0.012, 0.012, 0.02), (2, 0.03, 0.11, -0.02, 0.02, 0.005)])
    b = _boxes_frame([(1, -0.10, 0.02, -0.012, 0.012, 0.02), (2, 0.03, 0.19, -0.02, 0.02, 0.005)])
    real, gen = part_rows([a]), part_rows([b, b])
    assert {r["category"] for r in real} == {"knife"}
    table = part_table(real, gen, keys=("length_cm",))
    lines = table.splitlines()
    cut = next(ln for ln in lines if "| cut |" in ln)
    rc = next(r["length_cm"] for r in real if r["label"] == 2)
    gc = next(r["length_cm"] for r in gen if r["label"] == 2)
    assert rc == pytest.approx(8.0, abs=0.25) and gc == pytest.approx(16.0, abs=0.25)
    assert "| 1 / 2 |" in cut and f"{rc:.1f} / {gc:.1f}" in cut and f"{gc / rc - 1:+.0%}" in cut
