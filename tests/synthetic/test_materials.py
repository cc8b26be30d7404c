"""Chapter 4's synthetic data: material labels, material-aware and time-of-flight depth, non-tool objects."""


import cv2
import numpy as np
import pytest

from shmp.core.errors import FrameError
from shmp.core.labels import MATERIAL_NAMES, label_id, material_id
from shmp.io.dataset import UMDDataset
from shmp.io.frame import Frame, Intrinsics
from shmp.io.umd import read_frame, read_material_png, write_frame
from shmp.synthetic.builders import OBJECT_BUILDERS
from shmp.synthetic.catalog import MATERIALS, OBJECT_KINDS, object_names
from shmp.synthetic.generator import DataOptions, Preset, data_options, generate, render_tool_frame
from shmp.synthetic.scenes import turntable_companions
from shmp.synthetic.sensor import SENSORS, SensorModel, sensor_depth
from shmp.synthetic.tools import build_tool

SIZE = (160, 120)


def test_material_table():
    assert MATERIAL_NAMES[0] == "none"
    assert set(MATERIAL_NAMES[1:]) == {"ceramic", "fabric", "food", "metal", "paper", "plastic", "rubber", "sponge",
                                       "wood"}
    assert all(m.label in MATERIAL_NAMES for m in MATERIALS.values())
    assert tuple(sorted(OBJECT_BUILDERS)) == OBJECT_KINDS


def test_material_ids_on_known_parts():
    model = build_tool("knife_01")
    blade = next(p for p in model.parts if p.role == "blade_knife")
    handle = next(p for p in model.parts if p.role == "handle")
    f = render_tool_frame("knife_01", 0, 2, size=SIZE, randomize="none")
    assert f.materials is not None and f.materials.shape == f.depth.shape
    cut, grasp = f.labels == label_id("cut"), f.labels == label_id("grasp")
    assert cut.sum() > 20 and grasp.sum() > 20
    assert blade.material_id == material_id("metal")
    assert np.all(f.materials[cut] == blade.material_id)
    assert np.all(f.materials[grasp] == handle.material_id)
    # the board, table and wall are material 0: every labelled-0 pixel that is not the tool's bolster
    tool_parts = np.isin(f.materials, [p.material_id for p in model.parts])
    assert np.all(f.materials[~tool_parts] == 0)


def _planted(material_left: str, material_right: str, model: SensorModel, seed=0):
    """A flat surface 0.8 m away facing the camera: left half one material, right half another."""
    H, W = 120, 160
    z = np.full((H, W), 0.8, np.float32)
    mat = np.full((H, W), material_id(material_left), np.uint8)
    mat[:, W // 2:] = material_id(material_right)
    ones = np.ones_like(z)
    d = sensor_depth(z, ones, ones * 0.5, np.zeros_like(z), mat, 570.3, np.random.default_rng(seed), model)
    return d[:, 8:W // 2 - 8], d[:, W // 2 + 8:-8]


def test_metal_loses_more_depth_than_plastic_at_equal_pose():
    metal, plastic = _planted("metal", "plastic", SensorModel(dropout=1e-9, shadow_fill=0.0))
    holes_metal, holes_plastic = np.isnan(metal).mean(), np.isnan(plastic).mean()
    assert holes_metal > 0.005 and holes_plastic < 0.001, (holes_metal, holes_plastic)


def test_material_noise_makes_metal_noisier():
    model = SensorModel(dropout=1e-9, shadow_fill=0.0, material_holes=0.0, material_noise=1.0)
    metal, plastic = _planted("metal", "plastic", model)
    assert np.nanstd(metal) > 1.5 * np.nanstd(plastic)
    # off (the Kinect default): the same noise on both
    metal0, plastic0 = _planted("metal", "plastic", SensorModel(dropout=1e-9, shadow_fill=0.0, material_holes=0.0))
    assert 0.7 < np.nanstd(metal0) / np.nanstd(plastic0) < 1.4


def test_tof_never_reads_below_its_minimum_range():
    H, W = 60, 200
    z = np.tile(np.linspace(0.1, 1.6, W, dtype=np.float32), (H, 1))
    ones = np.ones_like(z)
    mat = np.full((H, W), material_id("plastic"), np.uint8)
    d = sensor_depth(z, ones, ones * 0.6, np.zeros_like(z), mat, 570.3, np.random.default_rng(0), SENSORS["tof"])
    ok = np.isfinite(d)
    assert ok.mean() > 0.5
    assert d[ok].min() >= 0.3 and d[ok].max() <= 1.2
    assert not ok[:, z[0] < 0.28].any()
    f = render_tool_frame("mug_03", 0, 2, size=SIZE, sensor="tof", randomize="none")
    assert np.nanmin(f.depth) >= 0.3
    kin = render_tool_frame("mug_03", 0, 2, size=SIZE, randomize="none")
    mug = f.labels > 0
    assert np.nanmedian(f.depth[mug]) < 0.75 * np.nanmedian(kin.depth[kin.labels > 0])  # the camera is nearer


def test_non_tool_objects_afford_nothing_but_carry_a_material():
    for name in ("apple_01", "cloth_01", "sponge_01"):
        f = render_tool_frame(name, 0, 2, size=SIZE, randomize="none")
        assert not f.labels.any() and not f.ranks.any()
        want = material_id(MATERIALS[build_tool(name).parts[0].material].label)
        assert (f.materials == want).sum() > 30, name
    assert len(object_names()) == 3 * len(OBJECT_KINDS)
    # beside tools: a tool with a companion shows the object's material, with affordance 0 on it
    tool = next(t for t in ("mug_03", "spoon_01", "bowl_01", "hammer_02") if turntable_companions(t))
    other = build_tool(turntable_companions(tool)[0])
    f = render_tool_frame(tool, 0, 2, size=SIZE, randomize="none", companions=True)
    on_other = f.materials == other.parts[0].material_id
    mine = {p.material_id for p in build_tool(tool).parts}
    if other.parts[0].material_id not in mine:
        assert on_other.sum() > 20
        assert not f.labels[on_other].any()


def test_material_file_round_trip_and_absent(tmp_path):
    f = render_tool_frame("knife_01", 0, 2, size=SIZE, randomize="none")
    paths = write_frame(f, tmp_path)
    assert paths["material"].name.endswith("_material.png")
    g = read_frame(paths["rgb"])
    np.testing.assert_array_equal(g.materials, f.materials)
    paths["material"].unlink()
    assert read_frame(paths["rgb"]).materials is None
    assert read_frame(paths["rgb"], load_labels=False).materials is None


@pytest.mark.parametrize("kind", ["ids", "shape", "channels", "garbage"])
def test_damaged_material_file_is_refused_with_its_name(tmp_path, kind):
    f = render_tool_frame("knife_01", 0, 2, size=SIZE, randomize="none")
    paths = write_frame(f, tmp_path)
    m = f.materials.copy()
    if kind == "ids":
        m[0, 0] = len(MATERIAL_NAMES)
    elif kind == "shape":
        m = m[:-4]
    elif kind == "channels":
        m = np.dstack([m, m, m])
    if kind == "garbage":
        paths["material"].write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 40)
    else:
        paths["material"].write_bytes(cv2.imencode(".png", m)[1].tobytes())
    with pytest.raises(FrameError, match="_material.png"):
        read_frame(paths["rgb"])
    with pytest.raises(FrameError):
        read_material_png(paths["material"], f.depth.shape)


def test_frame_validates_materials():
    rgb = np.zeros((4, 5, 3), np.uint8)
    depth = np.ones((4, 5), np.float32)
    k = Intrinsics.primesense(5, 4)
    Frame(rgb, depth, k, materials=np.zeros((4, 5), np.uint8))
    with pytest.raises(FrameError, match="material"):
        Frame(rgb, depth, k, materials=np.full((4, 5), 10, np.uint8))
    with pytest.raises(FrameError, match="material"):
        Frame(rgb, depth, k, materials=np.zeros((4, 4), np.uint8))


SMALL = Preset("tiny", (80, 60), 1, ("knife_01", "mug_03"), 1, 1)


def test_extended_generation_same_seed_same_bytes(tmp_path, tree_digest):
    opts = data_options(extended=True)
    a = generate(SMALL, tmp_path / "a", seed=3, progress=False, options=opts)
    b = generate(SMALL, tmp_path / "b", seed=3, progress=False, options=opts)
    assert tree_digest(a) == tree_digest(b)
    ds = UMDDataset(a)
    assert {"apple_01", "cloth_01", "knife_01"} <= set(ds.tools)
    apple = ds.load(next(r for r in ds.records if r.tool == "apple_01"))
    assert apple.materials is not None and not apple.labels.any()
    assert (apple.materials == material_id("food")).any()


def test_default_generation_writes_no_material_file(tmp_path, tree_digest):
    a = generate(SMALL, tmp_path / "a", seed=0, progress=False)
    b = generate(SMALL, tmp_path / "b", seed=0, progress=False, options=DataOptions())
    assert tree_digest(a) == tree_digest(b)
    assert not list(a.rglob("*_material.png"))
    assert "data_options" not in (a / "manifest.json").read_text()
    ds = UMDDataset(a)
    assert ds.load(ds.records[0]).materials is None
