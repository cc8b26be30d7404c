"""Model files (no pickle, verified) and the SHMP estimator end to end on the tiny preset."""

from __future__ import annotations

import io
import json
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest

from shmp.core.errors import ConfigError, ModelFileError
from shmp.io.modelfile import FORMAT_VERSION, _archive_bytes, _canonical_json, content_hash, load_model, save_model

REPO = Path(__file__).resolve().parents[2]


def _arrays():
    rng = np.random.default_rng(0)
    return {"hmp/D0": rng.normal(size=(5, 4)).astype(np.float32), "svm/coef": rng.normal(size=(3, 7)),
            "columns": np.arange(7, dtype=np.int64), "flag": np.array([True, False])}


def test_roundtrip_and_plain_numpy_load(tmp_path):
    p = tmp_path / "m.npz"
    meta = {"params": {"C": 1.0, "features": ["depth"]}, "data": {"n_frames": 3}}
    digest = save_model(p, _arrays(), meta)
    arrays, got = load_model(p)
    for k, v in _arrays().items():
        assert arrays[k].dtype == v.dtype and np.array_equal(arrays[k], v)
    assert got["params"] == meta["params"] and got["format_version"] == FORMAT_VERSION
    assert got["content_sha256"] == digest == content_hash(arrays, got)
    # numpy alone reads it without pickle
    with np.load(p, allow_pickle=False) as z:
        assert set(z.files) == {"__meta__", *_arrays()}
        assert json.loads(z["__meta__"].tobytes())["format"] == "shmp-model"


def test_same_content_same_bytes(tmp_path):
    save_model(tmp_path / "a.npz", _arrays(), {"x": 1})
    save_model(tmp_path / "b.npz", dict(reversed(list(_arrays().items()))), {"x": 1})
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()


@pytest.mark.parametrize("where", [0.02, 0.3, 0.5, 0.75, 0.98])
def test_flipped_byte_is_refused(tmp_path, where):
    p = tmp_path / "m.npz"
    save_model(p, _arrays(), {"x": 1})
    data = bytearray(p.read_bytes())
    i = int(where * (len(data) - 1))
    data[i] ^= 0x01
    p.write_bytes(bytes(data))
    with pytest.raises(ModelFileError) as e:
        load_model(p)
    assert str(p) in str(e.value)


def test_every_single_byte_flip_is_refused(tmp_path):
    p = tmp_path / "m.npz"
    save_model(p, {"a": np.arange(3, dtype=np.int16)}, {"x": 1})
    orig = p.read_bytes()
    for i in range(len(orig)):
        data = bytearray(orig)
        data[i] ^= 0x10
        p.write_bytes(bytes(data))
        with pytest.raises(ModelFileError):
            load_model(p)


def _rewrite_meta(p, change):
    """Rewrite the metadata, keeping a *valid* hash, to test the version check."""
    arrays, meta = load_model(p)
    change(meta)
    meta["content_sha256"] = content_hash(arrays, meta)
    p.write_bytes(_archive_bytes(arrays, meta))


def test_wrong_version_and_format_are_refused(tmp_path):
    p = tmp_path / "m.npz"
    save_model(p, _arrays(), {"x": 1})
    _rewrite_meta(p, lambda m: m.update(format_version=FORMAT_VERSION + 1))
    with pytest.raises(ModelFileError, match="version"):
        load_model(p)
    save_model(p, _arrays(), {"x": 1})
    _rewrite_meta(p, lambda m: m.update(format="something-else"))
    with pytest.raises(ModelFileError, match="format"):
        load_model(p)


def test_altered_content_with_stale_hash_is_refused(tmp_path):
    p = tmp_path / "m.npz"
    save_model(p, _arrays(), {"x": 1})
    arrays, meta = load_model(p)
    arrays["svm/coef"] = arrays["svm/coef"] + 1.0
    p.write_bytes(_archive_bytes(arrays, meta))  # well-formed zip, old hash
    with pytest.raises(ModelFileError, match="hash"):
        load_model(p)


def test_missing_and_foreign_files_are_refused(tmp_path):
    with pytest.raises(ModelFileError, match="not found"):
        load_model(tmp_path / "nope.npz")
    (tmp_path / "t.npz").write_text("hello")
    with pytest.raises(ModelFileError, match="not an"):
        load_model(tmp_path / "t.npz")
    np.savez(tmp_path / "plain.npz", a=np.arange(3))
    with pytest.raises(ModelFileError, match="__meta__"):
        load_model(tmp_path / "plain.npz")
    # an object array (what pickle would carry) is refused on load, not unpickled
    bio = io.BytesIO()
    with zipfile.ZipFile(bio, "w") as zf:
        b = io.BytesIO()
        np.lib.format.write_array(b, np.array([{"evil": 1}], dtype=object), allow_pickle=True)
        zf.writestr("a.npy", b.getvalue())
        zf.writestr("__meta__.npy", _npy(np.frombuffer(_canonical_json({"format": "shmp-model"}), np.uint8)))
    (tmp_path / "obj.npz").write_bytes(bio.getvalue())
    with pytest.raises(ModelFileError):
        load_model(tmp_path / "obj.npz")


def _npy(a):
    b = io.BytesIO()
    np.lib.format.write_array(b, a)
    return b.getvalue()


def test_save_refuses_object_arrays(tmp_path):
    with pytest.raises(ModelFileError):
        save_model(tmp_path / "m.npz", {"a": np.array(["x", None], dtype=object)}, {})


# ---------------------------------------------------------------------------
# the estimator
# ---------------------------------------------------------------------------
def test_public_names():
    import shmp
    import shmp.core.features
    from shmp.model import SHMP, FrameFeatures, default_model_path, extract_frame_features, resolve_features

    assert shmp.SHMP is SHMP and "SHMP" in dir(shmp)
    assert resolve_features is shmp.core.features.resolve_features
    assert callable(extract_frame_features) and FrameFeatures.__module__ == "shmp.model.frame_features"
    # the shipped CNN with PyTorch (these tests have it), the shipped S-HMP model without
    assert default_model_path().name == "cnn.npz"


def test_without_pytorch_the_default_model_is_the_shipped_shmp_one(monkeypatch):
    import importlib.util

    from shmp.model import SHMP, default_model_path, load_estimator
    from shmp.resources import CNN_MODEL, SHMP_MODEL

    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "torch" else find_spec(name, *a))
    assert default_model_path() == SHMP_MODEL and isinstance(load_estimator(default_model_path()), SHMP)
    assert CNN_MODEL.is_file()


@pytest.mark.slow
@pytest.mark.subprocess
def test_import_shmp_is_light():
    import subprocess
    import sys

    code = ("import sys, shmp; heavy = [m for m in ('shmp.model', 'sklearn', 'numba') if m in sys.modules]; "
            "assert not heavy, heavy; from shmp import SHMP; assert 'shmp.model' in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_shipped_default_model_loads():
    from shmp.model import SHMP
    from shmp.resources import SHMP_MODEL

    m = SHMP.load(SHMP_MODEL)
    assert m.model_meta_["model"] == "SHMP" and m.kinds_ == ("gray", "depth", "normal", "curvature")
    assert m.classifier_.n_features_in_ == len(m.columns_) and m.crf_weight_ >= 0
    # README: the SVM on synthetic frames, its temperature refitted on the shipped real frames (make default-model)
    data = m.model_meta_["data"]
    assert data["recalibration"]["criterion"] == "fw" and data["recalibration"]["temperature"] == m.classifier_.temperature_
    assert data["calibration_data"]["n_frames"] == 47 * 5


def test_resolve_features():
    from shmp.model import resolve_features

    assert resolve_features("all") == ("gray", "depth", "normal", "curvature")
    assert resolve_features("appearance") == ("rgb", "gray")
    assert resolve_features("geometry") == ("depth", "normal", "curvature")
    assert resolve_features("depth,normal") == ("depth", "normal")
    assert resolve_features(["curvature", "depth", "depth"]) == ("curvature", "depth")
    with pytest.raises(ConfigError):
        resolve_features("colour")


def test_get_set_params():
    from shmp.model import SHMP

    m = SHMP(features="geometry", crf=False)
    assert m.get_params()["features"] == "geometry"
    m.set_params(crf_weight=0.5)
    assert m.crf_weight == 0.5
    with pytest.raises(ConfigError):
        SHMP(crf_weight="often")._validate()


@pytest.fixture(scope="module")
def tiny_split(tiny_dataset):
    from shmp.io.dataset import UMDDataset

    ds = UMDDataset(tiny_dataset, include_clutter=False)
    tools = ds.tools
    # one view of each of 12 tools (bowls, cups, hammers, knives, ladles, mallets) to train,
    # two unseen tools to test: small enough to keep this file fast
    train = ds.select(tools[:12]).subsample(per_tool=1)
    test = ds.select(tools[12:14]).subsample(per_tool=1)
    return train, test


@pytest.fixture(scope="module")
def fitted(tiny_split):
    from shmp.model import SHMP

    train, _ = tiny_split
    # 60 superpixels on the 160x120 tiny frames; every layer's codes: the top layers alone see 16 and 36
    # pixels, a quarter of a tiny frame, which a crop's 12-pixel margin cuts (see the crop test)
    # a fixed CRF weight: on 12 tiny frames the grouped CV (background-excluded accuracy, Table 2.2's measure)
    # picks w = 0, and these tests are about what the CRF does (its choice is tested in test_crf and below)
    m = SHMP(hmp_preset="tiny", n_segments=60, segment_reference=(120, 160), crf=True, crf_weight=0.3, cv=2,
             feature_layers="all", progress=False, random_state=0)
    m.fit(train, manifest={"split": "test"})
    return m


def _crop(frame, x0, y0, x1, y1):
    from shmp.io import Frame

    return Frame(frame.rgb[y0:y1, x0:x1].copy(), frame.depth[y0:y1, x0:x1].copy(), frame.intrinsics.cropped(x0, y0),
                 frame.labels[y0:y1, x0:x1].copy(), None, frame.id)


def _crop_agreement(model, ds, tools):
    """Per tool: fraction of tool pixels where a crop around the tool is labelled as the full frame."""
    out = []
    for tool in tools:
        fr = ds.load_labelled(ds.select([tool]).records[0])
        h, w = fr.labels.shape
        ys, xs = np.nonzero(fr.labels)
        y0, y1 = max(0, ys.min() - 12), min(h, ys.max() + 13)
        x0, x1 = max(0, xs.min() - 12), min(w, xs.max() + 13)
        full = model.predict(fr)[y0:y1, x0:x1]
        crop = model.predict(_crop(fr, x0, y0, x1, y1))
        out.append(float((full == crop)[fr.labels[y0:y1, x0:x1] > 0].mean()))
    return np.array(out)


@pytest.mark.slow
def test_crop_is_labelled_like_the_same_region_of_the_full_frame(fitted, tiny_dataset):
    """A native crop with shifted intrinsics gets superpixels of the full frame's size, hence its labels
    (the median tool: one tool of eight may flip its whole crop either way)."""
    from shmp.io import UMDDataset

    ds = UMDDataset(tiny_dataset, include_clutter=False)
    tools = ds.tools[12:20]                       # never seen in training
    scaled = _crop_agreement(fitted, ds, tools)
    per_frame = _crop_agreement(clone_fitted(fitted, segment_reference=None), ds, tools)
    assert np.median(scaled) >= 0.9 and scaled.mean() >= 0.75, scaled
    assert np.median(scaled) > np.median(per_frame) + 0.1, (scaled, per_frame)
    assert (scaled >= per_frame - 1e-9).sum() >= 6, (scaled, per_frame)


def clone_fitted(model, **params):
    """The fitted ``model`` with other (inference-time) parameters."""
    import copy

    m = copy.copy(model)
    return m.set_params(**params)


def test_segment_count_follows_the_frame_size(fitted, tiny_split):
    _, test = tiny_split
    fr = test[0]
    full = fitted.extract(fr)
    crop = fitted.extract(_crop(fr, 0, 0, 80, 60))           # a quarter of the frame
    n_full, n_crop = full.segments.max() + 1, crop.segments.max() + 1
    assert 0.15 < n_crop / n_full < 0.4                        # about a quarter (SLIC merges a few)


def test_crf_marginals_are_the_scored_maps(fitted, tiny_split):
    from shmp.classify import unaries_from_proba
    from shmp.crf import crf_marginals

    _, test = tiny_split
    ff = fitted.extract(test[0])
    P, c = fitted.predict_features(ff)
    P_svm = fitted.classifier_.predict_proba(np.asarray(ff.X)[:, fitted.columns_])
    assert fitted.crf_weight_ > 0
    expect = crf_marginals(unaries_from_proba(P_svm), np.asarray(ff.graph.edges), ff.weights, fitted.crf_weight_,
                           init=P_svm)
    np.testing.assert_allclose(P, expect)
    np.testing.assert_allclose(P.sum(axis=1), 1.0)
    P_off, c_off = clone_fitted(fitted, crf_proba=False).predict_features(ff)
    np.testing.assert_array_equal(c, c_off)                    # the labels are the CRF's either way
    np.testing.assert_allclose(P_off, P_svm)


def test_frame_weight_scales_superpixel_weights(tiny_split):
    from shmp.model.training import training_set

    train, _ = tiny_split
    from shmp.model import SHMP

    m = SHMP(hmp_preset="tiny", n_segments=60, segment_reference=(120, 160), progress=False, random_state=0)
    m.fit_encoder([train[0], train[1]])
    feats = m.extract_all([train[0], train[1]])
    cols = np.arange(feats[0].X.shape[1])
    base = training_set(feats, cols)
    weighted = training_set(feats, cols, frame_weight=[1.0, 3.0])
    b = base.bounds
    np.testing.assert_allclose(weighted.sample_weight[:b[1]], base.sample_weight[:b[1]])
    np.testing.assert_allclose(weighted.sample_weight[b[1]:], 3.0 * base.sample_weight[b[1]:])
    with pytest.raises(ConfigError, match="frame_weight"):
        training_set(feats, cols, frame_weight=[1.0])
    with pytest.raises(ConfigError, match="frame_weight"):
        training_set(feats, cols, frame_weight=[1.0, -1.0])


def test_model_file_of_format_1_is_refused_with_a_message_to_retrain(fitted, tmp_path):
    """A format-1 model file is refused: the message names the file and says to retrain it."""
    from shmp.model import SHMP, load_estimator

    path = tmp_path / "m.npz"
    fitted.save(path)
    again = SHMP.load(path)
    assert again.segment_reference == (120, 160) and again.crf_proba is True
    _rewrite_meta(path, lambda m: m.update(format_version=1))
    for load in (SHMP.load, load_estimator):
        with pytest.raises(ModelFileError) as e:
            load(path)
        assert e.value.path == str(path)
        assert str(e.value).startswith(f"{path}: ") and "version 1" in str(e.value) and "retrain" in str(e.value)


def test_fit_predict_shapes_and_probabilities(fitted, tiny_split):
    from shmp.core.labels import N_CLASSES

    _, test = tiny_split
    frame = test[0]
    pred = fitted.predict_frame(frame)
    lab, P = pred.labels, pred.proba
    assert np.array_equal(fitted.predict(frame), lab)
    assert lab.dtype == np.uint8 and lab.shape == frame.shape
    assert P.dtype == np.float32 and P.shape == frame.shape + (N_CLASSES,)
    assert np.allclose(P.sum(-1), 1.0, atol=1e-5)
    assert lab.max() < N_CLASSES
    assert fitted.crf_weight_ == 0.3 and fitted.crf_grid_ is None  # fixed, not chosen
    # every pixel of a superpixel has the same label and probabilities
    assert np.array_equal(pred.labels, pred.segment_labels[pred.segments].astype(np.uint8))
    # the CRF labelling never has a higher energy than the SVM's argmax
    from shmp.classify import unaries_from_proba
    from shmp.crf import energy, pairwise_weights

    ff = fitted.extract(frame)
    U = unaries_from_proba(pred.segment_proba)
    wts = pairwise_weights(ff.graph)
    e_crf = energy(pred.segment_labels, U, ff.graph.edges, wts, fitted.crf_weight_)
    e_svm = energy(U.argmin(1), U, ff.graph.edges, wts, fitted.crf_weight_)
    assert e_crf <= e_svm + 1e-9


def test_learns_something_on_training_frames(fitted, tiny_split):
    from shmp.evaluation.metrics import class_accuracy

    train, _ = tiny_split
    accs = [class_accuracy(fitted.predict(f), f.labels, include_background=True) for f in list(train)[:4]]
    # far above the 1/8 of guessing (the SVM saw these frames)
    assert np.nanmean(accs) > 0.4


def test_save_load_same_predictions_and_bytes(fitted, tiny_split, tmp_path):
    from shmp.model import SHMP

    _, test = tiny_split
    p1, p2 = tmp_path / "a.npz", tmp_path / "b.npz"
    d1 = fitted.save(p1)
    loaded = SHMP.load(p1)
    assert loaded.save(p2) == d1
    assert p1.read_bytes() == p2.read_bytes()
    for f in list(test)[:2]:
        a, b = fitted.predict_frame(f), loaded.predict_frame(f)
        assert np.array_equal(a.labels, b.labels)
        assert np.array_equal(a.proba, b.proba)
    meta = loaded.model_meta_
    assert meta["params"]["hmp_preset"] == "tiny"
    assert meta["data"]["split"] == "test" and meta["data"]["n_frames"] > 0


@pytest.mark.slow
def test_same_seed_same_model_bytes(fitted, tiny_split, tmp_path):
    from shmp.model import SHMP

    train, _ = tiny_split
    again = SHMP(**fitted.get_params()).fit(train, manifest={"split": "test"})
    fitted.save(tmp_path / "a.npz")
    again.save(tmp_path / "b.npz")
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()


def test_threaded_svm_fits_give_the_same_model(fitted, tiny_split):
    """The final SVM and the CRF-CV fold SVMs fitted in parallel: same SVM, temperature and CRF weight."""
    from shmp.model import SHMP

    train, _ = tiny_split
    feats = fitted.extract_all(list(train))
    models = [SHMP(**{**fitted.get_params(), "n_jobs": n}).fit_features(feats, encoder=fitted.encoder_)
              for n in (1, 2)]
    a, b = (m.classifier_ for m in models)
    assert np.array_equal(a.coef_, b.coef_) and a.temperature_ == b.temperature_
    assert models[0].crf_weight_ == models[1].crf_weight_
    assert np.array_equal(models[0].crf_scores_, models[1].crf_scores_)


def test_fit_features_reuses_cached_features_and_subsets_kinds(fitted, tiny_split):
    from shmp.model import SHMP, FrameFeatures

    train, test = tiny_split
    feats = fitted.extract_all(list(train)[:5])
    # through plain arrays, as an experiment cache would store them
    feats = [FrameFeatures.from_arrays(f.to_arrays(), group=f.group, name=f.name) for f in feats]
    depth_only = SHMP(features=["depth"], crf=False, hmp_preset="tiny", n_segments=60, cv=2, progress=False)
    depth_only.fit_features(feats, encoder=fitted.encoder_)
    cols = depth_only.columns_
    assert 0 < len(cols) < feats[0].X.shape[1]
    assert depth_only.classifier_.n_features_in_ == len(cols)
    lab = depth_only.predict(test[0])
    assert lab.shape == test[0].shape


def test_predict_parts_geometry(fitted, tiny_split):
    _, test = tiny_split
    frame = test[0]
    pred = fitted.predict_frame(frame)
    parts = fitted.predict_parts(frame, min_pixels=1, prediction=pred)
    fg = pred.labels > 0
    assert sum(p.n_pixels for p in parts) == int(fg.sum())
    for p in parts:
        assert np.all(pred.labels[p.mask] == p.label)
        pts = pred.points[p.mask]
        pts = pts[np.all(np.isfinite(pts), 1)]
        if len(pts):
            assert np.allclose(p.centroid, pts.mean(0), atol=1e-5)
        assert 0 <= p.confidence <= 1


def test_extract_frame_features_is_what_the_model_extracts(fitted, tiny_split):
    from shmp.model import extract_frame_features

    _, test = tiny_split
    frame = test[0]
    a = fitted.extract(frame)
    b = extract_frame_features(frame, fitted.encoder_, n_segments=fitted.n_segments,
                               segment_reference=fitted.segment_reference)
    assert np.array_equal(a.X, b.X) and np.array_equal(a.segments, b.segments)
    assert a.group == b.group == frame.id.tool and a.name == b.name == frame.name
    c = fitted.extract(frame, encoder=fitted.encoder_)
    assert np.array_equal(a.X, c.X)


def test_background_ratio_limits_background_superpixels():
    from shmp.model.training import drop_background

    y = np.array([0] * 50 + [1] * 5 + [2] * 5)
    sw = np.ones(len(y))
    out = drop_background(y, sw, 2.0, seed=0)
    assert (out[y > 0] == 1).all()
    assert int((out[y == 0] > 0).sum()) == 20
    np.testing.assert_array_equal(out, drop_background(y, sw, 2.0, seed=0))
    assert drop_background(y, sw, None, seed=0) is sw


def test_training_set_and_grouped_folds():
    from types import SimpleNamespace

    from shmp.model.training import grouped_folds, training_set

    seg = np.array([[0, 0, 1, 1], [0, 0, 1, 2]])
    lab = np.array([[1, 1, 0, 0], [1, 3, 0, 0]], dtype=np.uint8)
    feats = [SimpleNamespace(X=np.arange(9, dtype=np.float32).reshape(3, 3) + 10 * i, segments=seg, labels=lab,
                             group=g, name=f"f{i}") for i, g in enumerate(["a", "b", "a"])]
    ts = training_set(feats, np.array([0, 2]), "purity")
    assert ts.X.shape == (9, 2) and np.array_equal(ts.X[3:6], feats[1].X[:, [0, 2]])
    np.testing.assert_array_equal(ts.y, [1, 0, 0] * 3)
    np.testing.assert_allclose(ts.sample_weight[:3], [0.75, 1.0, 1.0])
    assert list(ts.groups[:4]) == ["a", "a", "a", "b"] and list(ts.frame_groups) == ["a", "b", "a"]
    np.testing.assert_array_equal(ts.rows([0, 2]), [0, 1, 2, 6, 7, 8])
    folds = grouped_folds(ts.frame_groups, n_splits=5)  # reduced to the 2 groups
    assert len(folds) == 2
    for tr, te in folds:
        assert not set(ts.frame_groups[tr]) & set(ts.frame_groups[te])


def test_calibration_and_crf_lower_the_held_out_nll(fitted, tiny_dataset):
    """Pixel NLL of the true label on tools never seen in training: T = 1 > calibrated T > CRF marginals."""
    from shmp.classify import segment_targets, softmax
    from shmp.io import UMDDataset

    ds = UMDDataset(tiny_dataset, include_clutter=False)
    clf = fitted.classifier_
    nll = {"raw": 0.0, "calibrated": 0.0, "crf": 0.0}
    n = 0
    for tool in ds.tools[12:20]:
        ff = fitted.extract(ds.load_labelled(ds.select([tool]).records[0]))
        y, _, npx = segment_targets(ff.labels, ff.segments, len(ff.X))
        seen = np.isin(y, clf.classes_)
        d = clf.decision_function(np.asarray(ff.X)[:, fitted.columns_])
        col = np.searchsorted(clf.classes_, y)
        for key, T in (("raw", 1.0), ("calibrated", clf.temperature_)):
            p = softmax(d / T, axis=1)[np.arange(len(y)), col]
            nll[key] += float(-(npx * np.log(np.maximum(p, 1e-6)))[seen].sum())
        P, _ = fitted.predict_features(ff)
        nll["crf"] += float(-(npx * np.log(np.maximum(P[np.arange(len(y)), y], 1e-6)))[seen].sum())
        n += int(npx[seen].sum())
    nll = {k: v / n for k, v in nll.items()}
    assert nll["calibrated"] < 0.97 * nll["raw"], nll
    assert nll["crf"] < 0.5 * nll["calibrated"], nll


def test_feature_width_of_the_thesis_layout():
    """Section 2.7.1: "a 4600 dimensional feature" for All at the thesis
    architecture: the top layer of both paths of four kinds; every layer's
    codes (the wider option) add layer 1's 450."""
    from shmp.core.features import RAW_FEATURE_CHANNELS, resolve_features
    from shmp.hmp import HMPEncoder, get_architecture
    from shmp.model.training import encoder_columns

    cfg = get_architecture("thesis")
    kinds = resolve_features("all")
    arrays = {}
    for k in kinds:
        n1 = cfg.layer1.atoms_for(RAW_FEATURE_CHANNELS[k])
        arrays[f"D/{k}/L1"] = np.eye(n1, RAW_FEATURE_CHANNELS[k] * 25, dtype=np.float32)
        arrays[f"D/{k}/L2"] = np.eye(cfg.layer2.n_atoms, 16 * n1, dtype=np.float32)
        arrays[f"D/{k}/L3"] = np.eye(cfg.layer3.n_atoms, 9 * cfg.layer2.n_atoms, dtype=np.float32)
    meta = {"format": "shmp-hmp-encoder", "config": cfg.to_dict(), "kinds": list(kinds),
            "channels": {k: RAW_FEATURE_CHANNELS[k] for k in kinds}, "params": {"preset": "thesis"}}
    from shmp.hmp.state import STATE_FORMAT, STATE_VERSION

    meta.update(format=STATE_FORMAT, version=STATE_VERSION)
    enc = HMPEncoder.from_state(arrays, meta)
    tops = encoder_columns(enc, kinds, "tops")
    wide = encoder_columns(enc, kinds, "all")
    assert len(tops) == 4600 and len(wide) == 4600 + 2 * 75 + 2 * 150
    assert set(tops) < set(wide)
    names = np.asarray(enc.feature_names_out_)[tops]
    assert all("/L1/" not in n for n in names)
    with pytest.raises(ConfigError):
        encoder_columns(enc, kinds, "bottom")


def test_roi_codes_the_tool_and_labels_the_rest_background(fitted, tiny_split):
    """roi="support-plane": the superpixels off the table keep their whole-frame
    features and SVM probabilities; the others are background."""
    _, test = tiny_split
    roi_model = clone_fitted(fitted, roi="support-plane")
    covered = []
    for rec in test.records:
        frame = test.load_labelled(rec)
        full, part = fitted.extract(frame), roi_model.extract(frame)
        act = part.active
        assert act is not None and full.active is None and 0 < act.sum() < len(act)
        np.testing.assert_allclose(part.X[act], full.X[act], rtol=1e-5, atol=1e-6)
        assert not part.X[~act].any()
        P_full, _ = fitted.predict_features(full, use_crf=False)
        P_roi, c_roi = roi_model.predict_features(part, use_crf=False)
        np.testing.assert_allclose(P_roi[act], P_full[act], rtol=1e-5, atol=1e-7)
        assert np.all(c_roi[~act] == 0) and np.all(P_roi[~act, 0] == 1)
        covered.append(act[part.segments][frame.labels > 0].mean())
        again = type(part).from_arrays(part.to_arrays())
        np.testing.assert_array_equal(again.active, act)
    assert np.mean(covered) > 0.9, covered
    with pytest.raises(ConfigError):
        clone_fitted(fitted, roi="everywhere").predict(test.load_labelled(test.records[0]))
    # training on ROI features: the superpixels outside the region are not trained on, in memory or streamed
    from shmp.model.training import scan_frames, training_set

    feats = [roi_model.extract(test.load_labelled(r)) for r in test.records[:2]]
    full_feats = [fitted.extract(test.load_labelled(r)) for r in test.records[:2]]
    cols = np.arange(feats[0].X.shape[1])
    ts, ts_full, scan = training_set(feats, cols), training_set(full_feats, cols), scan_frames(feats)
    act = np.concatenate([f.active for f in feats])
    assert not ts.sample_weight[~act].any() and ts_full.sample_weight[~act].any()
    np.testing.assert_array_equal(ts.sample_weight[act], ts_full.sample_weight[act])
    np.testing.assert_array_equal(scan.sample_weight, ts.sample_weight)


def test_shipped_cnns_record_their_recipe():
    """make default-cnn / default-cnn-capture: fine-tuned from a synthetic base with part sizes from the 47 frames;
    only the capture model draws other capture conditions."""
    pytest.importorskip("torch")
    from shmp.cnn import CNNDetector
    from shmp.resources import CNN_CAPTURE_MODEL, CNN_MODEL, REAL_SAMPLE

    stems = {p.name[:-len("_rgb.jpg")] for p in (REAL_SAMPLE / "tools").glob("*/*_rgb.jpg")}
    # the base's steps as the Makefile's build/cnn-base.npz recipe gives them
    base_steps = int(re.search(r"bench/cnn_real\.py (\d+) build/cnn-base\.npz", (REPO / "Makefile").read_text())[1])
    for path, capture in ((CNN_MODEL, 0.0), (CNN_CAPTURE_MODEL, 0.5)):
        m = CNNDetector.load(path)
        assert m.capture_fraction == capture and m.warm_start and m.n_steps_done_ == 600
        assert set(m.part_ranges.frames) == stems and len(stems) == 47
        assert m.data_manifest_["init"]["n_steps"] == base_steps and 0 < m.temperature_ < 1
        # calibrated as the nested headline is (make default-cnn: --calibration-criterion auto, halves of the 47 tools)
        rec = m.data_manifest_["recalibration"]
        assert rec["temperature"] == m.temperature_ and rec["n_frames"] == 47 * 5
        assert sorted(sum(rec["chosen"]["halves"], [])) == sorted({s.rsplit("_", 1)[0] for s in stems})
        assert (m.affordance_offsets_ is not None) == (rec["criterion"] != "fw")
