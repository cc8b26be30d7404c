"""Tests of the synthetic RGB-D tool dataset (shmp.synthetic)."""

from __future__ import annotations

import glob
import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from shmp.core.errors import ConfigError, DataError
from shmp.core.labels import BACKGROUND, N_AFFORDANCES, NOT_APPLICABLE_RANK, label_id
from shmp.io import Intrinsics, UMDDataset, category_of, read_frame
from shmp.resources import UMD_META
from shmp.synthetic import (
    GENERATOR_VERSION,
    RANDOMIZATION_LEVELS,
    Preset,
    SensorModel,
    frame_sensor,
    generate,
    plan,
    render_tool_frame,
    sample_frame,
)
from shmp.synthetic import _kernels as K
from shmp.synthetic.qa.calibration import (
    alignment_statistics,
    depth_statistics,
    flat_noise_mm,
    generated_statistics,
    object_crop,
    real_statistics,
    sharpness,
    summarise,
)
from shmp.synthetic.randomize import kelvin_rgb, pattern_row, randomize_scene, randomize_sensor, resolve_randomization
from shmp.synthetic.render import SCENE_PARTS, rasterize_scene
from shmp.synthetic.scenes import turntable_scene
from shmp.synthetic.sensor import (
    colour_blur,
    depth_from_disparity,
    disparity_step,
    fatten_edges,
    primesense_depth,
    register_shift,
    warp_edges,
)
from shmp.synthetic.tools import ROLE_RANKS, build_tool, categories, category_affordances, role_label_ranks, tool_names

META = UMD_META


def _meta_rows(name):
    return [ln.split() for ln in META.joinpath(name).read_text().splitlines() if ln.strip()]


def _hashes(root: Path, pattern="**/*"):
    out = {}
    for p in sorted(root.glob(pattern)):
        if p.is_file() and p.suffix in (".jpg", ".png", ".mat", ".txt", ".json") and "sheet" not in p.name \
                and p.name != "comparison.png":
            out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


# --- catalogue --------------------------------------------------------------------

def test_tool_names_and_categories_match_the_meta_files():
    rows = _meta_rows("tool_categories.txt")
    assert tool_names() == tuple(r[1] for r in rows)
    assert len(tool_names()) == 105
    cats = sorted({category_of(r[1]) for r in rows})
    assert list(categories()) == cats and len(cats) == 17
    # tool_type.txt rows are in alphabetical category order, 0-padded
    tt = _meta_rows("tool_type.txt")
    for cat, row in zip(cats, tt):
        assert category_affordances()[cat] == tuple(int(x) for x in row if int(x))


def test_role_ranks_label_is_the_rank_one_affordance():
    for role, spec in ROLE_RANKS.items():
        lab, ranks = role_label_ranks(role)
        assert ranks.shape == (N_AFFORDANCES,)
        if not spec:
            assert lab == BACKGROUND and not ranks.any()
            continue
        assert lab == int(np.argmin(ranks)) + 1
        assert ranks[lab - 1] == 1
        for k in range(N_AFFORDANCES):
            name_rank = {label_id(n): r for n, r in spec.items()}
            assert ranks[k] == name_rank.get(k + 1, NOT_APPLICABLE_RANK)


def test_every_tool_model_carries_exactly_its_category_affordances():
    for cat in categories():
        seen = set()
        for t in [n for n in tool_names() if category_of(n) == cat]:
            m = build_tool(t, 0)
            labels = {p.label for p in m.parts} - {0}
            assert labels <= set(category_affordances()[cat]), t
            seen |= labels
            assert m.mesh.V[:, 2].min() == pytest.approx(0.0, abs=1e-12)  # rests on the board
            assert m.mesh.F.max() < len(m.mesh.V) and m.mesh.P.max() < len(m.parts)
        assert seen == set(category_affordances()[cat]), cat


def test_instances_vary_and_sizes_fit_real_tools():
    knives = [build_tool(f"knife_{i:02d}", 0) for i in range(1, 13)]
    lengths = [np.ptp(k.mesh.V[:, 0]) for k in knives]
    assert len(set(np.round(lengths, 4))) == 12          # no two identical
    assert 0.15 < min(lengths) and max(lengths) < 0.42   # paring .. bread knife incl. handle
    mugs = [build_tool(f"mug_{i:02d}", 0) for i in range(1, 21)]
    heights = [m.mesh.V[:, 2].max() for m in mugs]
    assert 0.08 <= min(heights) and max(heights) <= 0.125
    with pytest.raises(ConfigError):
        build_tool("spatula_01")


# --- kernels against their numpy twins ------------------------------------------

def _random_triangles(rng, n=30):
    V = np.c_[rng.uniform(-0.3, 0.3, (3 * n, 2)), rng.uniform(0.5, 1.5, 3 * n)]
    A = rng.standard_normal((3 * n, 4)).astype(np.float32)
    F = np.arange(3 * n, dtype=np.int32).reshape(n, 3)
    P = np.arange(n, dtype=np.int32)
    return V, A, F, P


def test_rasterize_matches_numpy_twin():
    rng = np.random.default_rng(1)
    V, A, F, P = _random_triangles(rng)
    H, W = 30, 40
    bufs = []
    for fn in (K.rasterize, K.rasterize_np):
        z = np.full((H, W), np.inf, np.float32)
        a = np.zeros((H, W, 4), np.float32)
        p = np.full((H, W), -1, np.int32)
        fn(V, A, F, P, 40.0, 40.0, 19.5, 14.5, 0.05, z, a, p)
        bufs.append((z, a, p))
    (z1, a1, p1), (z2, a2, p2) = bufs
    assert (p1 >= 0).sum() > 100
    same = p1 == p2
    assert same.mean() > 0.995  # ties on shared edges may go either way
    np.testing.assert_allclose(z1[same & (p1 >= 0)], z2[same & (p1 >= 0)], rtol=1e-5)
    np.testing.assert_allclose(a1[same & (p1 >= 0)], a2[same & (p1 >= 0)], rtol=1e-3, atol=1e-4)


def test_rasterize_plane_is_exact():
    # a square at z = 0.8 spanning x, y in [-0.1, 0.1] projects to |u - cx| <= f 0.1 / 0.8
    V = np.array([[-0.1, -0.1, 0.8], [0.1, -0.1, 0.8], [0.1, 0.1, 0.8], [-0.1, 0.1, 0.8]])
    F = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    A = V[:, :2].astype(np.float32)
    z = np.full((60, 80), np.inf, np.float32)
    a = np.zeros((60, 80, 2), np.float32)
    p = np.full((60, 80), -1, np.int32)
    K.rasterize(V, A, F, np.zeros(2, np.int32), 100.0, 100.0, 39.5, 29.5, 0.05, z, a, p)
    u = np.arange(80) - 39.5
    v = np.arange(60) - 29.5
    inside = (np.abs(u)[None, :] <= 12.5) & (np.abs(v)[:, None] <= 12.5)
    np.testing.assert_array_equal(p >= 0, inside)
    np.testing.assert_allclose(z[inside], 0.8, rtol=1e-6)
    # perspective-correct attributes: x = (u - cx) z / f
    np.testing.assert_allclose(a[inside][:, 0], (u[None, :] * 0.8 / 100.0 * np.ones((60, 1)))[inside], atol=1e-5)


def test_projector_shadow_matches_twin_and_band_width():
    rng = np.random.default_rng(2)
    d = rng.uniform(0.6, 1.2, (20, 50)).astype(np.float32)
    d[3:7, 10:30] = 0.5
    d[0, :5] = np.inf
    np.testing.assert_array_equal(K.projector_shadow(d, 40.0, 0.5), K.projector_shadow_np(d, 40.0, 0.5))
    # a box at 0.7 m in front of a wall at 1.0 m: the band left of it is fb (1/0.7 - 1/1) px wide
    d = np.full((5, 120), 1.0, np.float32)
    d[:, 60:90] = 0.7
    s = K.projector_shadow(d, 42.77, 0.0)
    width = 42.77 * (1 / 0.7 - 1.0)
    assert not s[:, 60:].any()
    assert abs(s[0].sum() - width) <= 1.0
    assert s[0, 60 - int(width) + 1:60].all()


@pytest.mark.parametrize("coloured", [False, True])
def test_shade_matches_numpy_twin(coloured):
    rng = np.random.default_rng(3)
    H, W = 12, 16
    z = rng.uniform(0.5, 1.0, (H, W)).astype(np.float32)
    a = rng.standard_normal((H, W, 6)).astype(np.float32) * 0.1
    p = rng.integers(-1, 6, (H, W)).astype(np.int32)
    alb = rng.uniform(0, 1, (6, 3)).astype(np.float32)
    ks = np.array([0.0, 0.5, 0.02, 0.9, 0.3, 0.25], np.float32)
    sh = np.array([4, 30, 5, 60, 10, 20], np.float32)
    tex = np.array([0, 1, 5, 3, 7, 0], np.int32)
    pat = np.zeros((6, 9), np.float32)
    if coloured:  # procedural patterns on four parts (grain, noise, stripes, stripes)
        for i, kind in ((0, K.PATTERN_GRAIN), (1, K.PATTERN_NOISE), (4, K.PATTERN_STRIPES), (5, K.PATTERN_STRIPES)):
            pat[i] = pattern_row(kind, rng.uniform(10, 80), rng.uniform(0.2, 0.9), rng.normal(size=3),
                                 rng.uniform(0, 1, 3))
    ph = np.arange(6) * 1.7
    L = np.array([[0.3, -1.0, 0.2], [-0.5, -0.8, 0.6], [0.1, -0.3, 0.9]])
    L /= np.linalg.norm(L, axis=1, keepdims=True)
    I = np.array([0.55, 0.35, 0.2])
    lc = np.stack([kelvin_rgb(k) for k in (3000, 5000, 9000)]) if coloured else np.ones((3, 3))
    amb = np.array([0.3, 0.35, 0.42]) if coloured else np.full(3, 0.38)
    noise = rng.standard_normal((H, W)).astype(np.float32)
    from shmp.synthetic.sensor import GAMMA_LUT

    cnoise = rng.uniform(-3, 3, (H, W)).astype(np.float32)
    outs = []
    for fn in (K.shade, K.shade_np):
        o = [np.zeros((H, W, 3), np.uint8)] + [np.zeros((H, W), np.float32) for _ in range(3)]
        fn(z, a, p, alb, ks, sh, tex, pat, ph, L, I, lc, amb, np.array([0.97, 1.0, 1.06]), 20.0, 20.0, 7.5, 5.5,
           0.7, noise, 0.1, 0.1, GAMMA_LUT, cnoise, *o)
        outs.append(o)
    assert np.abs(outs[0][0].astype(int) - outs[1][0]).max() <= 1  # rounding of the 8-bit encoding
    assert (outs[0][0] > 0).mean() > 0.5
    for x, y in zip(outs[0][1:], outs[1][1:]):
        np.testing.assert_allclose(x, y, rtol=2e-4, atol=2e-4)
    if coloured:  # the patterns and light colours change the picture
        assert (outs[0][0][np.isin(p, [0, 1, 4, 5])] != 0).any()


def test_disparity_quantisation_step():
    z = np.linspace(0.95, 1.05, 20001)
    q = depth_from_disparity(z, 570.3, 0.075, 8)
    steps = np.diff(np.unique(q))
    assert np.median(steps) == pytest.approx(float(disparity_step(1.0)), rel=0.03)
    assert float(disparity_step(1.0)) == pytest.approx(2.85e-3 * 1.0, rel=0.05)  # ~3 mm at 1 m
    assert np.abs(q - z).max() <= disparity_step(1.06) / 2 + 1e-6


# --- rendered geometry ----------------------------------------------------------

@pytest.mark.parametrize("tool", ["bowl_02", "mug_05", "ladle_01"])
def test_containers_are_concave_in_depth(tool):
    model = build_tool(tool, 0)
    scene = turntable_scene(model, 0, 8, 0)
    intr = Intrinsics.primesense().scaled(0.5)
    z, _, part = rasterize_scene(scene, intr, (320, 240))
    contain = [i for i, p in enumerate(model.parts) if p.label == label_id("contain")]
    p0 = len(SCENE_PARTS)  # scene parts come first in the part table
    mask = np.isin(part, [p0 + i for i in contain])
    assert mask.sum() > 50
    v, u = np.nonzero(mask)
    zz = z[v, u].astype(np.float64)
    pc = np.stack([(u - intr.cx) * zz / intr.fx, (v - intr.cy) * zz / intr.fy, zz], 1)
    world = pc @ scene.camera.R + scene.camera.position
    height = world[:, 2] - 0.05  # above the board top
    top = model.mesh.V[:, 2].max()
    # the visible inside reaches well below the rim: the surface is really concave
    assert height.min() < 0.5 * top
    assert height.max() > 0.8 * top


# --- presets and the generated dataset ------------------------------------------

def test_every_category_in_every_preset_plan():
    cat_side = {r[1]: int(r[0]) for r in _meta_rows("category_split.txt")}
    nov_side = {r[1]: int(r[0]) for r in _meta_rows("novel_split.txt")}
    for name in ("tiny", "demo", "thesis"):
        units = plan(name)
        tools = [u[1] for u in units if u[0] == "tool"]
        assert {category_of(t) for t in tools} == set(categories()), name
        for u in units:
            assert all(f % 3 == 1 for f in u[3])
        for cat in categories():  # both sides of the category split
            assert {cat_side[t] for t in tools if category_of(t) == cat} == {1, 2}, (name, cat)
        assert {nov_side[t] for t in tools} == {1, 2}
    demo = plan("demo")
    assert sorted(u[1] for u in demo if u[0] == "tool") == sorted(tool_names())
    assert all(len(u[3]) == 3 for u in demo if u[0] == "tool")
    assert sum(u[0] == "clutter" for u in demo) == 3
    assert all(len(u[3]) >= 200 for u in plan("thesis") if u[0] == "tool")


def test_tiny_dataset_layout_and_manifest(tiny_dataset):
    root = tiny_dataset
    man = json.loads((root / "manifest.json").read_text())
    assert man["preset"] == "tiny" and man["seed"] == 0 and man["all_frames_labelled"] is True
    assert man["image_size"] == {"width": 160, "height": 120}
    assert man["generator_version"] == "2.2.0" and man["randomization"] == "default"
    for name in ("category_split.txt", "novel_split.txt", "category_10_fold.txt", "tool_categories.txt",
                 "tool_type.txt"):
        assert (root / name).read_bytes() == META.joinpath(name).read_bytes()
    intr = Intrinsics.from_json(root / "intrinsics.json")
    assert intr == Intrinsics.primesense().scaled(0.25)
    tools = sorted(p.name for p in (root / "tools").iterdir())
    assert {category_of(t) for t in tools} == set(categories())
    n = 0
    for t in tools:
        stems = sorted({p.name[: -len("_rgb.jpg")] for p in (root / "tools" / t).glob("*_rgb.jpg")})
        assert stems == [f"{t}_{f:08d}" for f in (1, 4)]
        for s in stems:
            for suf in ("_depth.png", "_label.mat", "_label_rank.mat"):
                assert (root / "tools" / t / (s + suf)).is_file()
        n += len(stems)
    assert (root / "clutter" / "scene_01").is_dir()
    assert man["n_frames"] == n + len(list((root / "clutter").glob("*/*_rgb.jpg")))
    assert not list(root.rglob("*.part"))


def test_tiny_frames_labels_consistent_with_ranks_and_tool_type(tiny_dataset):
    for p in sorted(glob.glob(str(tiny_dataset / "*" / "*" / "*_rgb.jpg"))):
        f = read_frame(p)
        assert f.shape == (120, 160)
        lab, rk = f.labels, f.ranks
        labelled = lab > 0
        assert labelled.sum() > 5, p
        np.testing.assert_array_equal(np.argmin(rk[labelled], axis=1) + 1, lab[labelled])
        assert (rk[labelled].min(axis=1) == 1).all()
        assert not rk[~labelled].any()  # background and unlabelled pieces: ranks 0
        assert set(np.unique(rk[labelled])) <= {1, 2, 3, NOT_APPLICABLE_RANK}
        if f.id.category != "clutter":
            assert set(np.unique(lab[labelled])) <= set(category_affordances()[f.id.category])


def test_generated_frames_read_back_unchanged(tiny_dataset):
    for tool in ("mug_01", "knife_01", "scissors_02"):
        if not (tiny_dataset / "tools" / tool).is_dir():
            continue
        mem = render_tool_frame(tool, 1, 2, 0, (160, 120))
        disk = read_frame(tiny_dataset / "tools" / tool / f"{tool}_00000004_rgb.jpg")
        np.testing.assert_array_equal(disk.labels, mem.labels)
        np.testing.assert_array_equal(disk.ranks, mem.ranks)
        mm = np.where(np.isfinite(mem.depth), np.rint(mem.depth * 1000) / 1000, np.nan)
        np.testing.assert_allclose(disk.depth, mm, atol=1e-6)
        assert np.abs(disk.rgb.astype(int) - mem.rgb).mean() < 4  # JPEG quality 85 .. 98
        # the JPEG on disk is the in-memory frame at the frame's drawn quality
        q = frame_sensor(tool, 4, 0).jpeg_quality
        assert 85 <= q <= 98
        ok, jpg = cv2.imencode(".jpg", cv2.cvtColor(mem.rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, q])
        assert ok and (tiny_dataset / "tools" / tool / f"{tool}_00000004_rgb.jpg").read_bytes() == jpg.tobytes()


@pytest.mark.slow
def test_cli_regenerates_identical_bytes_and_writes_the_sheets(tiny_dataset, tmp_path):
    from shmp.cli import main

    out = tmp_path / "again"
    assert main(["generate", "--preset", "tiny", "--out", str(out), "--seed", "0", "--quiet"]) == 0
    assert _hashes(out) == _hashes(tiny_dataset)
    assert (out / "contact_sheet.png").is_file() and (out / "comparison.png").is_file()
    assert not (tiny_dataset / "contact_sheet.png").exists()  # generate() alone writes no sheets


@pytest.mark.slow
@pytest.mark.subprocess
def test_generator_does_not_import_its_consumers():
    import subprocess
    import sys

    code = ("import sys, shmp.synthetic\n"
            "print(sorted(m for m in sys.modules if m.endswith(('.sheets', '.calibration'))))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "[]", r.stdout


@pytest.mark.slow
@pytest.mark.parametrize("level", ["default", "strong"])
def test_parallel_generation_is_byte_identical_and_seed_matters(tmp_path, level):
    p = Preset("unit", (96, 72), 2, ("mug_02", "knife_03", "turner_04"), 1, 1, randomize=level)
    a = generate(p, tmp_path / "a", seed=3, progress=False, jobs=1)
    b = generate(p, tmp_path / "b", seed=3, progress=False, jobs=2)
    c = generate(p, tmp_path / "c", seed=4, progress=False, jobs=1)
    ha, hb, hc = _hashes(a), _hashes(b), _hashes(c)
    assert ha == hb and len(ha) == 5 + 2 + 4 * (3 * 2 + 1)
    frames = [k for k in ha if k.endswith(".png") and "depth" in k]
    assert all(ha[k] != hc[k] for k in frames)
    man = json.loads((a / "manifest.json").read_text())
    assert man["randomization"] == level and man["generator_version"] == GENERATOR_VERSION == "2.2.0"
    assert man["randomization_definition"]["name"] == level


def test_views_override_the_presets_views_per_tool(tmp_path):
    p = Preset("unit", (64, 48), 2, ("mug_02", "knife_03"), 0, 0, randomize="none")
    out = generate(p, tmp_path / "v", seed=0, progress=False, views=5)
    man = json.loads((out / "manifest.json").read_text())
    assert man["frames"] == {"mug_02": 5, "knife_03": 5} and man["n_frames"] == 10
    assert man["preset_definition"]["views_per_tool"] == 5
    stems = sorted(f.name[: -len("_depth.png")] for f in (out / "tools" / "mug_02").glob("*_depth.png"))
    assert stems == [f"mug_02_{1 + 3 * i:08d}" for i in range(5)]


def test_failed_generation_leaves_no_manifest_or_partial_files(tmp_path):
    p = Preset("broken", (64, 48), 1, ("mug_02", "bogus_01"), 0, 0)
    with pytest.raises(ConfigError):
        generate(p, tmp_path / "x", progress=False)
    # the manifest written first says "incomplete" until the last frame is written; readers refuse it
    assert json.loads((tmp_path / "x" / "manifest.json").read_text())["status"] == "incomplete"
    with pytest.raises(DataError, match="manifest.json: the dataset is marked incomplete"):
        UMDDataset(tmp_path / "x")
    assert not list((tmp_path / "x").rglob("*.part"))
    for bad in (dict(preset="huge"), dict(preset="tiny", jobs=0), dict(preset="tiny", seed=-1),
                dict(preset="tiny", views=0), dict(preset="tiny", views=2.5), dict(preset="tiny", views=True)):
        with pytest.raises(ConfigError):
            generate(out=tmp_path / "y", progress=False, **bad)


# --- realism: depth statistics against the real samples ------------------------

@pytest.mark.slow
def test_depth_statistics_within_real_ranges(real_sample_dir):
    real = summarise(real_statistics(real_sample_dir))
    rows = []
    for tool in ("bowl_03", "hammer_01", "knife_05", "spoon_02", "turner_03", "mug_07"):
        rows.append(depth_statistics(object_crop(render_tool_frame(tool, 5, 300, 0, (640, 480)))))
    gen = summarise(rows)
    # holes: the real range is 0-2 % on these crops, the spec allows up to 9 %
    assert 0.0 <= gen["hole_fraction"][0] and gen["hole_fraction"][2] <= 0.09
    # working range of the real data: 0.53 - 1.43 m, with a small margin
    assert gen["z_min"][0] >= 0.45 and gen["z_max"][2] <= 1.6
    lo, hi = real["z_median"][0], real["z_median"][2]
    assert 0.8 * lo <= gen["z_median"][1] <= 1.25 * hi
    # noise on the flat board: within a factor of 2 of the real spread
    lo, hi = real["flat_noise_mm"][0], real["flat_noise_mm"][2]
    assert 0.5 * lo <= gen["flat_noise_mm"][1] <= 2.0 * hi
    # disparity quantisation leaves gaps between millimetre levels, as in the real data
    assert real["mm_levels"][0] - 0.15 <= gen["mm_levels"][1] <= min(1.0, real["mm_levels"][2] + 0.15)
    # tools cover as many pixels as in the real crops (within a factor of 3)
    assert real["tool_pixels"][0] / 3 <= gen["tool_pixels"][1] <= 3 * real["tool_pixels"][2]


def test_sample_frame_is_deterministic_and_sized():
    a = sample_frame("cup_02", seed=5, size=(128, 96))
    b = sample_frame("cup_02", seed=5, size=(128, 96))
    assert a.shape == (96, 128)
    assert a.intrinsics == Intrinsics.primesense().scaled(0.2)
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(np.isnan(a.depth), np.isnan(b.depth))
    c = sample_frame("scene_02", seed=0, size=(128, 96))
    assert c.id.category == "clutter" and len(np.unique(c.labels)) >= 3
    with pytest.raises(ConfigError):
        sample_frame("mug_01", size=(4, 4))


def test_sheets_are_written(tiny_dataset, tmp_path, real_sample_dir):
    import cv2

    from shmp.synthetic.qa.sheets import comparison_sheet, contact_sheet

    out = contact_sheet(tiny_dataset, tmp_path / "c.png", height=60)
    img = cv2.imread(str(out))
    assert img.shape[0] == 22 + 9 * 60  # legend + 17 categories in 2 columns
    out = comparison_sheet(tiny_dataset, real_sample_dir, tmp_path / "k.png", size=50)
    img = cv2.imread(str(out))
    assert img.shape[0] >= 22 + 16 * 50


# --- domain randomisation ---------------------------------------------------------

def test_randomization_levels_and_the_fixed_level():
    assert set(RANDOMIZATION_LEVELS) == {"none", "default", "strong"}
    none = resolve_randomization("none")
    assert not none.active and resolve_randomization(None) is none
    with pytest.raises(ConfigError):
        resolve_randomization("wild")
    with pytest.raises(ConfigError):
        generate("tiny", "/nonexistent/never", progress=False, randomize="wild")
    # "none" leaves the fixed scenes and the sensor untouched
    model = build_tool("mug_02", 0)
    a, b = turntable_scene(model, 1, 3, 0), turntable_scene(model, 1, 3, 0, "none")
    np.testing.assert_array_equal(a.camera.position, b.camera.position)
    rng = np.random.default_rng(0)
    assert randomize_scene(a, rng, none) is a
    assert randomize_sensor(SensorModel(), rng, none) == SensorModel() == frame_sensor("mug_02", 4, 0, "none")
    # an active level moves the camera and redraws the appearance, not the geometry
    c = turntable_scene(model, 1, 3, 0, "default")
    assert not np.allclose(a.camera.position, c.camera.position)
    d = randomize_scene(c, rng, resolve_randomization("default"))
    assert d.tools[0].model.mesh is model.mesh and d.tools[0].model.parts != model.parts
    assert [p.role for p in d.tools[0].model.parts] == [p.role for p in model.parts]


def test_randomized_sensor_draws_stay_in_their_ranges():
    for level in ("default", "strong"):
        rz = resolve_randomization(level)
        sensors = [frame_sensor("knife_02", 1 + 3 * v, 0, level) for v in range(60)]
        q = [s.jpeg_quality for s in sensors]
        assert rz.jpeg[0] <= min(q) and max(q) <= rz.jpeg[1] and len(set(q)) > 5
        shifts = np.array([s.registration_shift for s in sensors])
        assert np.hypot(*shifts.T).max() <= rz.registration_max + 0.5 and len({tuple(x) for x in shifts}) > 2
        assert all(rz.blur[0] <= s.colour_blur <= rz.blur[1] for s in sensors)
        assert all(rz.edge_fattening[0] <= s.edge_fattening <= rz.edge_fattening[1] for s in sensors)
        base = SensorModel().disparity_noise
        assert all(rz.disparity_noise[0] * base <= s.disparity_noise <= rz.disparity_noise[1] * base for s in sensors)
        # some frames are hole-filled (as most real UMD frames), others lose depth
        assert any(s.dark_rate == 0 for s in sensors) and any(s.dark_rate > 0 for s in sensors)
    assert frame_sensor("knife_02", 4, 0) == frame_sensor("knife_02", 4, 0)  # same seed, same sensor


@pytest.mark.slow
def test_randomization_spreads_appearance_across_frames():
    keys = ("L_mean", "bg_L", "bg_b", "tool_L", "tool_chroma", "sharpness", "noise")
    spread = {}
    for level in ("none", "default", "strong"):
        per_tool = []
        for tool in ("mug_02", "knife_03"):  # the spread across the views of one tool, averaged over tools
            rows = generated_statistics((tool,), 0, tuple(range(6)), (320, 240), 6, level, colour=True)
            per_tool.append([np.std([r[k] for r in rows]) for k in keys])
        spread[level] = dict(zip(keys, np.mean(per_tool, axis=0)))
    for k in ("bg_L", "bg_b", "tool_L", "tool_chroma"):  # board and tool colours vary far more than turntable views
        assert spread["default"][k] > 2 * spread["none"][k], (k, spread)
    # and the strong level more again (lights, exposure, board colour)
    assert sum(spread["strong"][k] > spread["default"][k] for k in ("L_mean", "bg_L", "bg_b", "tool_L")) >= 3, spread


@pytest.mark.slow
def test_colour_statistics_within_real_ranges(real_sample_dir):
    real = summarise(real_statistics(real_sample_dir, colour=True))
    tools = ("bowl_03", "hammer_01", "knife_05", "spoon_02", "turner_03", "mug_07", "cup_04", "trowel_03", "ladle_02",
             "scissors_03", "shovel_02", "pot_01")
    gen = summarise(generated_statistics(tools, 0, (5,), (640, 480), 300, "default", colour=True))
    fixed = summarise(generated_statistics(tools, 0, (5,), (640, 480), 300, "none", colour=True))
    # the generated median lies within the real range (widened by a tenth of it: 12 generated crops)
    for k in ("L_mean", "tool_L", "bg_L", "bg_a", "bg_b", "colourfulness", "tool_chroma", "sharpness", "noise",
              "blockiness", "depth_iou", "depth_area"):
        lo, _, hi = real[k]
        m = 0.1 * (hi - lo)
        assert lo - m <= gen[k][1] <= hi + m, (k, gen[k], real[k])
    # the randomised generator's centre is calibrated: the board and the tools look like the real ones
    for k in ("L_mean", "tool_L", "bg_a", "bg_b", "colourfulness"):
        assert abs(gen[k][1] - real[k][1]) < abs(fixed[k][1] - real[k][1]), (k, gen[k], fixed[k], real[k])


def test_register_shift_moves_depth_content():
    d = np.arange(48, dtype=np.float32).reshape(6, 8)
    out = register_shift(d, 2, 1)
    np.testing.assert_array_equal(out[1:, 2:], d[:-1, :-2])
    assert np.isnan(out[0]).all() and np.isnan(out[:, :2]).all()
    back = register_shift(d, -1, -2)
    np.testing.assert_array_equal(back[:-2, :-1], d[2:, 1:])


def test_registration_offset_shifts_depth_against_colour_by_the_set_amount():
    # the same frame with and without a planted registration error: only the depth moves
    a = render_tool_frame("mug_04", 0, 3, 0, (320, 240), sensor=SensorModel(), randomize="none")
    b = render_tool_frame("mug_04", 0, 3, 0, (320, 240), sensor=SensorModel(registration_shift=(4, -2)),
                          randomize="none")
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.labels, b.labels)
    # (4, -2) px of the 640x480 sensor are (2, -1) px at 320x240
    np.testing.assert_array_equal(b.depth[:-1, 2:], a.depth[1:, :-2])
    assert np.isnan(b.depth[-1]).all() and np.isnan(b.depth[:, :2]).all()
    # the calibration's estimator finds a planted shift: a box 3 cm in front of a tilted board
    H, W = 120, 120
    vv = np.mgrid[:H, :W][0]
    board = (0.7 + 0.001 * vv).astype(np.float32)
    lab = np.zeros((H, W), np.uint8)
    lab[45:75, 40:80] = 1
    z = np.where(lab > 0, board - 0.03, board).astype(np.float32)
    intr = Intrinsics(570.3, 570.3, 60.0, 60.0)
    from shmp.io import Frame

    for du, dv in ((0, 0), (2, 1), (-1, 2)):
        f = Frame(np.zeros((H, W, 3), np.uint8), register_shift(z, du, dv), intr, lab)
        st = alignment_statistics(f)
        assert (st["reg_du"], st["reg_dv"]) == (du, dv) and st["depth_iou"] > 0.9


def test_fatten_edges_grows_near_surfaces_only():
    z = np.full((20, 30), 1.0, np.float32)
    z[5:15, 10:20] = 0.7
    z[:, 25:] = np.linspace(1.0, 1.01, 5, dtype=np.float32)[None, :]  # a smooth ramp
    f = fatten_edges(z, 2)
    near = f < 0.8
    assert near[3:17, 8:22].all() and near.sum() == 14 * 14
    np.testing.assert_array_equal(f[:, 25:], z[:, 25:])
    # warping edges leaves smooth surfaces alone and keeps every depth a depth of the scene
    w = warp_edges(z, np.random.default_rng(0), 1.5, 3.0)
    assert set(np.unique(w)) <= set(np.unique(z))
    np.testing.assert_array_equal(w[:, 27:], z[:, 27:])


def test_depth_noise_grows_with_z_squared():
    model = SensorModel(dark_rate=0.0, specular_rate=0.0, dropout=1e-9, grazing_cos=1e-3, shadow_fill=0.0)
    noise = {}
    for z0 in (0.6, 1.2):
        z = np.full((120, 160), z0, np.float32)
        ones = np.ones_like(z)
        d = primesense_depth(z, ones, ones, np.zeros_like(z), np.zeros_like(z), 570.3, np.random.default_rng(1),
                             model)
        assert np.isfinite(d).all()
        noise[z0] = flat_noise_mm(d, np.ones(z.shape, bool))
    assert 3.0 < noise[1.2] / noise[0.6] < 5.3  # 4 = (1.2 / 0.6)^2


def test_colour_blur_defocus_and_motion():
    rng = np.random.default_rng(0)
    img = (rng.random((64, 64, 3)) * 255).astype(np.uint8)
    sharp = sharpness(img)
    assert sharpness(colour_blur(img, SensorModel(colour_blur=0.0, defocus=2.0))) < 0.2 * sharp
    # a horizontal motion blur smooths along rows, not along columns
    stripes = np.zeros((64, 64, 3), np.uint8)
    stripes[::4] = 255
    m = colour_blur(stripes, SensorModel(colour_blur=0.0, motion_blur=6.0, motion_angle=0.0))
    np.testing.assert_array_equal(m[:, 8:-8], stripes[:, 8:-8])
    bars = stripes.transpose(1, 0, 2).copy()
    assert colour_blur(bars, SensorModel(colour_blur=0.0, motion_blur=6.0, motion_angle=0.0)).std() < 0.6 * bars.std()
