"""Two-domain training by feature augmentation (shmp.classify.domains)."""

import numpy as np
import pytest

from shmp.classify import SuperpixelClassifier
from shmp.classify.domains import AugmentedFrames, augment_features, check_frame_domain, collapse_classifier
from shmp.core.errors import ConfigError


def test_augment_features_places_the_copy_in_the_domain_block():
    X = np.arange(6, dtype=np.float32).reshape(2, 3)
    ref = augment_features(X, 0, 3)
    assert ref.shape == (2, 9) and ref.dtype == np.float32
    np.testing.assert_array_equal(ref[:, :3], X)
    assert not ref[:, 3:].any()
    two = augment_features(X, 2, 3)
    np.testing.assert_array_equal(two[:, :3], X)
    assert not two[:, 3:6].any()
    np.testing.assert_array_equal(two[:, 6:], X)
    with pytest.raises(ConfigError, match="domain 3"):
        augment_features(X, 3, 3)


def test_check_frame_domain():
    assert check_frame_domain(None, 3) is None
    assert check_frame_domain([1, 1, 1], 3) is None            # one domain: nothing to adapt
    np.testing.assert_array_equal(check_frame_domain([0, 1, 1], 3), [0, 1, 1])
    with pytest.raises(ConfigError, match="3 frames"):
        check_frame_domain([0, 1], 3)
    with pytest.raises(ConfigError, match=">= 0"):
        check_frame_domain([0, -1, 1], 3)
    with pytest.raises(ConfigError, match="whole numbers"):
        check_frame_domain([0, 0.5, 1], 3)


@pytest.mark.parametrize("n_classes,n_domains", [(4, 2), (2, 2), (3, 3)])
def test_collapsed_classifier_gives_the_augmented_decision_values(n_classes, n_domains):
    rng = np.random.default_rng(n_classes + n_domains)
    X = rng.normal(size=(300, 5)) * [1, 2, 3, 0.5, 1] + [0, 1, -2, 3, 0]
    y = np.digitize(X[:, 0] + 0.3 * X[:, 2], np.quantile(X[:, 0] + 0.3 * X[:, 2], np.linspace(0, 1, n_classes + 1)[1:-1]))
    d = np.arange(300) % n_domains
    A = np.vstack([augment_features(X[d == k], k, n_domains) for k in range(n_domains)])
    ya = np.concatenate([y[d == k] for k in range(n_domains)])
    clf = SuperpixelClassifier(random_state=0).fit(A, ya)
    Xt = rng.normal(size=(40, 5))
    for k in range(n_domains):
        plain = collapse_classifier(clf, 5, k)
        assert plain.n_features_in_ == 5 and plain.temperature_ == clf.temperature_
        np.testing.assert_allclose(plain.decision_function(Xt), clf.decision_function(augment_features(Xt, k, n_domains)),
                                   atol=1e-10)
        np.testing.assert_allclose(plain.predict_proba(Xt), clf.predict_proba(augment_features(Xt, k, n_domains)),
                                   atol=1e-10)
    assert clf.n_features_in_ == 5 * n_domains                 # the original is left as it was
    with pytest.raises(ConfigError, match="no domain"):
        collapse_classifier(clf, 5, n_domains)


@pytest.fixture(scope="module")
def tiny_split(tiny_dataset):
    from shmp.io.dataset import UMDDataset

    ds = UMDDataset(tiny_dataset, include_clutter=False)
    return ds.select(ds.tools[:8]).subsample(per_tool=1), None


def _two_domains(rng, n_src, n_tgt):
    """A source where x0 decides the class, a target where x1 does (x0 is noise there)."""
    Xs = rng.normal(size=(n_src, 4))
    ys = (Xs[:, 0] > 0).astype(int)
    Xt = rng.normal(size=(n_tgt, 4))
    yt = (Xt[:, 1] + 0.3 * Xt[:, 0] > 0).astype(int)
    return Xs, ys, Xt, yt


def test_adapted_classifier_follows_the_few_target_frames_better_than_pooling():
    rng = np.random.default_rng(0)
    Xs, ys, Xt, yt = _two_domains(rng, 2000, 120)
    _, _, Xv, yv = _two_domains(rng, 1, 2000)                   # held-out target rows
    pooled = SuperpixelClassifier(C=0.1, random_state=0).fit(np.vstack([Xs, Xt]), np.concatenate([ys, yt]))
    A = np.vstack([augment_features(Xs, 0, 2), augment_features(Xt, 1, 2)])
    adapted = collapse_classifier(SuperpixelClassifier(C=0.1, random_state=0).fit(A, np.concatenate([ys, yt])), 4, 1)
    acc_pooled = np.mean(pooled.predict(Xv) == yv)
    acc_adapted = np.mean(adapted.predict(Xv) == yv)
    assert acc_adapted > acc_pooled + 0.1
    # the shared weights still serve the source: its classifier is the shared part alone
    source = collapse_classifier(SuperpixelClassifier(C=0.1, random_state=0).fit(A, np.concatenate([ys, yt])), 4, 0)
    Xsv = rng.normal(size=(1000, 4))
    assert np.mean(source.predict(Xsv) == (Xsv[:, 0] > 0)) > 0.9


def test_augmented_frames_keep_everything_but_x(tiny_split):
    from shmp.model import SHMP

    train, _ = tiny_split
    m = SHMP(hmp_preset="tiny", n_segments=60, segment_reference=(120, 160), progress=False, random_state=0)
    m.fit_encoder([train[0], train[1]])
    feats = m.extract_all([train[0], train[1]])
    cols = np.array([0, 2, 5])
    aug = AugmentedFrames(feats, cols, [0, 1], 2)
    assert len(aug) == 2 and aug.n_columns == 6
    a0, a1 = aug[0], aug[1]
    np.testing.assert_array_equal(a0.X, np.hstack([feats[0].X[:, cols], np.zeros((len(feats[0].X), 3))]))
    np.testing.assert_array_equal(a1.X, np.hstack([feats[1].X[:, cols], feats[1].X[:, cols]]))
    np.testing.assert_array_equal(a1.segments, feats[1].segments)
    np.testing.assert_array_equal(a1.labels, feats[1].labels)
    assert a1.group == feats[1].group


def test_fit_features_with_two_domains_gives_a_plain_model(tiny_split):
    from shmp.model import SHMP

    train, _ = tiny_split
    frames = [train[i] for i in range(min(6, len(train)))]
    m = SHMP(hmp_preset="tiny", n_segments=60, segment_reference=(120, 160), progress=False, random_state=0,
             crf_weight=0.5)
    m.fit_encoder(frames)
    feats = m.extract_all(frames)
    domain = [0] * (len(frames) - 2) + [1, 1]
    adapted = SHMP(**m.get_params()).fit_features(feats, encoder=m.encoder_, frame_domain=domain)
    pooled = SHMP(**m.get_params()).fit_features(feats, encoder=m.encoder_)
    one = SHMP(**m.get_params()).fit_features(feats, encoder=m.encoder_, frame_domain=[1] * len(frames))
    assert adapted.classifier_.n_features_in_ == len(adapted.columns_)
    assert adapted.training_info_["domains"] == [len(frames) - 2, 2]
    assert not np.allclose(adapted.classifier_.coef_, pooled.classifier_.coef_)
    np.testing.assert_array_equal(one.classifier_.coef_, pooled.classifier_.coef_)   # one domain: no augmentation
    P, c = adapted.predict_features(feats[-1])
    np.testing.assert_allclose(P.sum(axis=1), 1.0)
    with pytest.raises(ConfigError, match="frame_domain"):
        SHMP(**m.get_params()).fit_features(feats, encoder=m.encoder_, frame_domain=[0, 1])


def test_multidataset_marks_the_second_dataset_as_another_domain(tiny_dataset, tmp_path):
    import shutil

    from shmp.io import MultiDataset

    real = tmp_path / "real"                                    # some tiny tools as a 'real' dataset (no manifest)
    for t in ("mug_03", "knife_02"):
        shutil.copytree(tiny_dataset / "tools" / t, real / "tools" / t)
    shutil.copy(tiny_dataset / "intrinsics.json", real / "intrinsics.json")
    both = MultiDataset([tiny_dataset, real]).split("category_split")[0].subsample(per_tool=1).augmented(1)
    d = both.frame_domain
    n_syn = len(both.datasets[0])
    np.testing.assert_array_equal(d, [0] * n_syn + [1] * (len(both) - n_syn))


def test_train_cli_has_no_adapt_domains_option(tiny_dataset, tmp_path, capsys):
    """Two-domain training is an experiment (``python -m shmp.experiments.real --adapt-domains``), not a
    ``shmp train`` option: the command refuses it as a usage error before any work."""
    from shmp.cli import main

    out = tmp_path / "adapted.npz"
    argv = ["train", "--data", str(tiny_dataset), "--adapt-domains", "--split", "category_split", "--out", str(out),
            "--preset", "tiny", "--quiet"]
    assert main(argv) == 2
    assert "unrecognized arguments: --adapt-domains" in capsys.readouterr().err
    assert not out.exists()


def test_recalibrate_fits_the_temperature_on_new_frames(tiny_split):
    from shmp.evaluation import Evaluation
    from shmp.model import SHMP

    train, _ = tiny_split
    frames = [train[i] for i in range(len(train))]
    m = SHMP(hmp_preset="tiny", n_segments=60, segment_reference=(120, 160), progress=False, random_state=0,
             crf_weight=0.3)
    m.fit_encoder(frames)
    feats = m.extract_all(frames)
    m.fit_features(feats[:5])
    new = feats[5:]
    t0 = m.classifier_.temperature_
    labels0 = [m.predict_features(f, use_crf=False)[1] for f in new]

    def mean_fw(model):
        ev = Evaluation("full")
        for f in new:
            P, c = model.predict_features(f)
            ev.add(c[f.segments].astype(np.uint8), P[f.segments].astype(np.float32), f.labels)
        return ev.to_dict()["mean"]["fw"]

    grid = [0.1, 0.3, 1.0, 3.0]
    m.recalibrate(new, temperatures=grid)
    info = m.recalibration_
    assert info["temperature_before"] == t0 and info["n_frames"] == len(new)
    assert m.classifier_.temperature_ == info["temperature"] in info["temperatures"]
    assert info["scores"][info["temperatures"].index(info["temperature"])] == max(info["scores"])
    for t, score in zip(info["temperatures"], info["scores"]):   # each score is the F^w of that temperature
        m.classifier_.temperature_ = t
        assert np.isclose(mean_fw(m), score)
    m.classifier_.temperature_ = info["temperature"]
    for f, c0 in zip(new, labels0):                             # the SVM's labels never change
        np.testing.assert_array_equal(m.predict_features(f, use_crf=False)[1], c0)

    def nll(model):
        from shmp.classify import segment_targets

        tot = 0.0
        for f in new:
            y, purity, _ = segment_targets(f.labels, f.segments, len(f.X))
            P = model.predict_features(f, use_crf=False)[0]
            tot += float(-(purity * np.log(np.maximum(P[np.arange(len(y)), y], 1e-6))).sum())
        return tot

    m.classifier_.temperature_ = 20.0
    far = nll(m)
    m.recalibrate(new, criterion="nll")
    assert m.recalibration_["criterion"] == "nll" and nll(m) < far
    with pytest.raises(ConfigError, match="criterion"):
        m.recalibrate(new, criterion="auc")
    with pytest.raises(ConfigError, match="temperatures"):
        m.recalibrate(new, temperatures=[0.0, 1.0])


@pytest.mark.slow
def test_train_cli_calibration_data_refits_the_temperature_only(tiny_dataset, tmp_path):
    import shutil

    from shmp.cli import main
    from shmp.model import SHMP

    real = tmp_path / "real"
    for t in ("mug_03", "knife_02"):
        shutil.copytree(tiny_dataset / "tools" / t, real / "tools" / t)
    shutil.copy(tiny_dataset / "intrinsics.json", real / "intrinsics.json")
    base = ["train", "--data", str(tiny_dataset), "--split", "category_split", "--preset", "tiny", "--n-segments", "60",
            "--max-frames-per-tool", "1", "--crf-weight", "0.1", "--quiet"]
    assert main(base + ["--out", str(tmp_path / "plain.npz")]) == 0
    assert main(base + ["--out", str(tmp_path / "cal.npz"), "--calibration-data", str(real), "--augment", "1"]) == 0
    plain, cal = SHMP.load(tmp_path / "plain.npz"), SHMP.load(tmp_path / "cal.npz")
    np.testing.assert_array_equal(plain.classifier_.coef_, cal.classifier_.coef_)   # the same SVM
    r = cal.model_meta_["data"]["recalibration"]
    assert r["criterion"] == "fw" and r["n_frames"] == 4        # 2 real training frames + 1 copy each
    assert r["temperature_before"] == plain.classifier_.temperature_
    assert cal.classifier_.temperature_ == r["temperature"]
    assert cal.model_meta_["data"]["calibration_data"]["n_frames"] == 4
