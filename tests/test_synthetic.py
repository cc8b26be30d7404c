"""Tests of the synthetic RGB-D tool dataset (shmp.data.synthetic)."""

from __future__ import annotations

import glob
import hashlib
import json
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from shmp.data import Intrinsics, category_of, read_frame
from shmp.data.labels import BACKGROUND, N_AFFORDANCES, NOT_APPLICABLE_RANK, label_id
from shmp.data.synthetic import Preset, generate, plan, render_tool_frame, sample_frame
from shmp.data.synthetic import _kernels as K
from shmp.data.synthetic.calibration import depth_statistics, object_crop, real_statistics, summarise
from shmp.data.synthetic.render import _SCENE_PARTS, rasterize_scene
from shmp.data.synthetic.scenes import turntable_scene
from shmp.data.synthetic.sensor import depth_from_disparity, disparity_step
from shmp.data.synthetic.tools import (ROLE_RANKS, build_tool, categories, category_affordances,
                                       role_label_ranks, tool_names)
from shmp.errors import ConfigError

META = resources.files("shmp.data").joinpath("umd_meta")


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
    for fn in (K.rasterize, K.rasterize_numpy):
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
    np.testing.assert_array_equal(K.projector_shadow(d, 40.0, 0.5), K.projector_shadow_numpy(d, 40.0, 0.5))
    # a box at 0.7 m in front of a wall at 1.0 m: the band left of it is fb (1/0.7 - 1/1) px wide
    d = np.full((5, 120), 1.0, np.float32)
    d[:, 60:90] = 0.7
    s = K.projector_shadow(d, 42.77, 0.0)
    width = 42.77 * (1 / 0.7 - 1.0)
    assert not s[:, 60:].any()
    assert abs(s[0].sum() - width) <= 1.0
    assert s[0, 60 - int(width) + 1:60].all()


def test_shade_matches_numpy_twin():
    rng = np.random.default_rng(3)
    H, W = 12, 16
    z = rng.uniform(0.5, 1.0, (H, W)).astype(np.float32)
    a = rng.standard_normal((H, W, 6)).astype(np.float32) * 0.1
    p = rng.integers(-1, 5, (H, W)).astype(np.int32)
    alb = rng.uniform(0, 1, (5, 3)).astype(np.float32)
    ks = np.array([0.0, 0.5, 0.02, 0.9, 0.3], np.float32)
    sh = np.array([4, 30, 5, 60, 10], np.float32)
    tex = np.array([0, 1, 5, 3, 7], np.int32)
    ph = np.arange(5) * 1.7
    L = np.array([[0.3, -1.0, 0.2], [-0.5, -0.8, 0.6]])
    L /= np.linalg.norm(L, axis=1, keepdims=True)
    I = np.array([0.55, 0.35])
    noise = rng.standard_normal((H, W)).astype(np.float32)
    from shmp.data.synthetic.sensor import GAMMA_LUT

    cnoise = rng.uniform(-3, 3, (H, W)).astype(np.float32)
    outs = []
    for fn in (K.shade, K.shade_numpy):
        o = [np.zeros((H, W, 3), np.uint8)] + [np.zeros((H, W), np.float32) for _ in range(3)]
        fn(z, a, p, alb, ks, sh, tex, ph, L, I, 0.38, np.array([0.97, 1.0, 1.06]), 20.0, 20.0, 7.5, 5.5, 0.7,
           noise, 0.1, 0.1, GAMMA_LUT, cnoise, *o)
        outs.append(o)
    assert np.abs(outs[0][0].astype(int) - outs[1][0]).max() <= 1  # rounding of the 8-bit encoding
    assert (outs[0][0] > 0).mean() > 0.5
    for x, y in zip(outs[0][1:], outs[1][1:]):
        np.testing.assert_allclose(x, y, rtol=2e-4, atol=2e-4)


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
    p0 = len(_SCENE_PARTS)  # scene parts come first in the part table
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
    for name in ("tiny", "demo", "umd"):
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
    assert all(len(u[3]) >= 200 for u in plan("umd") if u[0] == "tool")


def test_tiny_dataset_layout_and_manifest(tiny_dataset):
    root = tiny_dataset
    man = json.loads((root / "manifest.json").read_text())
    assert man["preset"] == "tiny" and man["seed"] == 0 and man["all_frames_labelled"] is True
    assert man["image_size"] == {"width": 160, "height": 120}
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
        assert np.abs(disk.rgb.astype(int) - mem.rgb).mean() < 4  # JPEG quality 90


def test_cli_regenerates_identical_bytes_and_writes_the_sheets(tiny_dataset, tmp_path):
    from shmp.cli import main

    out = tmp_path / "again"
    assert main(["generate", "--preset", "tiny", "--out", str(out), "--seed", "0", "--quiet"]) == 0
    assert _hashes(out) == _hashes(tiny_dataset)
    assert (out / "contact_sheet.png").is_file() and (out / "comparison.png").is_file()
    assert not (tiny_dataset / "contact_sheet.png").exists()  # generate() alone writes no sheets


def test_generator_does_not_import_its_consumers():
    import subprocess
    import sys

    code = ("import sys, shmp.data.synthetic\n"
            "print(sorted(m for m in sys.modules if m.endswith(('.sheets', '.calibration'))))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "[]", r.stdout


def test_parallel_generation_is_byte_identical_and_seed_matters(tmp_path):
    p = Preset("unit", (96, 72), 2, ("mug_02", "knife_03", "turner_04"), 1, 1)
    a = generate(p, tmp_path / "a", seed=3, progress=False, jobs=1)
    b = generate(p, tmp_path / "b", seed=3, progress=False, jobs=2)
    c = generate(p, tmp_path / "c", seed=4, progress=False, jobs=1)
    ha, hb, hc = _hashes(a), _hashes(b), _hashes(c)
    assert ha == hb and len(ha) == 5 + 2 + 4 * (3 * 2 + 1)
    frames = [k for k in ha if k.endswith(".png") and "depth" in k]
    assert all(ha[k] != hc[k] for k in frames)


def test_failed_generation_leaves_no_manifest_or_partial_files(tmp_path):
    p = Preset("broken", (64, 48), 1, ("mug_02", "bogus_01"), 0, 0)
    with pytest.raises(ConfigError):
        generate(p, tmp_path / "x", progress=False)
    assert not (tmp_path / "x" / "manifest.json").exists()
    assert not list((tmp_path / "x").rglob("*.part"))
    for bad in (dict(preset="huge"), dict(preset="tiny", jobs=0), dict(preset="tiny", seed=-1)):
        with pytest.raises(ConfigError):
            generate(out=tmp_path / "y", progress=False, **bad)


# --- realism: depth statistics against the real samples ------------------------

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

    from shmp.data.synthetic.sheets import comparison_sheet, contact_sheet

    out = contact_sheet(tiny_dataset, tmp_path / "c.png", height=60)
    img = cv2.imread(str(out))
    assert img.shape[0] == 22 + 9 * 60  # legend + 17 categories in 2 columns
    out = comparison_sheet(tiny_dataset, real_sample_dir, tmp_path / "k.png", size=50)
    img = cv2.imread(str(out))
    assert img.shape[0] >= 22 + 16 * 50
