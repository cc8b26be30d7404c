"""The affordance CNN of thesis section 3.5 (:mod:`shmp.cnn`)."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from shmp.cnn import (  # noqa: E402
    TABLE_31_INPUT,
    WORKING_FOCAL,
    AffordanceCNN,
    CNNConfig,
    CNNDetector,
    MissingDependencyError,
    _torch,  # noqa: E402
    heldout_fmeasure,
    input_stack,
    layer_shapes,
    resolve_kinds,
)
from shmp.cnn.file import fit_or_reuse  # noqa: E402
from shmp.cnn.inputs import channel_stats, standardize, working_frame  # noqa: E402
from shmp.cnn.network import bilinear_matrix, output_size  # noqa: E402
from shmp.core.errors import ConfigError, ModelFileError  # noqa: E402
from shmp.core.labels import AFFORDANCES  # noqa: E402
from shmp.evaluation import Evaluation  # noqa: E402
from shmp.io.frame import Frame, Intrinsics  # noqa: E402

torch.set_num_threads(1)

#: Table 3.1, (C, H, W) after each layer.
TABLE_31 = {
    "conv_1": (64, 105, 140),
    "pool_1": (64, 52, 70),
    "conv_2": (128, 52, 70),
    "pool_2": (128, 50, 68),
    "conv_3": (256, 50, 68),
    "conv_class": (7, 50, 68),
}
TINY = {"widths": (8, 8, 8), "batch_size": 4, "crop_size": 32, "synthetic_fraction": 0.0,
        "augment_fraction": 0.0, "stat_frames": 0, "device": "cpu", "eval_every": 0}


def _step_frame(seed: int, size: int = 56) -> Frame:
    """A board at 0.8 m with a raised block 4 cm nearer: the block's top is ``pound`` (5), some depth missing."""
    rng = np.random.default_rng(seed)
    k = Intrinsics(WORKING_FOCAL, WORKING_FOCAL, (size - 1) / 2, (size - 1) / 2)
    depth = np.full((size, size), 0.8, np.float32) + rng.normal(0, 5e-4, (size, size)).astype(np.float32)
    labels = np.zeros((size, size), np.uint8)
    h, w = rng.integers(10, 18, size=2)
    y0, x0 = rng.integers(4, size - 22, size=2)
    depth[y0:y0 + h, x0:x0 + w] -= 0.04
    labels[y0:y0 + h, x0:x0 + w] = 5
    depth[rng.uniform(size=(size, size)) < 0.02] = np.nan
    rgb = rng.integers(0, 255, (size, size, 3), dtype=np.uint8)
    return Frame(rgb, depth, k, labels)


@pytest.fixture(scope="module")
def step_frames():
    return [_step_frame(s) for s in range(6)]


@pytest.fixture(scope="module")
def fitted(step_frames):
    return CNNDetector(n_steps=3, random_state=0, **TINY).fit(step_frames)


# ------------------------------------------------------------------ network
def test_every_layer_has_the_output_size_of_table_31():
    net = AffordanceCNN(CNNConfig(in_channels=8))
    with torch.no_grad():
        outs = net.features(torch.zeros(1, 8, *TABLE_31_INPUT))
    assert [n for n, _ in outs] == list(TABLE_31)
    for name, x in outs:
        assert tuple(x.shape[1:]) == TABLE_31[name], name
    assert dict(layer_shapes(CNNConfig(), TABLE_31_INPUT)) == TABLE_31
    # a 640 x 480 frame at the working resolution is the input of Table 3.1
    frame = Frame(np.zeros((480, 640, 3), np.uint8), np.ones((480, 640), np.float32), Intrinsics.primesense())
    assert working_frame(frame).shape == TABLE_31_INPUT


@pytest.mark.parametrize("size", [(11, 11), (32, 32), (57, 83), (120, 160)])
def test_layer_shapes_predict_the_network(size):
    cfg = CNNConfig(in_channels=3, widths=(4, 5, 6))
    net = AffordanceCNN(cfg)
    with torch.no_grad():
        outs = net.features(torch.zeros(1, 3, *size))
        up = net(torch.zeros(1, 3, *size), output_size=size)
    assert [tuple(x.shape[1:]) for _, x in outs] == [s for _, s in layer_shapes(cfg, size)]
    assert tuple(outs[-1][1].shape[2:]) == output_size(size)
    assert tuple(up.shape) == (1, 7) + size


def test_upsampling_is_a_partition_of_unity_aligned_with_the_receptive_fields():
    A = bilinear_matrix(280, 68)
    np.testing.assert_allclose(A.sum(axis=1), 1.0, rtol=1e-6)
    # output pixel j is centred on input pixel 4 j + 6: there it is taken alone
    for j in (0, 10, 67):
        assert A[4 * j + 6, j] == pytest.approx(1.0)


# ------------------------------------------------------------------- inputs
def test_feature_sets_of_table_35_and_finite_stacks_with_missing_depth(step_frames):
    assert resolve_kinds("depth") == ("depth",)
    assert resolve_kinds("Depth+SNorm") == ("depth", "normal")
    assert resolve_kinds("depth+snorm+pcurv") == ("depth", "normal", "curvature")
    assert resolve_kinds("all") == resolve_kinds(["SI+CV", "depth", "PCurv", "SNorm"])
    with pytest.raises(ConfigError):
        resolve_kinds("colour")
    f = step_frames[0]
    assert np.isnan(f.depth).any()
    for kinds, c in (("depth", 1), ("depth+snorm", 4), ("depth+snorm+pcurv", 6), ("all", 8)):
        x = input_stack(f, kinds)
        assert x.shape == (c,) + f.shape and x.dtype == np.float32 and np.all(np.isfinite(x))


def test_input_standardisation_is_computed_over_the_training_pixels_stored_and_used(fitted, step_frames, tmp_path):
    mean, std = channel_stats(input_stack(working_frame(f)) for f in step_frames)
    np.testing.assert_allclose(fitted.input_mean_, mean, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(fitted.input_std_, std, rtol=1e-6)
    # predict_proba is the network on the standardised stack
    f = step_frames[1]
    x = standardize(input_stack(f), mean, std)
    with torch.no_grad():
        p = torch.sigmoid(fitted.network_(torch.from_numpy(x[None]), output_size=f.shape))[0].numpy()
    np.testing.assert_allclose(fitted.predict_proba(f)[..., 1:], np.moveaxis(p, 0, 2), atol=1e-6)
    # stored in the model file and used from there
    path = tmp_path / "m.npz"
    fitted.save(path)
    m = CNNDetector.load(path)
    np.testing.assert_array_equal(m.input_mean_, fitted.input_mean_)
    np.testing.assert_array_equal(m.input_std_, fitted.input_std_)
    m.input_mean_ = m.input_mean_ + 1.0
    assert not np.allclose(m.predict_proba(f), fitted.predict_proba(f))


# ----------------------------------------------------------------- training
def test_a_planted_depth_step_is_learned(step_frames):
    m = CNNDetector(n_steps=600, learning_rate=3e-3, random_state=1, **{**TINY, "widths": (16, 16, 16)})
    m.fit(step_frames[:4])
    assert m.loss_curve_[-10:].mean() < 0.5 * m.loss_curve_[:10].mean()
    test = [_step_frame(s) for s in (100, 101)]
    assert heldout_fmeasure(m, test) > 0.8
    P = m.predict_proba(test[0])
    assert P.shape == test[0].shape + (8,) and P.dtype == np.float32
    lab = m.predict(test[0])
    assert ((lab == 5) == (test[0].labels == 5)).mean() > 0.9


def test_the_same_seed_gives_the_same_weights(step_frames, fitted):
    again = CNNDetector(n_steps=3, random_state=0, **TINY).fit(step_frames)
    other = CNNDetector(n_steps=3, random_state=7, **TINY).fit(step_frames)
    a, b, c = (m.network_.state_dict() for m in (fitted, again, other))
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)
    np.testing.assert_array_equal(fitted.loss_curve_, again.loss_curve_)


def test_synthetic_frames_are_rendered_on_the_fly_and_differ_every_batch():
    m = CNNDetector(n_steps=2, widths=(4, 4, 4), batch_size=2, crop_size=32, synthetic_fraction=1.0,
                    synthetic_tools=("mug_03",), stat_frames=1, device="cpu", eval_every=0)
    stream = m._stream((), *m._validate())
    x0, t0, _ = stream.batch(0)
    x1, _, _ = stream.batch(1)
    assert x0.shape == (2, 8, 32, 32) and t0.shape == (2, 7, 32, 32)
    assert not np.array_equal(x0, x1)
    np.testing.assert_array_equal(stream.batch(0)[0], x0)  # a pure function of (seed, step)
    m.fit()
    assert m.n_steps_done_ == 2 and np.all(np.isfinite(m.loss_curve_))


def test_part_ranges_size_the_tools_rendered_during_training_and_are_kept_in_the_model_file(tmp_path):
    """part_ranges reach the renderer (a longer blade: more cut pixels), survive the model file, and a bad one is
    refused before training."""
    from shmp.synthetic.ranges import PartRanges

    def cut_pixels(ranges):
        m = CNNDetector(n_steps=1, widths=(4, 4, 4), batch_size=1, crop_size=32, synthetic_fraction=1.0,
                        synthetic_tools=("knife_01",), stat_frames=1, device="cpu", eval_every=0, part_ranges=ranges)
        stream = m._stream((), *m._validate())
        return int((stream._render("knife_01", 0, 7).labels == 2).sum()), m

    short, _ = cut_pixels({"knife": {"cut.length": (0.06, 0.061)}})
    long, m = cut_pixels(PartRanges({"knife": {"cut.length": (0.22, 0.221)}}, "test"))
    base, _ = cut_pixels(None)
    assert long > 2 * short and short < base < long
    m.fit()
    m.save(tmp_path / "m.npz")
    again = CNNDetector.load(tmp_path / "m.npz")
    assert again.part_ranges == m.part_ranges and again.part_ranges.get("knife", "cut.length") == (0.22, 0.221)
    with pytest.raises(ConfigError, match="part ranges"):
        CNNDetector(part_ranges={"knife": {"cut.length": (0.3, 0.1)}}).fit()


def test_capture_fraction_renders_that_share_of_frames_under_other_supports_and_sensors(monkeypatch):
    """capture_fraction: that share of synthetic draws gets a (support, sensor) pair, every support and sensor
    drawn; at 0 the stream's batches are those of a stream without it; the pair reaches the renderer."""
    from shmp.cnn import train as cnn_train
    from shmp.synthetic.sensor import SENSORS
    from shmp.synthetic.support import SUPPORTS

    def stream(cf):
        m = CNNDetector(n_steps=1, widths=(4, 4, 4), batch_size=2, crop_size=32, synthetic_fraction=1.0,
                        synthetic_tools=("mug_03",), stat_frames=1, device="cpu", eval_every=0, capture_fraction=cf)
        return m._stream((), *m._validate())

    plain = CNNDetector(n_steps=1, widths=(4, 4, 4), batch_size=2, crop_size=32, synthetic_fraction=1.0,
                        synthetic_tools=("mug_03",), stat_frames=1, device="cpu", eval_every=0)
    np.testing.assert_array_equal(stream(0.0).batch(0)[0], plain._stream((), *plain._validate()).batch(0)[0])
    seen = []
    monkeypatch.setattr(cnn_train.CropStream, "_render", lambda self, tool, view, rseed, capture=None:
                        seen.append(capture) or _step_frame(rseed % 97))
    st = stream(0.5)
    for k in range(200):
        st.draw_frame(st.rng(k))
    caps = [c for c in seen if c is not None]
    assert 0.4 < len(caps) / len(seen) < 0.6
    assert {c[0] for c in caps} == set(SUPPORTS) and {c[1] for c in caps} == set(SENSORS)
    monkeypatch.undo()
    a = stream(1.0)._render("mug_03", 0, 5, ("cloth", "other"))
    b = stream(1.0)._render("mug_03", 0, 5)
    assert a.shape == b.shape and not np.array_equal(a.depth, b.depth)
    with pytest.raises(ConfigError, match="capture_fraction"):
        CNNDetector(capture_fraction=1.5).fit()


def test_resume_from_a_checkpoint_equals_an_uninterrupted_run(step_frames, tmp_path):
    params = dict(n_steps=6, checkpoint_every=3, random_state=3, **TINY)
    full = CNNDetector(checkpoint=tmp_path / "full.npz", **params).fit(step_frames)
    ck = tmp_path / "killed.npz"
    killed = CNNDetector(checkpoint=ck, **params).fit(step_frames, callback=lambda info: info["step"] < 4)
    assert killed.stopped_ and killed.n_steps_done_ == 4
    resumed = CNNDetector(checkpoint=ck, **params).fit(step_frames, resume=ck)
    a, b = full.network_.state_dict(), resumed.network_.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    np.testing.assert_array_equal(full.loss_curve_, resumed.loss_curve_)
    assert resumed.n_steps_done_ == 6
    with pytest.raises(ConfigError, match="other parameters"):
        CNNDetector(checkpoint=ck, **{**params, "learning_rate": 0.5}).fit(step_frames, resume=ck)


def test_fit_or_reuse_resumes_a_stopped_run_reuses_a_finished_one_and_retrains_a_damaged_file(step_frames,
                                                                                                tmp_path):
    params = dict(n_steps=6, checkpoint_every=3, random_state=3, **TINY)
    full = CNNDetector(**params).fit(step_frames)
    path = tmp_path / "net.npz"
    ck = tmp_path / "net.npz.ckpt.npz"
    CNNDetector(checkpoint=ck, **params).fit(step_frames, callback=lambda info: info["step"] < 4)  # "killed" at 4
    seen = []
    with pytest.MonkeyPatch.context() as mp:
        fit = CNNDetector.fit
        mp.setattr(CNNDetector, "fit", lambda self, *a, **k: seen.append(k.get("resume")) or fit(self, *a, **k))
        model, seconds = fit_or_reuse(CNNDetector(**params), path, step_frames)
        assert seen == [ck] and seconds > 0 and path.is_file() and not ck.exists()
        a, b = full.network_.state_dict(), model.network_.state_dict()
        assert all(torch.equal(a[k], b[k]) for k in a) and model.checkpoint is None
        again, seconds = fit_or_reuse(CNNDetector(**{**params, "device": "cpu", "progress": False}), path, step_frames)
        assert seen == [ck] and seconds == 0.0                       # reused: no training
        assert all(torch.equal(a[k], again.network_.state_dict()[k]) for k in a)
        other, _ = fit_or_reuse(CNNDetector(**{**params, "learning_rate": 0.5}), path, step_frames)
        assert seen == [ck, None]                                    # other parameters: trained afresh
        path.write_bytes(b"not a model file")
        with pytest.warns(UserWarning, match="not reused"):
            fit_or_reuse(CNNDetector(**params), path, step_frames)
        assert len(seen) == 3 and CNNDetector.load(path).n_steps_done_ == 6


# -------------------------------------------------------------- model files
def test_model_file_round_trip_and_a_flipped_byte_is_refused(fitted, step_frames, tmp_path):
    path = tmp_path / "cnn.npz"
    digest = fitted.save(path)
    assert len(digest) == 64
    m = CNNDetector.load(path)
    assert m.model_meta_["model"] == "CNN" and m.model_meta_["method"] == "cnn"
    assert m.get_params() == fitted.get_params()
    for f in step_frames[:2]:
        np.testing.assert_array_equal(m.predict_proba(f), fitted.predict_proba(f))
        np.testing.assert_array_equal(m.predict(f), fitted.predict(f))
    data = bytearray(path.read_bytes())
    for pos in (len(data) // 2, len(data) - 40):
        bad = bytearray(data)
        bad[pos] ^= 0x01
        p2 = tmp_path / f"bad{pos}.npz"
        p2.write_bytes(bytes(bad))
        with pytest.raises(ModelFileError):
            CNNDetector.load(p2)


def test_predict_frame_matches_the_srf_interface(fitted, step_frames):
    f = step_frames[2]
    pred = fitted.predict_frame(f)
    assert pred.labels.shape == f.shape and pred.labels.dtype == np.uint8
    assert pred.proba.shape == f.shape + (8,) and pred.points.shape == f.shape + (3,)
    np.testing.assert_array_equal(pred.labels, fitted.predict(f))


def test_frames_of_other_resolutions_are_resampled_and_mapped_back(fitted):
    big = _step_frame(5, size=112)
    big = Frame(big.rgb, big.depth, Intrinsics(2 * WORKING_FOCAL, 2 * WORKING_FOCAL, 55.5, 55.5), big.labels)
    assert working_frame(big).shape == (56, 56)
    P = fitted.predict_proba(big)
    assert P.shape == (112, 112, 8) and np.all((P >= 0) & (P <= 1))


def test_bad_parameters_and_a_missing_torch_say_what_is_wrong(step_frames, monkeypatch):
    with pytest.raises(ConfigError, match="crop_size"):
        CNNDetector(crop_size=3, **{k: v for k, v in TINY.items() if k != "crop_size"}).fit(step_frames)
    with pytest.raises(ConfigError, match="device"):
        CNNDetector(**{**TINY, "device": "tpu"}).fit(step_frames)
    monkeypatch.setattr(_torch, "torch", None)
    with pytest.raises(MissingDependencyError, match=r"shmp\[cnn\]"):
        _torch.require_torch()


# ------------------------------------------------------- fine-tuning, temperature
def test_warm_start_fine_tunes_the_fitted_network_and_records_where_it_started(fitted, step_frames):
    import copy

    tuned = copy.deepcopy(fitted).set_params(n_steps=2, warm_start=True, learning_rate=1e-2)
    first = tuned.network_.state_dict()["conv_1.weight"].clone()
    tuned.fit(step_frames[:2])
    assert tuned.n_steps_done_ == 2 and tuned.data_manifest_["init"]["n_steps"] == fitted.n_steps_done_
    np.testing.assert_array_equal(tuned.input_mean_, fitted.input_mean_)  # the standardisation is kept
    moved = tuned.network_.state_dict()["conv_1.weight"]
    assert not torch.equal(moved, first)
    assert torch.equal(fitted.network_.state_dict()["conv_1.weight"], first)  # the source is untouched
    # the same start without warm_start is a fresh network
    fresh = copy.deepcopy(fitted).set_params(n_steps=2, learning_rate=1e-2).fit(step_frames[:2])
    assert "init" not in fresh.data_manifest_
    with pytest.raises(ConfigError, match="warm_start"):
        copy.deepcopy(fitted).set_params(warm_start=True, widths=(4, 4, 4)).fit(step_frames[:2])


def test_recalibrate_picks_the_temperature_of_the_best_fw_and_keeps_the_ranking(fitted, step_frames, tmp_path):
    import copy

    from shmp.cnn.detector import TEMPERATURES

    m = copy.deepcopy(fitted)
    frames = step_frames[:3]
    before = m.predict_proba(frames[0])
    m.recalibrate(frames, temperatures=(0.25, 1.0, 4.0))
    info = m.recalibration_
    assert info["criterion"] == "fw" and info["n_frames"] == 3 and info["temperature_before"] == 1.0
    assert m.temperature_ == info["temperatures"][int(np.argmax(info["scores"]))]
    # the scores are the held-out F^w of each candidate's maps
    for T, score in zip(info["temperatures"], info["scores"]):
        m.temperature_ = T
        ev = Evaluation("full")
        for f in frames:
            P = m.predict_proba(f)
            ev.add(np.argmax(P, axis=2).astype(np.uint8), P, f.labels)
        assert ev.to_dict()["mean"]["fw"] == pytest.approx(score, abs=1e-9)
    assert len(set(np.round(info["scores"], 6))) > 1  # the temperature matters
    m.temperature_ = info["temperature"]
    after = m.predict_proba(frames[0])
    # a temperature scales the logits: the order of the affordances at each pixel is kept
    np.testing.assert_array_equal(np.argsort(before[..., 1:], axis=2, kind="stable")[..., -1],
                                  np.argsort(after[..., 1:], axis=2, kind="stable")[..., -1])
    # saved and read back with the model
    path = tmp_path / "recal.npz"
    m.save(path)
    again = CNNDetector.load(path)
    assert again.temperature_ == m.temperature_ and again.data_manifest_["recalibration"]["n_frames"] == 3
    np.testing.assert_array_equal(again.predict_proba(frames[0]), after)
    # the NLL criterion: a bounded search; sharper maps are chosen for over-soft logits
    soft = copy.deepcopy(fitted)
    soft.recalibrate(frames, criterion="nll")
    assert 0.05 <= soft.temperature_ <= 20
    assert len(TEMPERATURES) == 31 and min(TEMPERATURES) == pytest.approx(0.02 / 200 ** (9 / 21)) and max(TEMPERATURES) == pytest.approx(4)
    assert np.allclose(np.diff(np.log(TEMPERATURES)), np.log(200) / 21) and any(np.isclose(TEMPERATURES, 0.02))
    with pytest.raises(ConfigError):
        soft.recalibrate(frames, criterion="brier")
    with pytest.raises(ConfigError):
        soft.recalibrate(frames, temperatures=(0.0,))


def test_recalibrate_per_affordance_picks_each_affordances_best_offset(fitted, step_frames, tmp_path):
    import copy

    from shmp.cnn.detector import OFFSETS

    frames = []
    for f in step_frames[:4]:  # the blocks' left halves "cut" (2), the rest "pound" (5)
        lab = f.labels.copy()
        ys, xs = np.nonzero(lab == 5)
        lab[(lab == 5) & (np.arange(lab.shape[1])[None] < (xs.min() + xs.max()) // 2)] = 2
        frames.append(Frame(f.rgb, f.depth, f.intrinsics, lab))
    grid = (0.1, 0.3, 1.0, 3.0)
    m = copy.deepcopy(fitted).recalibrate(frames, criterion="fw-affordance", temperatures=grid)
    info = m.recalibration_
    common = copy.deepcopy(fitted).recalibrate(frames, criterion="fw", temperatures=grid)
    assert m.temperature_ == common.temperature_ and common.affordance_offsets_ is None  # the temperature of "fw"
    scores = np.asarray(info["affordance_scores"])                       # (offsets, 7); -1: no frame has it
    assert info["offsets"] == list(OFFSETS) and scores.shape == (len(OFFSETS), 7)
    for k, a in enumerate(AFFORDANCES):
        if a in ("cut", "pound"):
            assert scores[list(OFFSETS).index(m.affordance_offsets_[k]), k] == scores[:, k].max()
        else:
            assert (scores[:, k] == -1).all() and m.affordance_offsets_[k] == 0.0
    assert len(set(np.round(scores[:, 1], 6))) > 1  # the offset matters for cut
    # each map is sigmoid((z_k - b_k) / T)
    z = fitted.decision_function(frames[0])
    P = m.predict_proba(frames[0])
    for k in (1, 4):
        want = 1 / (1 + np.exp(-(z[k] - m.affordance_offsets_[k]) / m.temperature_))
        np.testing.assert_allclose(P[..., k + 1], want, atol=1e-5)
    # no affordance scores lower than with the common temperature alone
    def fw(model):
        ev = Evaluation("full")
        for f in frames:
            Q = model.predict_proba(f)
            ev.add(np.argmax(Q, axis=2).astype(np.uint8), Q, f.labels)
        return ev.to_dict()["affordances"]
    mine, theirs = fw(m), fw(common)
    for a in ("cut", "pound"):
        assert mine[a]["fw"] >= theirs[a]["fw"] - 1e-9
    # "fw-offset": one offset for every affordance, the best mean F^w among OFFSETS at the same temperature
    one = copy.deepcopy(fitted).recalibrate(frames, criterion="fw-offset", temperatures=grid)
    means = np.asarray(one.recalibration_["offset_scores"])
    assert one.temperature_ == common.temperature_ and len(set(one.affordance_offsets_)) == 1
    assert means[list(OFFSETS).index(one.affordance_offsets_[0])] == means.max() and len(set(np.round(means, 6))) > 1
    assert one.describe_calibration() == (f"temperature {one.temperature_:.3g} and one logit offset "
                                          f"({one.affordance_offsets_[0]:g}) for every affordance")
    assert m.describe_calibration().endswith("a logit offset per affordance") and common.describe_calibration() == (
        f"temperature {common.temperature_:.3g}")
    np.testing.assert_allclose(means[list(OFFSETS).index(0.0)], common.recalibration_["scores"][
        common.recalibration_["temperatures"].index(common.temperature_)], atol=1e-12)
    path = tmp_path / "per.npz"
    m.save(path)
    again = CNNDetector.load(path)
    np.testing.assert_array_equal(again.affordance_offsets_, m.affordance_offsets_)
    np.testing.assert_array_equal(again.predict_proba(frames[0]), P)
    again.recalibrate(frames, temperatures=grid)                           # "fw": no offsets again
    assert again.affordance_offsets_ is None


def test_recalibrate_auto_chooses_the_criterion_on_halves_of_the_tools_and_runs_the_network_once(
        fitted, step_frames, monkeypatch):
    """"auto": "fw" or "fw-affordance", each fitted on one half of the tools and scored on the other (both ways,
    recomputed here through predict_proba), the better refitted on every frame; one network pass per frame."""
    import copy

    from shmp.cnn.detector import AUTO_CRITERIA
    from shmp.io.frame import FrameId

    tools = ["b_01", "a_01", "c_01", "a_01", "d_01", "b_01"]  # two frames each of a and b (a copy goes with its tool)
    frames = []
    for f, tool in zip(step_frames, tools):
        lab = f.labels.copy()
        ys, xs = np.nonzero(lab == 5)
        lab[(lab == 5) & (np.arange(lab.shape[1])[None] < (xs.min() + xs.max()) // 2)] = 2
        frames.append(Frame(f.rgb, f.depth, f.intrinsics, lab, id=FrameId(tool, len(frames))))
    grid = (0.1, 0.3, 1.0, 3.0)
    calls = []
    run = CNNDetector.decision_function
    monkeypatch.setattr(CNNDetector, "decision_function", lambda self, f: calls.append(f.name) or run(self, f))
    m = copy.deepcopy(fitted).recalibrate(frames, criterion="auto", temperatures=grid)
    assert sorted(calls) == sorted(f.name for f in frames)  # every candidate scored on one pass's logits
    chosen = m.recalibration_["chosen"]
    assert chosen["halves"] == [["a_01", "c_01"], ["b_01", "d_01"]]  # sorted, alternately

    def mean_fw(model, fs):
        ev = Evaluation("full")
        for f in fs:
            P = model.predict_proba(f)
            ev.add(np.argmax(P, axis=2).astype(np.uint8), P, f.labels)
        return ev.to_dict()["mean"]["fw"]

    halves = [[f for f in frames if f.id.tool in h] for h in chosen["halves"]]
    want = {c: [] for c in AUTO_CRITERIA}
    assert AUTO_CRITERIA == ("fw", "fw-offset", "fw-affordance")
    for fit_on, score_on in ((0, 1), (1, 0)):
        for crit in want:
            ref = copy.deepcopy(fitted).recalibrate(halves[fit_on], criterion=crit, temperatures=grid)
            want[crit].append(mean_fw(ref, halves[score_on]))
    for crit in want:
        np.testing.assert_allclose(chosen["inner_fw"][crit], want[crit], atol=1e-6)
    means = [np.mean(want[c]) for c in AUTO_CRITERIA]
    best = next(c for c, v in zip(AUTO_CRITERIA, means) if v >= max(means) - 1e-6)  # ties: the simpler
    assert chosen["criterion"] == best == m.recalibration_["criterion"]
    ref = copy.deepcopy(fitted).recalibrate(frames, criterion=best, temperatures=grid)  # refitted on every frame
    assert m.temperature_ == ref.temperature_
    assert (m.affordance_offsets_ is None) == (best == "fw") == (ref.affordance_offsets_ is None)
    if best != "fw":
        np.testing.assert_array_equal(m.affordance_offsets_, ref.affordance_offsets_)
    one = copy.deepcopy(fitted).recalibrate(frames[1:2] + frames[3:4], criterion="auto", temperatures=grid)
    assert one.recalibration_["criterion"] == "fw" and one.recalibration_["chosen"]["inner_fw"]["fw"] == []


def test_a_temperature_is_applied_to_the_logits_as_sigmoid_of_z_over_t(fitted, step_frames):
    import copy

    m = copy.deepcopy(fitted)
    f = step_frames[0]
    z = m.decision_function(f)
    m.temperature_ = 0.5
    P = m.predict_proba(f)
    p = 1 / (1 + np.exp(-z / 0.5))
    np.testing.assert_allclose(P[..., 1:], np.moveaxis(p, 0, 2), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(P[..., 0], np.prod(1 - np.moveaxis(p, 0, 2), axis=2), rtol=1e-4, atol=1e-6)


def test_memory_bounds_the_input_cache_and_refuses_a_batch_that_cannot_fit(step_frames):
    from shmp.cnn.train import CropStream

    kinds = resolve_kinds("all")
    one = 4 * 8 * 56 * 56                                   # bytes of one cached 56x56 stack
    stream = CropStream(step_frames, kinds, synthetic_fraction=0.0, crop_size=32, batch_size=4,
                        cache_bytes=2 * one + 10, seed=0)
    free = CropStream(step_frames, kinds, synthetic_fraction=0.0, crop_size=32, batch_size=4, seed=0)
    for step in range(6):
        a, b = stream.batch(step), free.batch(step)
        for x, y in zip(a, b):                               # the bound changes no batch
            np.testing.assert_allclose(x, y, atol=1e-5)
    assert len(stream._cache) == 2 and stream._cached_bytes <= 2 * one + 10
    assert len(free._cache) > 2
    with pytest.raises(ConfigError, match="memory"):
        CNNDetector(n_steps=1, memory="64MB", **{**TINY, "widths": (64, 128, 256), "crop_size": 96}).fit(step_frames)
    with pytest.raises(ConfigError, match="memory"):
        CNNDetector(n_steps=1, memory="lots", **TINY).fit(step_frames)
    m = CNNDetector(n_steps=2, memory="2GB", random_state=0, **TINY).fit(step_frames)
    ref = CNNDetector(n_steps=2, random_state=0, **TINY).fit(step_frames)
    assert all(torch.equal(v, ref.network_.state_dict()[k]) for k, v in m.network_.state_dict().items())


def test_roi_support_plane_makes_everything_off_the_tool_certain_background(fitted):
    import copy

    from shmp.geometry import backproject, clean_depth, support_plane_roi
    from shmp.model.prediction import with_roi
    from shmp.synthetic import sample_frame

    frame = sample_frame("mug_01", seed=3, size=(160, 120))
    whole = fitted.predict_proba(frame)
    m = with_roi(copy.deepcopy(fitted), "support-plane")
    assert m.roi == "support-plane" and fitted.roi is None
    P = m.predict_proba(frame)
    roi = support_plane_roi(backproject(clean_depth(frame.depth)[0], frame.intrinsics), frame.rgb)
    assert 0 < roi.mean() < 0.5
    np.testing.assert_array_equal(P[roi], whole[roi])
    assert (P[~roi][:, 0] == 1).all() and (P[~roi][:, 1:] == 0).all()
    with pytest.raises(ConfigError, match="roi"):
        CNNDetector(roi="table", **TINY).fit([frame])


def test_roi_auto_records_the_region_labelled(fitted):
    """``roi="auto"``: the support plane's region of a tool on its board, recorded in the prediction; a
    frame with no support plane (every depth the same distance off a wall-less void: random depths) is
    labelled whole, as the network alone labels it."""
    import copy

    from shmp.geometry import backproject, clean_depth, grow_to_labels, region_of_interest
    from shmp.model.prediction import with_roi
    from shmp.synthetic import sample_frame

    frame = sample_frame("mug_01", seed=3, size=(160, 120))
    m = with_roi(copy.deepcopy(fitted), "auto")
    pred = m.predict_frame(frame)
    roi, choice = region_of_interest(backproject(clean_depth(frame.depth)[0], frame.intrinsics), frame.rgb)
    assert pred.region == choice == "support-plane"
    whole = fitted.predict_frame(frame)
    kept = grow_to_labels(roi, whole.labels)  # the region, and the labelled regions that touch it
    assert (pred.labels[~kept] == 0).all() and whole.region == "whole-frame"
    np.testing.assert_array_equal(pred.proba[kept], whole.proba[kept])
    rng = np.random.default_rng(0)
    frame.depth = rng.uniform(0.5, 1.5, frame.depth.shape).astype(np.float32)
    pred = m.predict_frame(frame)
    assert pred.region == "whole-frame"
    np.testing.assert_array_equal(pred.proba, fitted.predict_proba(frame))


def test_the_memory_estimate_counts_the_parameters_of_table_31():
    import shmp.cnn.detector as det

    m = CNNDetector(memory="64GB", batch_size=1, crop_size=96)
    net = AffordanceCNN(CNNConfig(8))
    n = sum(int(np.prod(v.shape)) for v in net.state_dict().values())
    got = m._memory(resolve_kinds("all"))
    assert got == (64 * 10**9) // 2
    # the refusal's threshold moves with the parameter count: 16 bytes a parameter
    acts = 8 * 96 * 96 + 2 * 7 * 96 * 96 + sum(c * h * w for _, (c, h, w) in layer_shapes(CNNConfig(8), (96, 96)))
    need = 4 * (3 * acts + 4 * n) + det.TORCH_OVERHEAD
    CNNDetector(memory=2 * need + 2, batch_size=1, crop_size=96)._memory(resolve_kinds("all"))
    with pytest.raises(ConfigError, match="memory"):
        CNNDetector(memory=2 * need - 200, batch_size=1, crop_size=96)._memory(resolve_kinds("all"))
