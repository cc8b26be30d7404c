"""Capture conditions beyond UMD's: cloth supports, the other lab's sensor, unregistered depth, close range."""

import json
from dataclasses import replace

import numpy as np
import pytest

from shmp.core.errors import ConfigError
from shmp.core.labels import label_id, material_id
from shmp.geometry import registration_offset
from shmp.synthetic.generator import (
    CLOSE_RANGE_SCALE,
    DataOptions,
    Preset,
    data_options,
    generate,
    intrinsics_for,
    render_tool_frame,
)
from shmp.synthetic.randomize import resolve_randomization
from shmp.synthetic.render import SCENE_PARTS, merge_thin_parts, rasterize_scene, render_scene
from shmp.synthetic.scenes import session_cloth, turntable_scene
from shmp.synthetic.seeding import rng_for
from shmp.synthetic.sensor import SENSORS, SensorModel, ripple, sensor_depth
from shmp.synthetic.support import FOLD_HEIGHT, PRESS_FALLOFF, PRESS_MARGIN, height_at
from shmp.synthetic.tools import build_tool

NONE = resolve_randomization("none")


# --- cloth supports ------------------------------------------------------------------------------

def test_cloth_has_folds_of_the_planted_height():
    kinds = set()
    for seed in range(12):
        c = session_cloth(seed, "knife_01")
        kinds.add(c.kind)
        assert 2 <= len(c.fold_heights) <= 5
        assert all(FOLD_HEIGHT[0] <= h <= FOLD_HEIGHT[1] for h in c.fold_heights)
        # the tallest ridge stands out of the cloth by its height, give or take the wrinkles (<= 3 mm)
        assert max(c.fold_heights) - 0.001 <= c.folds.max() <= max(c.fold_heights) + 0.0035
        assert c.folds.min() >= 0
        if c.kind == "box":
            top = c.base[len(c.x) // 2, len(c.y) // 2]
            assert 0.06 <= top <= 0.14 and c.base.min() < 0.003  # a plateau falling to the table
        else:
            assert np.ptp(c.base) < 0.008
    assert kinds == {"box", "table"}
    a, b = session_cloth(3, "mug_03"), session_cloth(3, "mug_03")
    np.testing.assert_array_equal(a.height, b.height)  # seeded
    assert not np.array_equal(a.height, session_cloth(4, "mug_03").height)


@pytest.mark.parametrize("tool", ["knife_01", "hammer_02", "mug_03", "ladle_01", "turner_01"])
def test_tool_rests_on_the_folded_cloth(tool):
    model = build_tool(tool, 0)
    for view in range(3):
        sc = turntable_scene(model, view, 3, 0, NONE, (), 1.0, "cloth")
        assert sc.board_pose is None and sc.support is not None
        pl, sup = sc.tools[0], sc.support
        V = model.mesh.V @ np.asarray(pl.R).T + pl.t            # world
        S = (V - sup.t) @ sup.R                                  # the support's frame
        gap = S[:, 2] - height_at(sup, S[:, :2])
        assert gap.min() > -1e-6                                 # nothing sinks into the cloth
        assert gap.min() < 1e-6                                  # and it touches it
        low = model.mesh.V[:, 2] <= model.mesh.V[:, 2].min() + 0.002
        assert np.percentile(gap[low], 95) < 0.004               # its lowest points lie on the cloth
        # the folds are pressed under the tool only: elsewhere they keep their height
        far = np.ones(sup.folds.shape, bool)
        X, Y = np.meshgrid(sup.x, sup.y, indexing="ij")
        for x, y in S[::7, :2]:
            far &= np.hypot(X - x, Y - y) > PRESS_MARGIN + PRESS_FALLOFF + 0.01
        fresh = session_cloth(0, tool)
        np.testing.assert_allclose(sup.folds[far], fresh.folds[far])


def test_cloth_frame_labels_the_cloth_fabric_and_nothing():
    f = render_tool_frame("mug_03", 0, 3, 0, (160, 120), randomize="none", support="cloth")
    g = render_tool_frame("mug_03", 0, 3, 0, (160, 120), randomize="none")
    assert f.labels.any() and not np.array_equal(f.rgb, g.rgb)
    fabric = (f.materials == material_id("fabric")) & (f.labels == 0)
    assert fabric.mean() > 0.2                                   # the cloth under the tool
    assert not (g.materials[g.labels == 0] == material_id("fabric")).any()
    with pytest.raises(ConfigError, match="support"):
        render_tool_frame("mug_03", 0, 3, 0, (80, 60), support="carpet")


# --- the other lab's sensor ---------------------------------------------------------------------

def test_ripple_has_the_planted_amplitude_and_period():
    r = ripple((240, 320), np.random.default_rng(0), 0.002, 40.0)
    assert abs(r.std() - 0.002) < 0.0003
    # on a flat surface through the sensor: the depth's deviation is the ripple's (plus quantisation)
    H, W = 240, 320
    z = np.full((H, W), 0.4, np.float32)
    ones = np.ones((H, W), np.float32)
    zeros = np.zeros((H, W), np.uint8)
    model = SensorModel(z_min=0.2, ripple_amplitude=0.002, ripple_period=80.0, dropout=1e-9, edge_jitter=0.0)
    fx = 570.3 * W / 640  # the period is 80 px at 640x480, so 40 px here
    d = sensor_depth(z, ones, ones, np.zeros((H, W), np.float32), zeros, fx, np.random.default_rng(1), model)
    assert np.isfinite(d).mean() > 0.99
    dev = np.nan_to_num(d - np.nanmean(d))
    assert 0.0017 < dev.std() < 0.0024
    F = np.abs(np.fft.rfft2(dev)) ** 2
    fy, fxs = np.meshgrid(np.fft.fftfreq(H), np.fft.rfftfreq(W), indexing="ij")
    F[0, 0] = 0
    k = np.unravel_index(np.argmax(F), F.shape)
    assert abs(1 / np.hypot(fy[k], fxs[k]) - 40.0) < 4.0        # the planted wavelength
    flat = sensor_depth(z, ones, ones, np.zeros((H, W), np.float32), zeros, fx, np.random.default_rng(1),
                        replace(model, ripple_amplitude=0.0))
    assert np.nanstd(flat) < 0.0005                              # without it: quantisation and noise only


def test_thin_blade_merges_into_the_cloth_and_the_handle_stays():
    model = build_tool("knife_01", 0)
    sc = turntable_scene(model, 0, 3, 0, NONE, (), CLOSE_RANGE_SCALE, "cloth")
    size = (320, 240)
    k = intrinsics_for(size)
    zbuf, _, pbuf = rasterize_scene(sc, k, size)
    labels = render_scene(sc, k, size, rng_for(0, "t"), SensorModel(z_min=0.2)).labels
    on_tool = (pbuf >= len(SCENE_PARTS)) & (pbuf < len(SCENE_PARTS) + len(model.parts))
    zbg, _, _ = rasterize_scene(replace(sc, tools=[]), k, size)
    merged = merge_thin_parts(sc, k, size, zbuf, on_tool, 0.01)
    blade = on_tool & (labels == label_id("cut"))
    handle = on_tool & (labels == label_id("grasp"))
    assert blade.sum() > 50 and handle.sum() > 50
    assert (zbg[blade] - zbuf[blade]).max() < 0.01               # the blade is thin ...
    np.testing.assert_array_equal(merged[blade], zbg[blade])     # ... and missing: the cloth's depth
    bump = zbg[handle] - merged[handle]
    assert np.median(bump) > 0.01                                # the handle stays a bump
    np.testing.assert_array_equal(merged[~on_tool], zbuf[~on_tool])
    # through the whole frame: the other sensor's depth on the blade lies on the cloth, the Kinect's above it
    other = replace(SENSORS["other"], ripple_amplitude=0.0)
    d_other = render_scene(sc, k, size, rng_for(0, "t"), other).depth
    d_plain = render_scene(sc, k, size, rng_for(0, "t"), replace(other, thin_parts=0.0)).depth
    gap_other = np.nanmedian(zbg[blade] - d_other[blade])
    gap_plain = np.nanmedian(zbg[blade] - d_plain[blade])
    assert abs(gap_other) < 0.0008 and gap_plain > gap_other + 0.001


def test_other_sensor_is_close_range():
    f = render_tool_frame("mug_03", 0, 3, 0, (160, 120), sensor="other", randomize="none")
    g = render_tool_frame("mug_03", 0, 3, 0, (160, 120), randomize="none")
    assert np.nanmedian(f.depth) < 0.7 * np.nanmedian(g.depth)
    assert np.nanmedian(f.depth) < 0.6
    # a flat knife on the board: the aim point's depth scales with the camera's distance
    near = render_tool_frame("knife_01", 0, 3, 0, (160, 120), randomize="none", distance_scale=0.75)
    far = render_tool_frame("knife_01", 0, 3, 0, (160, 120), randomize="none")
    ratio = np.nanmedian(near.depth[55:65, 75:85]) / np.nanmedian(far.depth[55:65, 75:85])
    assert abs(ratio - 0.75) < 0.03


# --- depth not registered to colour ---------------------------------------------------------------

@pytest.mark.parametrize("tool", ["mug_03", "hammer_02", "bowl_01"])
def test_unregistered_depth_is_detected(tool):
    reg = render_tool_frame(tool, 0, 3, 0, (320, 240))
    sensor = data_options(depth_offset=0.025).sensor_model()
    assert sensor.unregistered and not SensorModel().unregistered
    unreg = render_tool_frame(tool, 0, 3, 0, (320, 240), sensor=sensor)
    np.testing.assert_array_equal(reg.rgb, unreg.rgb)            # the colour and labels stay put
    np.testing.assert_array_equal(reg.labels, unreg.labels)
    (_, dx0), gain0 = registration_offset(reg.rgb, reg.depth)
    (_, dx1), gain1 = registration_offset(unreg.rgb, unreg.depth)
    assert gain0 < 1.5
    assert gain1 >= 1.5 and abs(dx1) >= 5                         # 285 px * 2.5 cm / 0.7 m: about 10 px


# --- options, manifest, bytes -----------------------------------------------------------------------

SMALL = Preset("tiny", (80, 60), 1, ("knife_01", "mug_03"), 1, 1)


def test_default_options_keep_the_default_bytes(tmp_path, tree_digest):
    a = generate(SMALL, tmp_path / "a", seed=0, progress=False)
    b = generate(SMALL, tmp_path / "b", seed=0, progress=False,
                 options=data_options(support="board", distance_scale=0.0, depth_offset=0.0))
    assert tree_digest(a) == tree_digest(b)
    assert "data_options" not in (a / "manifest.json").read_text()
    f = render_tool_frame("mug_03", 0, 3, 0, (80, 60))
    g = render_tool_frame("mug_03", 0, 3, 0, (80, 60), support="board", distance_scale=1.0)
    np.testing.assert_array_equal(f.rgb, g.rgb)
    np.testing.assert_array_equal(f.depth, g.depth)
    # the options of version 2.2.0 write the manifest they wrote (no key of the later options)
    assert set(data_options(extended=True).manifest()) == {"materials", "objects", "sensor", "material_noise"}


def test_capture_options_recorded_and_same_seed_same_bytes(tmp_path, tree_digest):
    opts = data_options(sensor="other", support="cloth", depth_offset=0.025)
    a = generate(SMALL, tmp_path / "a", seed=2, progress=False, options=opts)
    b = generate(SMALL, tmp_path / "b", seed=2, progress=False, options=opts)
    assert tree_digest(a) == tree_digest(b)
    m = json.loads((a / "manifest.json").read_text())["data_options"]
    assert m["support"] == "cloth" and m["sensor"] == "other" and m["depth_offset"] == 0.025
    assert "distance_scale" not in m
    c = generate(SMALL, tmp_path / "c", seed=2, progress=False, options=data_options(support="cloth"))
    assert tree_digest(c) != tree_digest(a)
    assert DataOptions(support="cloth").camera_scale() == 1.0
    assert DataOptions(sensor="other").camera_scale() == CLOSE_RANGE_SCALE
    assert DataOptions(distance_scale=0.7).camera_scale() == 0.7


@pytest.mark.parametrize("kw", [dict(support="carpet"), dict(distance_scale=-1.0), dict(depth_offset=0.5),
                                dict(sensor="lidar")])
def test_bad_capture_options_refused(kw):
    with pytest.raises(ConfigError):
        data_options(**kw)
