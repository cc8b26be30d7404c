"""The data layer: frame type, UMD reader/writer, splits, dataset listing, inspect."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest
import scipy.io

from shmp.core.errors import ConfigError, DataError, FrameError
from shmp.core.labels import AFFORDANCES, LABEL_NAMES, N_AFFORDANCES, label_id
from shmp.io import Frame, FrameId, Intrinsics, UMDDataset, category_of, read_frame, write_frame
from shmp.io.frame import split_stem
from shmp.io.inspect import format_summary, summarize
from shmp.io.splits import category_affordances, load_split, tool_names


# --------------------------------------------------------------------------- helpers
def make_frame(h=48, w=64, seed=0, tool="mug_03", frame=1, holes=True) -> Frame:
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w]
    rgb = np.stack([xx * 255 // max(w - 1, 1), yy * 255 // max(h - 1, 1), (xx + yy) % 256], -1).astype(np.uint8)
    depth = rng.uniform(0.53, 1.43, (h, w)).astype(np.float32)
    depth = (np.rint(depth * 1000) / 1000).astype(np.float32)
    if holes:
        depth[rng.random((h, w)) < 0.05] = np.nan
    labels = rng.integers(0, 8, (h, w)).astype(np.uint8)
    ranks = np.where(labels[..., None] > 0, rng.integers(1, 10, (h, w, N_AFFORDANCES)), 0).astype(np.uint8)
    return Frame(rgb, depth, Intrinsics.primesense(w, h), labels, ranks, FrameId(tool, frame))


def write_tool(root, tool, frames, **kw):
    folder = root / "tools" / tool
    for i in frames:
        write_frame(make_frame(tool=tool, frame=i, seed=i, **kw), folder)
    return folder


# --------------------------------------------------------------------------- labels & intrinsics
def test_label_table():
    assert LABEL_NAMES[0] == "background" and len(AFFORDANCES) == 7
    assert label_id("wrap_grasp") == 7 and label_id("Grasp") == 1
    with pytest.raises(KeyError):
        label_id("throw")


def test_primesense_intrinsics_zero_based():
    k = Intrinsics.primesense()
    assert (k.fx, k.fy, k.cx, k.cy) == (570.3, 570.3, 319.0, 239.0)
    c = Intrinsics.primesense(146, 146)
    assert c.cx == c.cy == 72.5
    assert Intrinsics.primesense().cropped(10, 20).cx == 309.0
    s = Intrinsics.primesense().scaled(0.25)
    assert s.fx == pytest.approx(142.575) and s.cx == pytest.approx(79.375)
    with pytest.raises(ConfigError):
        Intrinsics(0, 1, 0, 0)


# --------------------------------------------------------------------------- identity and public faces
def test_category_of_frame_ids_and_stems():
    assert category_of("mug_03") == "mug" and category_of("scene_01") == "clutter" and category_of("saw") == "saw"
    assert FrameId("knife_02", 7).category == "knife" and FrameId("knife_02", 7).stem == "knife_02_00000007"
    assert FrameId("scene_02", 1).category == "clutter"
    f = make_frame(tool="turner_04")
    assert f.category == "turner"
    f.id = None
    assert f.category is None
    assert split_stem("mug_03_00000001") == ("mug_03", 1)
    assert split_stem("photo") == ("photo", 0) and split_stem("123") == ("123", 123)


def test_public_faces_and_module_paths():
    import shmp.io
    import shmp.io.dataset
    import shmp.io.umd

    assert shmp.io.UMDDataset is shmp.io.dataset.UMDDataset  # the package re-exports its modules' names
    assert shmp.io.category_of is shmp.io.umd.category_of
    for name in shmp.io.__all__:
        assert hasattr(shmp.io, name), name


# --------------------------------------------------------------------------- frame validation
@pytest.mark.parametrize(
    "change, msg",
    [
        (dict(rgb=np.zeros((48, 64, 3), np.float32)), "RGB must be uint8"),
        (dict(depth=np.ones((48, 64), np.float64)), "depth must be float32"),
        (dict(depth=np.ones((40, 64), np.float32)), "but depth is"),
        (dict(depth=np.zeros((48, 64), np.float32)), "positive metres"),
        (dict(labels=np.full((48, 64), 8, np.uint8)), "labels outside"),
        (dict(ranks=np.zeros((48, 64, 6), np.uint8)), "ranks must be"),
    ],
)
def test_frame_validation(change, msg):
    f = make_frame()
    kw = dict(rgb=f.rgb, depth=f.depth, intrinsics=f.intrinsics, labels=f.labels, ranks=f.ranks)
    kw.update(change)
    with pytest.raises(FrameError, match=msg):
        Frame(**kw)


# --------------------------------------------------------------------------- round trip
def test_write_read_round_trip(tmp_path):
    f = make_frame()
    paths = write_frame(f, tmp_path)
    g = read_frame(paths["rgb"])
    assert g.id.tool == "mug_03" and g.id.frame == 1 and g.id.category == "mug"
    np.testing.assert_array_equal(np.isnan(g.depth), np.isnan(f.depth))
    np.testing.assert_allclose(g.depth, f.depth, atol=1e-6, equal_nan=True)
    np.testing.assert_array_equal(g.labels, f.labels)
    np.testing.assert_array_equal(g.ranks, f.ranks)
    # RGB within JPEG loss (a smooth image: a few grey levels)
    assert np.abs(g.rgb.astype(int) - f.rgb).mean() < 3
    p2 = write_frame(f, tmp_path / "q", jpeg_quality=98)
    assert np.abs(read_frame(p2["rgb"]).rgb.astype(int) - f.rgb).mean() < np.abs(g.rgb.astype(int) - f.rgb).mean()
    # on-disk types are the UMD ones
    d = cv2.imread(str(paths["depth"]), cv2.IMREAD_UNCHANGED)
    assert d.dtype == np.uint16 and d.ndim == 2 and (d[np.isnan(f.depth)] == 0).all()
    m = scipy.io.loadmat(paths["rank"])["gt_label"]
    assert m.dtype == np.uint8 and m.shape == (48, 64, 7)
    # no temporary files are left behind
    assert not [p for p in tmp_path.rglob("*.part")]


def test_frame_without_labels(tmp_path):
    f = make_frame()
    f.labels = f.ranks = None
    paths = write_frame(f, tmp_path)
    assert set(paths) == {"rgb", "depth"}
    g = read_frame(paths["rgb"])
    assert g.labels is None and g.ranks is None


# --------------------------------------------------------------------------- broken files
def _corrupt(tmp_path, kind):
    """Write a good frame, then break it in one way; return (rgb path, expected message)."""
    f = make_frame()
    p = write_frame(f, tmp_path)
    if kind == "missing_depth":
        p["depth"].unlink()
        return p["rgb"], "partner depth file missing"
    if kind == "missing_rgb":
        p["rgb"].unlink()
        return p["rgb"], "file not found"
    if kind == "truncated_jpeg":
        b = p["rgb"].read_bytes()
        p["rgb"].write_bytes(b[: len(b) // 2])
        return p["rgb"], "truncated JPEG"
    if kind == "garbage_jpeg":
        p["rgb"].write_bytes(b"\xff\xd8not really a jpeg\xff\xd9")
        return p["rgb"], "corrupt"
    if kind == "empty_rgb":
        p["rgb"].write_bytes(b"")
        return p["rgb"], "empty"
    if kind == "truncated_png":
        b = p["depth"].read_bytes()
        p["depth"].write_bytes(b[:40])
        return p["rgb"], "corrupt or truncated PNG"
    if kind == "depth_8bit":
        cv2.imwrite(str(p["depth"]), np.ones((48, 64), np.uint8))
        return p["rgb"], "16-bit"
    if kind == "depth_rgb":
        cv2.imwrite(str(p["depth"]), np.ones((48, 64, 3), np.uint16))
        return p["rgb"], "single-channel"
    if kind == "depth_size":
        cv2.imwrite(str(p["depth"]), np.ones((40, 64), np.uint16))
        return p["rgb"], "depth is 64x40"
    if kind == "corrupt_mat":
        p["label"].write_bytes(b"MATLAB 5.0 MAT-file" + b"\x00" * 20)
        return p["rgb"], "corrupt or unreadable .mat"
    if kind == "mat_no_var":
        scipy.io.savemat(p["label"], {"labels": f.labels})
        return p["rgb"], "no variable 'gt_label'"
    if kind == "mat_shape":
        scipy.io.savemat(p["label"], {"gt_label": f.labels[:10]})
        return p["rgb"], "gt_label is 64x10"
    if kind == "mat_ndim":
        scipy.io.savemat(p["label"], {"gt_label": f.ranks})
        return p["rgb"], "must be HxW"
    if kind == "label_range":
        scipy.io.savemat(p["label"], {"gt_label": np.full((48, 64), 9, np.uint8)})
        return p["rgb"], "outside 0..7"
    if kind == "rank_shape":
        scipy.io.savemat(p["rank"], {"gt_label": f.ranks[..., :5]})
        return p["rgb"], "HxWx7"
    if kind == "label_text":
        scipy.io.savemat(p["label"], {"gt_label": "abc"})
        return p["rgb"], "gt_label"
    raise AssertionError(kind)


BROKEN = ["missing_depth", "missing_rgb", "truncated_jpeg", "garbage_jpeg", "empty_rgb", "truncated_png",
          "depth_8bit", "depth_rgb", "depth_size", "corrupt_mat", "mat_no_var", "mat_shape", "mat_ndim",
          "label_range", "rank_shape", "label_text"]


@pytest.mark.parametrize("kind", BROKEN)
def test_broken_files_give_named_errors(tmp_path, kind):
    rgb, msg = _corrupt(tmp_path, kind)
    with pytest.raises(FrameError, match=msg) as info:
        read_frame(rgb)
    assert info.value.path is not None and "mug_03_00000001" in info.value.path


def test_scan_lists_bad_frames_and_goes_on(tmp_path):
    root = tmp_path / "ds"
    write_tool(root, "mug_03", [1, 4, 7])
    write_tool(root, "knife_02", [1])
    (root / "tools" / "mug_03" / "mug_03_00000004_depth.png").write_bytes(b"junk")
    ds = UMDDataset(root)
    good, bad = ds.scan()
    assert len(good) == 3 and len(bad) == 1
    only = ds.with_records(good)
    assert len(only) == 3 and only.root == ds.root and len(list(only)) == 3
    assert bad[0][0].stem == "mug_03_00000004" and "depth.png" in bad[0][1]
    skipped = []
    with pytest.warns(UserWarning, match="skipping bad frame"):
        frames = list(ds.iter_frames(errors="skip", bad=skipped))
    assert len(frames) == 3 and len(skipped) == 1
    with pytest.raises(FrameError):
        list(ds)


# --------------------------------------------------------------------------- real samples
def test_real_samples_load(real_sample_dir):
    ds = UMDDataset(real_sample_dir)
    # one frame per category_split training tool
    assert len(ds) == len(ds.tools) == 47 and set(ds.tools) <= set(load_split("category_split").train)
    assert len(set(r.category for r in ds.records)) == 16
    with pytest.warns(UserWarning, match="principal point at the image centre"):
        frames = list(ds)
    for f in frames:
        h, w = f.depth.shape
        assert h == w and 100 <= h <= 400
        assert f.intrinsics.cx == pytest.approx((w - 1) / 2)
        d = f.depth[np.isfinite(f.depth)]
        assert 0.4 < d.min() and d.max() < 1.6
        lab = f.labels > 0
        assert lab.any()
        # rank 1 agrees with the label wherever a pixel is labelled
        rank_of_label = np.take_along_axis(f.ranks, (f.labels.astype(int) - 1).clip(0)[..., None], 2)[..., 0]
        assert (rank_of_label[lab] == 1).all()
        assert (f.ranks[~lab] == 0).all()
        # the labelled affordances are those of the tool's category
        present = set(np.unique(f.labels[lab]).tolist())
        assert present <= set(category_affordances()[f.id.category])


def test_intrinsics_json_overrides(tmp_path):
    root = tmp_path / "ds"
    write_tool(root, "mug_03", [1])
    (root / "intrinsics.json").write_text(json.dumps({"fx": 100.0, "fy": 101.0, "cx": 30.0, "cy": 20.0}))
    f = UMDDataset(root)[0]
    assert f.intrinsics == Intrinsics(100.0, 101.0, 30.0, 20.0)
    (root / "intrinsics.json").write_text("{broken")
    with pytest.raises(DataError, match="intrinsics.json"):
        UMDDataset(root)


# --------------------------------------------------------------------------- splits
def test_official_splits():
    names = tool_names()
    assert len(names) == 105 and names[0] == "bowl_01" and names[-1] == "turner_08"
    cs = load_split("category_split")
    assert (len(cs.train), len(cs.test)) == (54, 51) and not set(cs.train) & set(cs.test)
    ns = load_split("novel_split")
    assert (len(ns.train), len(ns.test)) == (76, 29)
    cat = category_of
    assert not {cat(t) for t in ns.train} & {cat(t) for t in ns.test}
    tested = []
    for k in range(1, 11):
        s = load_split(f"fold:{k}")
        assert len(s.test) == 17 and len({cat(t) for t in s.test}) == 17
        assert set(s.train) | set(s.test) == set(names)
        tested += s.test
    assert len(set(tested)) > 17  # folds test different tools (randomised leave-one-out, repeats allowed)
    assert load_split("all").train == names
    with pytest.raises(ConfigError, match="unknown split"):
        load_split("random")
    with pytest.raises(ConfigError):
        load_split("fold:11")


def test_dataset_split_files_override(tmp_path):
    root = tmp_path / "ds"
    write_tool(root, "mug_03", [1])
    write_tool(root, "knife_02", [1])
    cs = load_split("category_split")
    want = [sum(t in side for t in ("mug_03", "knife_02")) for side in (cs.train, cs.test)]
    assert [len(s) for s in UMDDataset(root).split("category_split")] == want
    (root / "category_split.txt").write_text("2 mug_03\n2 knife_02\n")
    tr, te = UMDDataset(root).split("category_split")
    assert len(tr) == 0 and len(te) == 2
    (root / "category_split.txt").write_text("train mug_03\n")
    with pytest.raises(DataError, match="category_split.txt"):
        UMDDataset(root).split("category_split")


# --------------------------------------------------------------------------- listing
def test_label_rule_manifest_and_prefix(tmp_path):
    root = tmp_path / "copy" / "part-affordance-tools"
    write_tool(root, "mug_03", [1, 2, 3, 4])
    (root / "clutter" / "scene_01").mkdir(parents=True)
    write_frame(make_frame(tool="scene_01", frame=7), root / "clutter" / "scene_01")
    ds = UMDDataset(tmp_path / "copy")
    assert [r.frame for r in ds.records if r.tool == "mug_03"] == [1, 4]
    assert ds.records[-1].category == "clutter"
    assert len(UMDDataset(root, frames="all")) == 5
    assert len(UMDDataset(root, label_rule=lambda k: k < 3, include_clutter=False)) == 2
    (root / "manifest.json").write_text(json.dumps({"all_frames_labelled": True}))
    assert len(UMDDataset(root)) == 5
    with pytest.raises(DataError, match="not a dataset"):
        UMDDataset(tmp_path)
    with pytest.raises(DataError, match="not found"):
        UMDDataset(tmp_path / "nope")


@pytest.mark.slow
def test_listing_30000_frames_reads_no_image(tmp_path, monkeypatch):
    import shmp.io.umd as io

    root = tmp_path / "big"
    n = 0
    for t in tool_names():
        d = root / "tools" / t
        d.mkdir(parents=True)
        for k in range(286):
            stem = f"{t}_{k:08d}"
            (d / f"{stem}_rgb.jpg").touch()
            (d / f"{stem}_label.mat").touch()
            n += 1
    assert n >= 30000

    def forbidden(*a, **k):
        raise AssertionError("an image was read while listing")

    monkeypatch.setattr(io, "read_frame", forbidden)
    monkeypatch.setattr("shmp.io.dataset.read_frame", forbidden)
    ds = UMDDataset(root, frames="all")
    assert len(ds) == n
    tr, te = ds.split("category_split")
    assert len(tr) + len(te) == n and len(ds.split("fold:3")[1]) == 17 * 286
    assert len(UMDDataset(root)) == sum(1 for k in range(286) if k % 3 == 1) * 105


# --------------------------------------------------------------------------- inspect
def test_inspect_summary(tmp_path, real_sample_dir):
    root = tmp_path / "ds"
    write_tool(root, "mug_03", [1, 4])
    (root / "tools" / "mug_03" / "mug_03_00000004_rgb.jpg").write_bytes(b"\xff\xd8\xff")
    s = summarize(root)
    d = s.to_dict()
    assert d["frames"] == 2 and d["frames_read"] == 1 and len(d["bad_frames"]) == 1
    f = read_frame(root / "tools" / "mug_03" / "mug_03_00000001_rgb.jpg")
    assert d["labelled_pixels"]["grasp"] == int((f.labels == 1).sum())
    assert d["hole_fraction"]["mean"] == pytest.approx(float(np.isnan(f.depth).mean()), abs=1e-4)
    text = format_summary(s)
    assert "mug_03_00000004" in text and "truncated JPEG" in text
    real = summarize(real_sample_dir).to_dict()
    assert real["frames"] == 47 and real["frames_read"] == 47 and len(real["categories"]) == 16
    assert 0.5 < real["depth_m"]["min"] < real["depth_m"]["max"] < 1.5


@pytest.mark.slow
@pytest.mark.subprocess
def test_cli_inspect_and_help(real_sample_dir):
    out = subprocess.run([sys.executable, "-m", "shmp", "inspect", str(real_sample_dir), "--json", "-"],
                         capture_output=True, text=True, check=True)
    d = json.loads(out.stdout)
    assert d["frames"] == 47 and d["bad_frames"] == []
    for cmd in ["generate", "inspect", "train", "predict", "evaluate"]:
        r = subprocess.run([sys.executable, "-m", "shmp", cmd, "--help"], capture_output=True, text=True)
        assert r.returncode == 0 and "usage: shmp " + cmd in r.stdout, (cmd, r.stderr[-500:])
    r = subprocess.run([sys.executable, "-m", "shmp", "inspect", "/nonexistent/ds"], capture_output=True, text=True)
    assert r.returncode == 2 and "dataset folder not found" in r.stderr and "Traceback" not in r.stderr
    # `shmp --help` imports no command module and none of the heavy libraries
    code = ("import sys, contextlib, io\n"
            "from shmp.cli import COMMANDS, main\n"
            "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
            "    main(['--help'])\n"
            "heavy = ('numba', 'sklearn', 'scipy', 'cv2', 'joblib', 'matplotlib')\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in heavy or m in dict(COMMANDS.values())))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "[]", r.stdout


def test_same_labels_same_bytes(tmp_path):
    import time as _time

    f = make_frame()
    a = write_frame(f, tmp_path / "a")
    _time.sleep(1.1)
    b = write_frame(f, tmp_path / "b")
    for kind in ("label", "rank", "depth", "rgb"):
        assert a[kind].read_bytes() == b[kind].read_bytes(), kind


# --------------------------------------------------------------------------- several datasets
def _two_datasets(tmp_path):
    """A 'synthetic' dataset (manifest names a generator) and a 'real' one sharing tool names."""
    from shmp.io import MultiDataset

    cs = load_split("category_split")
    assert {"mug_03", "knife_02", "hammer_02"} <= set(cs.train) and "mug_01" in cs.test
    roots = tmp_path / "synthetic", tmp_path / "real"
    for tool, frames in (("mug_03", [1, 4]), ("knife_02", [1, 4]), ("mug_01", [1])):
        write_tool(roots[0], tool, frames)
    (roots[0] / "manifest.json").write_text(json.dumps({"generator": "test", "all_frames_labelled": True}))
    for tool, frames in (("mug_03", [7]), ("hammer_02", [1]), ("mug_01", [4])):
        write_tool(roots[1], tool, frames, h=40, w=40)  # another frame size
    for r, (w, h) in zip(roots, ((64, 48), (40, 40))):
        (r / "intrinsics.json").write_text(json.dumps(Intrinsics.primesense(w, h).to_dict()))
    return MultiDataset([UMDDataset(r) for r in roots], weights=[1.0, 4.0]), roots


def test_multi_dataset_splits_every_dataset_by_tool_name(tmp_path):
    from types import SimpleNamespace

    from shmp.model.training import training_set

    data, _ = _two_datasets(tmp_path)
    assert [d.synthetic for d in data.datasets] == [True, False]
    train, test = data.split("category_split")
    assert [sorted(d.tools) for d in train.datasets] == [["knife_02", "mug_03"], ["hammer_02", "mug_03"]]
    assert [d.tools for d in test.datasets] == [("mug_01",), ("mug_01",)]
    assert len(train) == 4 + 2 and train.tools == ("knife_02", "mug_03", "hammer_02")
    np.testing.assert_array_equal(train.frame_weight, [1, 1, 1, 1, 4, 4])
    frames = list(train)
    assert [f.id.tool for f in frames] == list(train.groups)
    assert {f.shape for f in frames} == {(48, 64), (40, 40)}
    # the dataset's weight multiplies the sample weight of every superpixel of its frames
    seg = np.array([[0, 0, 1, 1], [0, 0, 1, 2]])
    lab = np.array([[1, 1, 0, 0], [1, 3, 0, 0]], dtype=np.uint8)
    feats = [SimpleNamespace(X=np.zeros((3, 2), np.float32), segments=seg, labels=lab, group=g, name=str(i))
             for i, g in enumerate(train.groups)]
    plain = training_set(feats, np.array([0, 1]), "purity").sample_weight.reshape(len(feats), 3)
    weighted = training_set(feats, np.array([0, 1]), "purity", frame_weight=train.frame_weight)
    np.testing.assert_allclose(weighted.sample_weight.reshape(len(feats), 3), plain * train.frame_weight[:, None])
    # "all" keeps every frame of every dataset
    assert len(data.split("all")[0]) == len(data) == 5 + 3


def test_multi_dataset_augments_real_frames_in_their_tool_group(tmp_path):
    from shmp.io import MultiDataset
    from shmp.model.training import grouped_folds

    data, roots = _two_datasets(tmp_path)
    train, _ = data.split("category_split")
    aug = train.augmented(2, seed=5)
    assert aug.augment == (0, 2) and len(aug) == 4 + 2 * 3  # synthetic frames are not augmented
    assert [aug.source(i)[2] for i in range(4, 10)] == [0, 1, 2, 0, 1, 2]
    np.testing.assert_array_equal(aug.frame_weight, [1] * 4 + [4] * 6)
    assert list(aug.groups[4:]) == ["hammer_02"] * 3 + ["mug_03"] * 3
    frames = list(aug)
    assert [f.id.tool for f in frames] == list(aug.groups)
    assert not np.array_equal(frames[4].rgb, frames[5].rgb) or frames[4].shape != frames[5].shape
    # the same seed gives the same copies, whatever else is selected
    again = MultiDataset([UMDDataset(r) for r in roots], [1.0, 4.0]).select(tools=["mug_03"]).augmented(2, seed=5)
    f1, f2 = again[-1], frames[-1]
    assert f1.shape == f2.shape and np.array_equal(f1.rgb, f2.rgb) and np.array_equal(f1.labels, f2.labels)
    other = train.augmented(2, seed=6)[-1]
    assert other.shape != f2.shape or not np.array_equal(other.rgb, f2.rgb)
    assert train.augmented([1, 0]).augment == (1, 0)
    # the test side of a split never holds copies
    assert aug.split("all")[1].augment == (0, 0)
    # grouped CV: a real frame, its copies and the synthetic frames of the same tool share a fold side
    for tr, te in grouped_folds(aug.groups, 2):
        assert not set(aug.groups[tr]) & set(aug.groups[te])
        assert ("mug_03" in aug.groups[tr]) != ("mug_03" in aug.groups[te])


def test_balanced_weights_give_every_dataset_the_first_ones_total(tmp_path):
    data, _ = _two_datasets(tmp_path)
    train = data.split("category_split")[0].augmented(2)          # 4 synthetic, 2 real x 3
    bal = train.balanced()
    assert bal.augment == train.augment and len(bal) == len(train)
    w = bal.frame_weight
    n_syn = len(train.datasets[0])
    np.testing.assert_allclose(w[:n_syn].sum(), w[n_syn:].sum())
    np.testing.assert_allclose(w[:n_syn], 1.0)


def test_multi_dataset_describes_datasets_and_weights(tmp_path):
    from shmp.io import MultiDataset
    from shmp.io.dataset import data_manifest

    data, roots = _two_datasets(tmp_path)
    one = UMDDataset(roots[0])
    assert MultiDataset([one]).describe() == one.describe() == data_manifest(one)
    assert one.describe() == {"n_frames": 5, "dataset": "synthetic", "tools": ["knife_02", "mug_01", "mug_03"],
                              "manifest": one.manifest}
    train = data.split("category_split")[0].augmented(1)
    d = data_manifest(train)
    json.dumps(d)
    assert d["n_frames"] == len(train) == 4 + 2 * 2
    assert d["tools"] == ["hammer_02", "knife_02", "mug_03"]
    assert [(e["dataset"], e["weight"], e["augment"], e["n_frames"], e["synthetic"]) for e in d["datasets"]] == [
        ("synthetic", 1.0, 0, 4, True), ("real", 4.0, 1, 2, False)]
    assert d["augmentation"]["seed"] == 0 and d["augmentation"]["rotation"] == 30.0
    assert "augmentation" not in data_manifest(data)


def test_multi_dataset_bad_input(tmp_path):
    from shmp.io import MultiDataset
    from shmp.io.multi import check_augment, check_weights

    data, roots = _two_datasets(tmp_path)
    for bad in ([-1.0, 1.0], [0.0, 1.0], [float("nan"), 1.0], ["x", 1.0]):
        with pytest.raises(ConfigError, match="--data-weight must be a positive number"):
            check_weights(bad, 2, "--data-weight")
    with pytest.raises(ConfigError, match="--data-weight: 1 weight"):
        check_weights([1.0], 2, "--data-weight")
    with pytest.raises(ConfigError, match="weights"):
        MultiDataset(data.datasets, weights=[1.0])
    with pytest.raises(ConfigError, match="--augment"):
        check_augment(-1, data.datasets, "--augment")
    with pytest.raises(ConfigError, match="--augment"):
        check_augment([1], data.datasets, "--augment")
    with pytest.raises(ConfigError, match="unknown split"):
        data.split("random")
    # a dataset whose own split file disagrees with the first one's
    (roots[1] / "category_split.txt").write_text("2 mug_03\n1 mug_01\n1 hammer_02\n")
    with pytest.raises(DataError, match="category_split.txt.*one split applies to every dataset"):
        MultiDataset([UMDDataset(r) for r in roots]).split("category_split")
