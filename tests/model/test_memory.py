"""Bounded-memory training and the compact feature cache.

The compact cache keeps a frame's features as float16 within a stated
tolerance of the float32 ones; training streams over the frames (a
lazily read sequence gives the same model as the features in memory), the
background is drawn before the training matrix is built, and a memory
budget bounds that matrix, the same seed giving the same model.
"""

from __future__ import annotations

import hashlib
from functools import partial
from types import SimpleNamespace

import numpy as np
import pytest

from shmp.core.errors import ConfigError

TINY_KINDS = ("gray", "depth", "normal", "curvature")


@pytest.fixture(scope="module")
def tiny_setup(tiny_dataset, tmp_path_factory):
    """Tiny frames of several tools, their encoder, the bank's lazy and eager features."""
    from shmp.experiments.bank import FeatureBank
    from shmp.experiments.cache import ArrayStore
    from shmp.experiments.config import SIZE_PRESETS
    from shmp.io import UMDDataset

    ds = UMDDataset(tiny_dataset)
    train, _ = ds.split("category_split")
    recs = train.records[:16]
    params = {**SIZE_PRESETS["tiny"].model_params(), "segment_reference": None, "dict_frames": 6}
    store = ArrayStore(tmp_path_factory.mktemp("store"))
    bank = FeatureBank(ds, params, store, progress=False)
    enc, key = bank.encoder(ds.with_records(recs), TINY_KINDS, seed=0)
    lazy = bank.features(recs, enc, key, lazy=True)
    eager = bank.features(recs, enc, key)
    return SimpleNamespace(ds=ds, recs=recs, params=params, store=store, bank=bank, enc=enc, key=key, lazy=lazy,
                           eager=eager)


def _model(params, **kw):
    from shmp.model import SHMP

    return SHMP(**{**params, "features": list(TINY_KINDS), "progress": False, "random_state": 3, **kw})


def _state(model) -> dict:
    arrays, meta = model.classifier_.get_state()
    return {**{k: v for k, v in arrays.items()}, "meta": meta, "w": model.crf_weight_,
            "scores": None if model.crf_scores_ is None else model.crf_scores_.tolist()}


def _same_state(a, b) -> bool:
    return a.keys() == b.keys() and all(
        np.array_equal(a[k], b[k]) if isinstance(a[k], np.ndarray) else a[k] == b[k] for k in a)


# ---------------------------------------------------------------- compact cache
def test_pack_features_within_float16_tolerance_and_old_entries_round_alike():
    from shmp.experiments.cache import FEATURE_RTOL, pack_features, unpack_features

    rng = np.random.default_rng(0)
    X = np.abs(rng.standard_normal((50, 40))).astype(np.float32) * np.logspace(-6, 2, 40, dtype=np.float32)
    X[rng.random(X.shape) < 0.7] = 0.0  # pooled HMP codes: mostly zero, non-negative
    packed = pack_features({"X": X, "segments": np.zeros((2, 2), np.int32)})
    assert "X" not in packed and packed["X16"].dtype == np.float16
    back = unpack_features(packed)["X"]
    assert back.dtype == np.float32 and back.shape == X.shape
    normal = X >= 2.0 ** -14
    np.testing.assert_array_less(np.abs(back - X)[normal], FEATURE_RTOL * X[normal] * (1 + 1e-6) + 1e-30)
    assert np.abs(back - X)[~normal].max() <= 2.0 ** -25
    assert np.all(back[X == 0] == 0)
    # an entry with a float32 "X" reads as the compact one would
    np.testing.assert_array_equal(unpack_features({"X": X})["X"], back)
    # what float16 cannot hold is kept exactly
    big = X.copy()
    big[0, 0] = 1e6
    assert "X" in pack_features({"X": big})
    np.testing.assert_array_equal(unpack_features(pack_features({"X": big}))["X"], big)


@pytest.mark.slow
def test_cached_features_compact_lazy_equal_eager_and_old_entries_read(tiny_setup, tmp_path):
    from shmp.experiments.bank import FeatureBank
    from shmp.experiments.cache import FEATURE_RTOL, ArrayStore, unpack_features

    ts = tiny_setup
    ds, recs, params, store, enc, key, lazy, eager = ts.ds, ts.recs, ts.params, ts.store, ts.enc, ts.key, ts.lazy, \
        ts.eager
    assert list(lazy) == list(eager) == [r.stem for r in recs]
    # the features the cache gives, against the float32 ones extracted afresh
    frame = ds.load_labelled(recs[0])
    fresh = _model(params).extract(frame, enc)
    got, _ = eager[recs[0].stem]
    assert got.X.dtype == np.float32
    np.testing.assert_allclose(got.X, fresh.X, rtol=FEATURE_RTOL, atol=2.0 ** -25)
    np.testing.assert_array_equal(got.segments, fresh.segments)
    for stem, (ff, ranks) in eager.items():
        lf, lranks = lazy[stem]
        proxy = lazy.frame(stem)
        for name in ("X", "segments", "labels"):
            np.testing.assert_array_equal(getattr(ff, name), getattr(lf, name))
            np.testing.assert_array_equal(getattr(ff, name), getattr(proxy, name))
        np.testing.assert_array_equal(ff.weights, proxy.weights)
        np.testing.assert_array_equal(np.asarray(ff.graph.edges), np.asarray(proxy.graph.edges))
        assert proxy.n_rows == len(ff.X) and proxy.group == ff.group and proxy.name == stem
        assert (ranks is None) == (lranks is None)
    # an entry in the plain layout (np.savez, float32 "X") that records no key (an older cache) is
    # recomputed: the same features
    old = ArrayStore(tmp_path / "old")
    for s in lazy:
        src = lazy._entries[s][0]
        with np.load(src) as z:
            arrays = {k: z[k] for k in z.files if k != "__meta__"}
        arrays = unpack_features(arrays)
        dst = old.path("features", src.stem)
        dst.parent.mkdir(parents=True, exist_ok=True)
        np.savez(dst, **arrays, __meta__=np.frombuffer(b"{}", np.uint8))
    # the compact entries: at most half the bytes of the plain ones
    size = {name: sum(p.stat().st_size for p in (root / "features").rglob("*.npz"))
            for name, root in (("new", store.root), ("old", old.root))}
    assert size["new"] <= 0.5 * size["old"]
    old_feats = FeatureBank(ds, params, old, progress=False).features(recs, enc, key)
    for stem, (ff, _) in eager.items():
        np.testing.assert_array_equal(old_feats[stem][0].X, ff.X)


@pytest.mark.slow
def test_float16_features_change_the_svm_decisions_little(tiny_setup):
    """The SVM on float16-rounded features decides as the one on float32 features (tiny data)."""
    from shmp.experiments.cache import FEATURE_DTYPE

    ds, recs, params, enc = tiny_setup.ds, tiny_setup.recs, tiny_setup.params, tiny_setup.enc
    feats32 = _model(params).extract_all([ds.load_labelled(r) for r in recs], enc)
    feats16 = [type(f)(f.X.astype(FEATURE_DTYPE).astype(np.float32), f.segments, f.graph, f.labels, f.group, f.name)
               for f in feats32]
    a = _model(params, crf=False).fit_features(feats32, encoder=enc)
    b = _model(params, crf=False).fit_features(feats16, encoder=enc)
    X = np.concatenate([f.X[:, a.columns_] for f in feats32])
    da, db = a.classifier_.decision_function(X), b.classifier_.decision_function(X)
    assert np.abs(da - db).max() <= 0.02 * np.abs(da).max()
    assert np.mean(da.argmax(1) == db.argmax(1)) >= 0.98


# ----------------------------------------------------------- streamed training
def _old_fit(features, columns, new_classifier, *, seed, sample_weight, background_ratio, crf, crf_weight, crf_grid,
             cv, calibration, n_jobs, frame_weight=None):
    """The in-memory training of shmp before streaming: every frame's rows in one matrix, then the steps."""
    from shmp.model import training as t

    ts = t.training_set(features, columns, sample_weight, frame_weight=frame_weight)
    ts.sample_weight = t.drop_background(ts.y, ts.sample_weight, background_ratio, seed)
    folds = t.grouped_folds(ts.frame_groups, cv)
    classifier, *fold_models = t.fit_final_and_folds(new_classifier, ts, folds, n_jobs=n_jobs)
    U = t.calibrate_on_folds(classifier, fold_models, folds, ts, calibration)
    return (classifier, *t.choose_crf_weight(U, features, ts.frame_groups, grid=crf_grid, n_splits=cv))


def test_streamed_training_equals_the_in_memory_steps_to_the_byte(tiny_setup):
    from shmp.model import training as t

    params, enc, lazy, eager = tiny_setup.params, tiny_setup.enc, tiny_setup.lazy, tiny_setup.eager
    feats = [ff for ff, _ in eager.values()]
    m = _model(params)
    cols = t.encoder_columns(enc, TINY_KINDS, "tops")
    kw = {"seed": 11, "sample_weight": "purity", "background_ratio": 1.0, "crf": True, "crf_weight": "cv",
          "crf_grid": None, "cv": 3, "calibration": "softmax", "n_jobs": 1,
          "frame_weight": np.linspace(0.5, 2.0, len(feats))}
    ref = _old_fit(feats, cols, partial(m._new_classifier, 5), **kw)
    info: dict = {}
    settings = t.FitSettings(**{k: v for k, v in kw.items() if k != "frame_weight"})
    got = t.fit_classifier_and_crf(lazy.frames(), cols, partial(m._new_classifier, 5), settings,
                                   frame_weight=kw["frame_weight"], info=info)
    sa, sb = ref[0].get_state(), got[0].get_state()
    assert sa[1] == sb[1] and all(np.array_equal(sa[0][k], sb[0][k]) for k in sa[0])
    assert ref[1] == got[1] and np.array_equal(ref[2], got[2]) and np.array_equal(ref[3], got[3])
    # the matrix holds the weighted rows only: the background was drawn before it was built
    assert info["n_train"] == info["n_weighted"] < info["n_rows"] and info["max_rows"] is None
    # the estimator: the lazily read frames give the model of the frames in memory
    a = _model(params).fit_features(feats, encoder=enc)
    b = _model(params).fit_features(lazy.frames(), encoder=enc)
    assert _same_state(_state(a), _state(b))


def test_crf_weight_from_label_counts_equals_pixels(tiny_setup):
    from shmp.model import training as t

    eager = tiny_setup.eager
    feats = [ff for ff, _ in eager.values()]
    rng = np.random.default_rng(1)
    U = [rng.random((len(f.X), 8)) * 3 for f in feats]
    groups = np.array([f.group for f in feats])
    scan = t.scan_frames(feats, crf_terms=True)
    w1, s1, _ = t.choose_crf_weight(U, feats, groups, grid=(0.0, 0.5, 2.0), n_splits=2)
    w2, s2, _ = t.choose_crf_weight(U, scan.crf_frames, groups, grid=(0.0, 0.5, 2.0), n_splits=2)
    assert w1 == w2 and np.array_equal(s1, s2, equal_nan=True)


class _CountingFrame:
    """A frame whose features are counted as they are read."""

    def __init__(self, ff, log):
        self._ff, self._log = ff, log
        self.segments, self.labels, self.graph, self.group, self.name = (ff.segments, ff.labels, ff.graph, ff.group,
                                                                          ff.name)
        self.weights, self.n_rows, self.active = ff.weights, len(ff.X), ff.active

    @property
    def X(self):
        self._log.append(self.name)
        return self._ff.X


def test_background_is_drawn_before_the_matrix_and_features_read_a_frame_at_a_time(tiny_setup, monkeypatch):
    from shmp.model import training as t

    params, enc, eager = tiny_setup.params, tiny_setup.enc, tiny_setup.eager
    log: list = []
    feats = [_CountingFrame(ff, log) for ff, _ in eager.values()]
    seen = {}
    real_matrix = t.training_matrix

    def spy(features, columns, scan, sample_weight):
        seen["reads_before"] = len(log)
        seen["weighted"] = int(np.count_nonzero(sample_weight > 0))
        seen["rows"] = len(scan.y)
        return real_matrix(features, columns, scan, sample_weight)

    monkeypatch.setattr(t.fit, "training_matrix", spy)  # the name fit_classifier_and_crf calls
    model = _model(params, background_ratio=0.5).fit_features(feats, encoder=enc)
    assert seen["reads_before"] == 0  # no feature read before the background was drawn
    assert model.training_info_["n_train"] == seen["weighted"] < seen["rows"]
    # each frame's features read at most twice: into the matrix, then for its held-out decision values
    assert max(log.count(f.name) for f in feats) <= 2


# --------------------------------------------------------------------- budget
def test_subsample_to_budget_keeps_the_same_number_per_tool():
    from shmp.model.training import subsample_to_budget

    frame_groups = np.array(["a", "b", "c"])
    frame_of_row = np.repeat([0, 1, 2], [10, 3, 7])
    sw = np.ones(20)
    sw[0] = 0.0  # not weighted: not counted, not kept
    out = subsample_to_budget(sw, frame_of_row, frame_groups, 11, seed=0)
    kept = np.bincount(frame_of_row[out > 0], minlength=3)
    # cap q = 4 (4 + 3 + 4 = 11 <= 11; q = 5 gives 13)
    assert kept.tolist() == [4, 3, 4] and out[0] == 0.0 and set(np.unique(out)) <= {0.0, 1.0}
    out12 = subsample_to_budget(sw, frame_of_row, frame_groups, 12, seed=0)
    assert np.bincount(frame_of_row[out12 > 0], minlength=3).tolist() == [5, 3, 4]  # the spare row to "a"
    assert subsample_to_budget(sw, frame_of_row, frame_groups, 19, seed=0) is sw
    np.testing.assert_array_equal(out, subsample_to_budget(sw, frame_of_row, frame_groups, 11, seed=0))


def test_memory_budget_bounds_the_matrix_same_seed_same_model(tiny_setup):
    from shmp.model import training as t

    params, enc, lazy = tiny_setup.params, tiny_setup.enc, tiny_setup.lazy
    free = _model(params).fit_features(lazy.frames(), encoder=enc)
    n_cols = len(free.columns_)
    n_weighted = free.training_info_["n_weighted"]
    budget = (n_weighted // 3) * n_cols * t.BYTES_PER_VALUE + 7
    a = _model(params, memory=budget).fit_features(lazy.frames(), encoder=enc)
    info = a.training_info_
    assert info["max_rows"] == n_weighted // 3 and info["n_train"] <= info["max_rows"] < n_weighted
    assert info["n_train"] * n_cols * t.BYTES_PER_VALUE <= budget and info["matrix_bytes"] <= budget
    b = _model(params, memory=budget).fit_features(lazy.frames(), encoder=enc)
    assert _same_state(_state(a), _state(b))
    assert not _same_state(_state(a), _state(free))
    # a budget the data fits in changes nothing
    big = _model(params, memory="1GB").fit_features(lazy.frames(), encoder=enc)
    assert _same_state(_state(big), _state(free)) and big.training_info_["max_rows"] > n_weighted
    with pytest.raises(ConfigError, match="memory"):
        _model(params, memory=10).fit_features(lazy.frames(), encoder=enc)


def test_memory_sizes_parse_and_bad_ones_are_refused():
    import argparse

    from shmp.core.options import memory_bytes, memory_value

    assert memory_bytes("4GB") == 4 * 10**9 and memory_bytes("512MiB") == 512 * 2**20
    assert memory_bytes(" 1.5e3 ") == 1500 and memory_bytes(4096) == 4096 and memory_bytes(None) is None
    assert memory_bytes("2 gib") == 2 * 2**30 and memory_bytes("100k") == 100_000
    for bad in ("abc", "-1GB", "0", "4 GBs", True):
        with pytest.raises(ConfigError, match="memory"):
            memory_bytes(bad)
    with pytest.raises(argparse.ArgumentTypeError):
        memory_value("lots")
    with pytest.raises(ConfigError, match="memory"):
        _model({}, memory="lots")._validate()


@pytest.mark.slow
def test_fit_with_a_budget_spills_features_and_gives_the_same_model_file(tiny_setup, tmp_path):
    """``SHMP(memory=...).fit`` keeps the features on disk; a budget the data fits in gives the same bytes."""
    ds, recs, params = tiny_setup.ds, tiny_setup.recs, tiny_setup.params
    frames = [ds.load_labelled(r) for r in recs[:8]]
    kw = {"dict_frames": 4, "crf_weight": "cv"}
    digests = []
    for memory in (None, "2GB"):
        m = _model(params, memory=memory, **kw).fit(frames)
        m.save(tmp_path / f"m{memory}.npz")
        digests.append(hashlib.sha256((tmp_path / f"m{memory}.npz").read_bytes()).hexdigest())
        with np.load(tmp_path / f"m{memory}.npz") as z:
            assert b'"memory"' not in bytes(z["__meta__"])  # a resource of training, not of the model
    assert digests[0] == digests[1]
