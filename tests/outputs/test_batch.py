"""Per-frame outputs, parts geometry, input discovery, and `shmp train` / `shmp predict` / `shmp evaluate`."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from shmp.geometry import extract_parts
from shmp.io import Intrinsics
from shmp.io.discover import discover_inputs
from shmp.outputs import LABEL_COLORS, OUTPUT_SUFFIXES, overlay_labels, write_label_png, write_ply, write_proba_npz


def _parse_ply(path):
    """A PLY reader written from the format spec (independent of shmp.io_outputs)."""
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    lines = data[:end].decode("ascii").splitlines()
    assert lines[0] == "ply"
    fmt = lines[1].split()[1]
    n = int([ln for ln in lines if ln.startswith("element vertex")][0].split()[2])
    types = {"float": "<f4", "uchar": "u1"}
    props = [(ln.split()[2], types[ln.split()[1]]) for ln in lines if ln.startswith("property")]
    if fmt == "binary_little_endian":
        return np.frombuffer(data[end:], dtype=np.dtype(props), count=n)
    rows = [r.split() for r in data[end:].decode("ascii").splitlines() if r.strip()]
    out = np.zeros(n, dtype=np.dtype(props))
    for i, (name, _) in enumerate(props):
        out[name] = [float(r[i]) for r in rows]
    return out


@pytest.mark.parametrize("binary", [True, False])
def test_ply_roundtrip(tmp_path, binary):
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(6, 5, 3)).astype(np.float32)
    pts[0, 0] = np.nan
    col = rng.integers(0, 256, size=(6, 5, 3)).astype(np.uint8)
    lab = rng.integers(0, 8, size=(6, 5)).astype(np.uint8)
    p = write_ply(tmp_path / "c.ply", pts, col, lab, binary=binary)
    v = _parse_ply(p)
    keep = np.all(np.isfinite(pts.reshape(-1, 3)), 1)
    assert len(v) == keep.sum() == 29
    got = np.stack([v["x"], v["y"], v["z"]], 1)
    assert np.allclose(got, pts.reshape(-1, 3)[keep], atol=1e-5)
    assert np.array_equal(v["label"], lab.ravel()[keep])
    assert np.array_equal(np.stack([v["red"], v["green"], v["blue"]], 1), col.reshape(-1, 3)[keep])


def test_label_png_proba_npz_and_overlay(tmp_path):
    lab = np.zeros((40, 50), np.uint8)
    lab[20:30, 20:40] = 3
    lab[5:8, 45:48] = 7
    write_label_png(tmp_path / "l.png", lab)
    back = cv2.imread(str(tmp_path / "l.png"), cv2.IMREAD_UNCHANGED)
    assert back.dtype == np.uint8 and np.array_equal(back, lab)
    P = np.random.default_rng(1).dirichlet(np.ones(8), size=(40, 50)).astype(np.float32)
    write_proba_npz(tmp_path / "p.npz", P)
    with np.load(tmp_path / "p.npz", allow_pickle=False) as z:
        assert z["proba"].dtype == np.float16 and np.allclose(z["proba"], P, atol=1e-3)
    rgb = np.full((40, 50, 3), 100, np.uint8)
    ov = overlay_labels(rgb, lab, alpha=0.5, legend=False)
    assert np.array_equal(ov[lab == 0], rgb[lab == 0])
    expect = np.rint(0.5 * 100 + 0.5 * LABEL_COLORS[3].astype(float))
    assert np.array_equal(ov[25, 25], expect.astype(np.uint8))
    assert len({tuple(c) for c in LABEL_COLORS}) == 8


def test_parts_of_a_tilted_plane():
    # a plane z = 1 + 0.5 x seen by a pinhole camera; one rectangle of label 2
    h, w = 60, 80
    K = Intrinsics(100.0, 100.0, 39.5, 29.5)
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    # ray (x, y, 1) * z with z = 1 / (1 - 0.5 x') so that Z = 1 + 0.5 X
    xr, yr = (u - K.cx) / K.fx, (v - K.cy) / K.fy
    z = 1.0 / (1.0 - 0.5 * xr)
    pts = np.stack([xr * z, yr * z, z], -1)
    n = np.array([0.5, 0.0, -1.0]) / np.linalg.norm([0.5, 0.0, -1.0])
    normals = np.broadcast_to(n, pts.shape).copy()
    labels = np.zeros((h, w), np.uint8)
    labels[20:40, 10:70] = 2
    labels[0:2, 0:2] = 5  # below min_pixels
    P = np.zeros((h, w, 8))
    P[..., 2] = 0.7
    P[..., 0] = 0.3
    parts = extract_parts(labels, pts, normals, P, K, min_pixels=10)
    assert len(parts) == 1
    p = parts[0]
    sel = labels == 2
    assert p.label == 2 and p.name == "cut" and p.n_pixels == sel.sum() == 1200
    assert np.allclose(p.centroid, pts[sel].mean(0))
    # the long side runs along the plane's x direction
    d = np.array([1.0, 0.0, 0.5]) / np.linalg.norm([1.0, 0.0, 0.5])
    assert abs(abs(p.principal_axis @ d) - 1) < 1e-3
    assert np.allclose(np.abs(p.mean_normal), np.abs(n))
    assert p.confidence == pytest.approx(0.7)
    # surface area against the exact area of the pixel footprints on the plane
    ref = np.sum((pts[sel, 2] / K.fx) * (pts[sel, 2] / K.fy)
                 / np.abs(np.sum(normals[sel] * pts[sel] / np.linalg.norm(pts[sel], axis=1)[:, None], 1)))
    assert p.area_m2 == pytest.approx(ref)
    # extent along the axis: the 2..98 percentile spread of the rectangle's length
    proj = (pts[sel] - p.centroid) @ p.principal_axis
    assert p.extent[0] == pytest.approx(np.percentile(proj, 98) - np.percentile(proj, 2))
    js = p.to_dict()
    json.dumps(js, allow_nan=False)
    assert js["name"] == "cut"


def test_discover_inputs_naming(tmp_path):
    (tmp_path / "a").mkdir()
    for name in ["x_rgb.jpg", "x_depth.png", "y.png", "y_depth.png", "lonely.jpg", "x_label.png"]:
        (tmp_path / "a" / name).write_bytes(b"0")
    (tmp_path / "b" / "rgb").mkdir(parents=True)
    (tmp_path / "b" / "depth").mkdir()
    (tmp_path / "b" / "rgb" / "z.png").write_bytes(b"0")
    (tmp_path / "b" / "depth" / "z.png").write_bytes(b"0")
    items = discover_inputs([tmp_path / "a", tmp_path / "b", tmp_path / "missing.jpg"])
    got = {(i.stem, i.depth.name if i.depth else None, i.error is None) for i in items}
    assert ("x", "x_depth.png", True) in got
    assert ("y", "y_depth.png", True) in got
    assert ("z", "z.png", True) in got
    assert ("lonely", None, False) in got
    assert ("missing", None, False) in got
    assert len(items) == 5  # x_depth.png, y_depth.png, x_label.png, depth/z.png are not colour inputs


# ---------------------------------------------------------------------------
# end to end on the tiny synthetic preset
# ---------------------------------------------------------------------------
@pytest.mark.slow
def test_train_cli_writes_a_loadable_model(model_file, tiny_dataset):
    from shmp.io.splits import load_split
    from shmp.model import SHMP

    m = SHMP.load(model_file)
    meta = m.model_meta_
    assert meta["data"]["split"] == "category_split"
    train_tools = set(load_split("category_split", tiny_dataset).train)
    assert set(meta["data"]["tools"]) <= train_tools
    assert m.crf_weight_ == pytest.approx(0.1)
    assert meta["params"]["hmp_preset"] == "tiny"


def _real_copy(tiny_dataset, dst, tools=("mug_03", "knife_02", "mug_01")):
    """Some tools of the tiny preset as a second, 'real' dataset (no manifest.json)."""
    for t in tools:
        shutil.copytree(tiny_dataset / "tools" / t, dst / "tools" / t)
    shutil.copy(tiny_dataset / "intrinsics.json", dst / "intrinsics.json")
    return dst


@pytest.mark.slow
def test_train_cli_on_two_datasets_with_weights_and_augmentation(tiny_dataset, tmp_path):
    from shmp.cli import main
    from shmp.io.splits import load_split
    from shmp.model import SHMP

    real = _real_copy(tiny_dataset, tmp_path / "real")
    out = tmp_path / "both.npz"
    rc = main(["train", "--data", str(tiny_dataset), "--data", str(real), "--data-weight", "1", "--data-weight", "2.5",
               "--augment", "1", "--split", "category_split", "--out", str(out), "--preset", "tiny",
               "--n-segments", "60", "--max-frames-per-tool", "1", "--crf-weight", "0.1", "--quiet"])
    assert rc == 0
    data = SHMP.load(out).model_meta_["data"]
    train_tools = set(load_split("category_split", tiny_dataset).train)
    synthetic, copy = data["datasets"]
    assert (synthetic["data_root"], synthetic["weight"], synthetic["augment"], synthetic["synthetic"]) == (
        tiny_dataset.name, 1.0, 0, True)
    assert (copy["data_root"], copy["weight"], copy["augment"], copy["synthetic"]) == ("real", 2.5, 1, False)
    assert copy["tools"] == ["knife_02", "mug_03"] and set(synthetic["tools"]) <= train_tools
    assert synthetic["n_frames"] == len(synthetic["tools"]) and copy["n_frames"] == 2
    assert data["n_frames"] == synthetic["n_frames"] + 2 * 2
    assert set(data["tools"]) == set(synthetic["tools"]) | set(copy["tools"])
    assert data["split"] == "category_split" and "data_root" not in data


@pytest.mark.parametrize("extra, option", [
    (["--data-weight", "1"], "--data-weight"),
    (["--data-weight", "1", "--data-weight", "-2"], "--data-weight"),
    (["--data-weight", "1", "--data-weight", "inf"], "--data-weight"),
    (["--augment", "-1"], "--augment"),
    (["--split", "random"], "--split"),
    (["--split", "fold:12"], "--split"),
])
def test_train_cli_bad_options_exit_2(tiny_dataset, tmp_path, capsys, extra, option):
    from shmp.cli import main

    real = _real_copy(tiny_dataset, tmp_path / "real", tools=("mug_03",))
    argv = ["train", "--data", str(tiny_dataset), "--data", str(real), "--split", "category_split",
            "--out", str(tmp_path / "m.npz"), "--quiet"] + extra
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert option in err and "Traceback" not in err
    assert not (tmp_path / "m.npz").exists()


def _broken_folder(tiny_dataset, dst):
    """Three good frames and three broken ones in a plain folder."""
    src = sorted((tiny_dataset / "tools").glob("*/*_rgb.jpg"))[:4]
    dst.mkdir()
    for r in src[:3]:
        shutil.copy(r, dst / r.name)
        shutil.copy(str(r).replace("_rgb.jpg", "_depth.png"), dst / r.name.replace("_rgb.jpg", "_depth.png"))
    # truncated JPEG
    data = src[3].read_bytes()
    (dst / "trunc_rgb.jpg").write_bytes(data[: len(data) // 2])
    shutil.copy(str(src[3]).replace("_rgb.jpg", "_depth.png"), dst / "trunc_depth.png")
    # missing depth partner
    shutil.copy(src[3], dst / "nodepth_rgb.jpg")
    # wrong-size depth
    shutil.copy(src[3], dst / "small_rgb.jpg")
    cv2.imwrite(str(dst / "small_depth.png"), np.full((10, 10), 800, np.uint16))
    return [r.name[: -len("_rgb.jpg")] for r in src[:3]]


def test_predict_batch_with_broken_inputs(model_file, tiny_dataset, tmp_path, capsys):
    from shmp.cli import main
    from shmp.io.discover import output_name

    good = _broken_folder(tiny_dataset, tmp_path / "in")
    names = {stem: output_name(tmp_path / "in" / f"{stem}_rgb.jpg") for stem in good}
    out = tmp_path / "out"
    rc = main(["predict", "--model", str(model_file), "--input", str(tmp_path / "in"), "--out", str(out),
               "--quiet"])
    assert rc == 1  # some inputs failed, the others are done
    for stem, name in names.items():
        assert name.startswith(stem + "-")
        for suf in list(OUTPUT_SUFFIXES.values()) + ["_record.json"]:
            assert (out / f"{name}{suf}").is_file(), f"{name}{suf}"
        lab = cv2.imread(str(out / f"{name}_label.png"), cv2.IMREAD_UNCHANGED)
        v = _parse_ply(out / f"{name}.ply")
        assert len(v) > 0 and lab.max() < 8
        assert np.all((v["z"] > 0.3) & (v["z"] < 2.0))  # metres
        assert set(np.unique(v["label"])) <= set(np.unique(lab))
        with np.load(out / f"{name}_proba.npz", allow_pickle=False) as z:
            assert z["proba"].shape == lab.shape + (8,)
        parts = json.loads((out / f"{name}_parts.json").read_text())
        assert parts["stem"] == stem and parts["name"] == name and isinstance(parts["parts"], list)
    errors = json.loads((out / "errors.json").read_text())
    bad = {e["stem"]: e["error"] for e in errors}
    assert set(bad) == {"trunc", "nodepth", "small"}
    assert "truncated" in bad["trunc"].lower()
    assert "depth" in bad["nodepth"].lower()
    assert "10x10" in bad["small"]
    assert (out / "failures.txt").read_text().count("\n") == 3
    summary = json.loads((out / "summary.json").read_text())
    assert summary["counts"] == {"labelled": 3, "up to date": 0, "failed": 3, "not run": 0}
    assert not list(out.glob(".*.part"))  # no temporary files left

    # a rerun skips the finished frames (their files are not rewritten)
    first = names[good[0]]
    mtimes = {p: p.stat().st_mtime_ns for p in out.glob(f"{first}*")}
    rc = main(["predict", "--model", str(model_file), "--input", str(tmp_path / "in"), "--out", str(out),
               "--quiet"])
    assert rc == 1
    assert {p: p.stat().st_mtime_ns for p in out.glob(f"{first}*")} == mtimes
    assert "3 already done" in capsys.readouterr().err
    # --overwrite redoes them, with the same result
    before = (out / f"{first}_label.png").read_bytes()
    rc = main(["predict", "--model", str(model_file), "--input", str(tmp_path / "in" / f"{good[0]}_rgb.jpg"),
               "--out", str(out), "--overwrite", "--quiet"])
    assert rc == 0
    assert (out / f"{first}_label.png").read_bytes() == before
    assert json.loads((out / "errors.json").read_text()) == []


@pytest.mark.slow
def test_predict_parallel_matches_serial(model_file, tiny_dataset, tmp_path):
    from shmp.cli import main

    tool = sorted((tiny_dataset / "tools").iterdir())[0]
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["predict", "--model", str(model_file), "--input", str(tool), "--out", str(a), "--quiet"]) == 0
    assert main(["predict", "--model", str(model_file), "--input", str(tool), "--out", str(b), "--quiet",
                 "--jobs", "2"]) == 0
    la = sorted(p.name for p in a.glob("*_label.png"))
    assert la and la == sorted(p.name for p in b.glob("*_label.png"))
    for n in la:
        assert (a / n).read_bytes() == (b / n).read_bytes()


@pytest.mark.slow
def test_predict_and_evaluate_roi_option(tiny_dataset, tmp_path):
    """--roi support-plane: outside the region every pixel is background, inside the labels are the whole
    frame's; the setting is part of the record (a rerun with another --roi redoes the frames). The shipped
    model (the tiny test model labels everything background)."""
    from shmp.cli import main
    from shmp.core.errors import ConfigError
    from shmp.geometry import backproject, clean_depth, support_plane_roi
    from shmp.io import read_frame
    from shmp.model import load_estimator
    from shmp.model.prediction import with_roi
    from shmp.resources import SHMP_MODEL

    tool = sorted((tiny_dataset / "tools").iterdir())[0]
    a, b = tmp_path / "a", tmp_path / "b"
    shmp = ["--model", str(SHMP_MODEL)]
    assert main(["predict", "--input", str(tool), "--out", str(a), "--quiet", *shmp, "--roi", "none"]) == 0
    assert main(["predict", "--input", str(tool), "--out", str(b), "--quiet", *shmp,
                 "--roi", "support-plane"]) == 0
    rec = json.loads(next(b.glob("*_record.json")).read_text())
    assert rec["settings"]["roi"] == "support-plane" and rec["region"] == "support-plane"
    assert json.loads(next(a.glob("*_record.json")).read_text())["region"] == "whole-frame"
    model = with_roi(load_estimator(SHMP_MODEL), "support-plane")
    for rec_file in sorted(b.glob("*_record.json")):
        rec = json.loads(rec_file.read_text())
        intr = Intrinsics.from_json(rec["settings"]["intrinsics"]["source"])
        frame = read_frame(rec["inputs"]["rgb"]["path"], rec["inputs"]["depth"]["path"], intrinsics=intr,
                           load_labels=False)
        roi = support_plane_roi(backproject(clean_depth(frame.depth)[0], frame.intrinsics), frame.rgb)
        name = rec_file.name[: -len("_record.json")]
        p_roi = np.load(b / f"{name}_proba.npz")["proba"].astype(np.float32)
        p_all = np.load(a / f"{name}_proba.npz")["proba"].astype(np.float32)
        pred = model.predict_frame(frame)
        # what --roi wrote is the ROI model's map, cast to float16 as a whole (the cast per superpixel is exact)
        np.testing.assert_array_equal(np.load(b / f"{name}_proba.npz")["proba"], pred.proba.astype(np.float16))
        ff = model.extract(frame)
        coded = ff.active[ff.segments]
        assert 0 < roi.mean() < 0.5 and roi[coded].mean() > 0 and coded[roi].mean() > 0.9
        # outside the coded superpixels: certain background; the whole frame's model is not that sure
        # everywhere there (its sharp temperature rounds many float16 values to 1)
        assert (p_roi[..., 0] == 1.0)[~coded].all() and (p_all[..., 0] == 1.0)[~coded].mean() < 0.9
    # the whole-frame outputs are not "up to date" for --roi support-plane
    out = main(["predict", "--input", str(tool), "--out", str(a), "--quiet", *shmp,
                "--roi", "support-plane"])
    assert out == 0 and json.loads(next(a.glob("*_record.json")).read_text())["settings"]["roi"] == "support-plane"
    ev = tmp_path / "ev"
    assert main(["evaluate", "--model", str(SHMP_MODEL), "--data", str(tiny_dataset), "--out", str(ev),
                 "--max-frames", "2", "--no-progress", "--roi", "support-plane"]) == 0
    with pytest.raises(ConfigError, match="--roi"):
        with_roi(type("SRFLike", (), {"get_params": lambda self: {"n_trees": 8}})(), "support-plane")


def test_roi_defaults_auto_for_train_predict_and_evaluate_and_the_experiments_keep_theirs():
    """shmp train, predict and evaluate take --roi auto by default (stored as "auto" by train); the
    experiments' auto is the support plane at the thesis architecture only (the thesis's tables score
    whole frames); an SRF model given auto labels the whole frame, given support-plane refuses."""
    import argparse

    from shmp.cli import evaluate, predict, train
    from shmp.core.errors import ConfigError
    from shmp.core.options import experiment_roi, train_roi
    from shmp.model.prediction import with_roi

    for mod, argv in ((train, ["--data", "d", "--split", "all", "--out", "m.npz"]),
                      (predict, ["--input", "x", "--out", "o"]),
                      (evaluate, ["--model", "m.npz", "--data", "d", "--out", "o"])):
        p = argparse.ArgumentParser()
        mod.add_arguments(p)
        assert p.parse_args(argv).roi == "auto"
    assert train_roi("auto") == "auto" and train_roi("none") is None and train_roi("support-plane") == "support-plane"
    assert experiment_roi("auto", "thesis") == "support-plane" and experiment_roi("auto", "demo") is None
    assert experiment_roi("none", "thesis") is None and experiment_roi("support-plane", "tiny") == "support-plane"
    srf = type("SRFLike", (), {"get_params": lambda self: {"n_trees": 8}})()
    assert with_roi(srf, "auto") is srf
    with pytest.raises(ConfigError, match="--roi"):
        with_roi(srf, "support-plane")


def test_predict_refuses_bad_model(tmp_path, tiny_dataset, capsys):
    from shmp.cli import main

    (tmp_path / "bad.npz").write_bytes(b"PK\x03\x04 not really")
    rc = main(["predict", "--model", str(tmp_path / "bad.npz"), "--input", str(tiny_dataset), "--out",
               str(tmp_path / "o")])
    assert rc == 2
    assert "bad.npz" in capsys.readouterr().err


@pytest.mark.slow
def test_evaluate_cli_matches_the_library(model_file, tiny_dataset, tmp_path):
    from shmp.cli import main
    from shmp.experiments.evaluate import evaluate_model

    out = tmp_path / "ev"
    rc = main(["evaluate", "--model", str(model_file), "--data", str(tiny_dataset), "--split", "category_split",
               "--out", str(out), "--max-frames", "4", "--overlays", "1", "--no-progress"])
    assert rc == 0
    d = json.loads((out / "metrics.json").read_text())
    assert d["n_frames"] == 4 and d["split"] == "category_split" and d["bad_frames"] == []
    assert (out / "report.md").is_file() and (out / "per_frame.csv").is_file()
    assert len(list(out.glob("overlay_*.png"))) == 1
    ev, examples, bad = evaluate_model(model_file, tiny_dataset, "category_split", max_frames=4, progress=False)
    assert ev.to_dict()["mean"] == d["mean"] and examples == [] and bad == []


def test_evaluate_reissues_worker_warnings_once(model_file, tiny_dataset, tmp_path):
    from shmp.experiments.evaluate import evaluate_model

    root = tmp_path / "no_intrinsics"
    shutil.copytree(tiny_dataset, root)
    (root / "intrinsics.json").unlink()  # 160x120 frames: each task's dataset warns about the default
    with pytest.warns(UserWarning, match="no intrinsics.json") as caught:
        ev, _, _ = evaluate_model(model_file, root, "category_split", max_frames=3, progress=False)
    assert ev.to_dict()["n_frames"] == 3
    assert sum("no intrinsics.json" in str(w.message) for w in caught) == 1
