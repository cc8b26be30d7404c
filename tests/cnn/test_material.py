"""The two-stream network of thesis chapter 4 (section 4.3, Fig. 4.1b): :class:`shmp.cnn.CNNMaterialDetector`."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from shmp.cnn import (  # noqa: E402
    TABLE_31_INPUT,
    WORKING_FOCAL,
    CNNDetector,
    CNNMaterialDetector,
    CropStream,
    MaterialCNNConfig,
    TwoStreamCNN,
    two_stream_shapes,
)
from shmp.cnn.train import IGNORE_MATERIAL, material_loss  # noqa: E402
from shmp.core.errors import ConfigError, ModelFileError  # noqa: E402
from shmp.core.labels import N_MATERIAL_CLASSES, material_id  # noqa: E402
from shmp.io.frame import Frame, Intrinsics  # noqa: E402
from shmp.model import load_estimator  # noqa: E402

torch.set_num_threads(1)

TINY = {"widths": (8, 8, 8), "batch_size": 4, "crop_size": 32, "synthetic_fraction": 0.0,
        "augment_fraction": 0.0, "stat_frames": 0, "device": "cpu", "eval_every": 0}
METAL, WOOD = material_id("metal"), material_id("wood")


def _colour_frame(seed: int, size: int = 64, materials: bool = True) -> Frame:
    """A grey board at 0.8 m with a raised red block (metal, ``cut``) and a flat blue patch (wood, no affordance):
    the material is a function of the colour alone."""
    rng = np.random.default_rng(seed)
    k = Intrinsics(WORKING_FOCAL, WORKING_FOCAL, (size - 1) / 2, (size - 1) / 2)
    depth = np.full((size, size), 0.8, np.float32) + rng.normal(0, 5e-4, (size, size)).astype(np.float32)
    rgb = np.clip(rng.normal(128, 8, (size, size, 3)), 0, 255).astype(np.uint8)
    labels = np.zeros((size, size), np.uint8)
    mats = np.zeros((size, size), np.uint8)
    for colour, mat, raised, left in (((220, 30, 30), METAL, True, 2), ((30, 30, 220), WOOD, False, size // 2 + 2)):
        h, w = rng.integers(18, 24, size=2)
        y0, x0 = int(rng.integers(2, size - 26)), left + int(rng.integers(0, size // 2 - 27))
        s = np.s_[y0:y0 + h, x0:x0 + w]
        rgb[s] = colour
        mats[s] = mat
        if raised:
            depth[s] -= 0.04
            labels[s] = 2
        else:
            labels[s] = 0
    return Frame(rgb, depth, k, labels, None, None, mats if materials else None)


@pytest.fixture(scope="module")
def frames():
    return [_colour_frame(s) for s in range(6)]


@pytest.fixture(scope="module")
def fitted(frames):
    return CNNMaterialDetector(n_steps=3, random_state=0, **TINY).fit(frames)


# ------------------------------------------------------------------ network
def test_both_streams_have_the_layers_of_table_31_and_the_same_output_grid():
    cfg = MaterialCNNConfig(geometry_channels=4)
    shapes = two_stream_shapes(cfg, TABLE_31_INPUT)
    assert shapes["geometry"][-1] == ("conv_class", (7, 50, 68))
    assert shapes["material"][-1] == ("conv_class", (N_MATERIAL_CLASSES, 50, 68))
    assert [s[1][1:] for s in shapes["geometry"]] == [s[1][1:] for s in shapes["material"]]
    assert shapes["material"][0] == ("conv_1", (64, 105, 140))  # the same structure, on RGB
    small = MaterialCNNConfig(geometry_channels=4, widths=(4, 4, 4), material_widths=(3, 5, 6))
    net = TwoStreamCNN(small)
    out = net.streams(torch.zeros(2, 7, 60, 80))
    want = two_stream_shapes(small, (60, 80))
    assert tuple(out["affordance0"].shape) == (2, *want["geometry"][-1][1])
    assert tuple(out["material"].shape) == (2, *want["material"][-1][1])
    assert out["affordance"].shape == out["affordance0"].shape
    assert tuple(net(torch.zeros(1, 7, 60, 80), output_size=(60, 80)).shape) == (1, 7, 60, 80)
    with pytest.raises(ConfigError, match="geometric channels then RGB"):
        net(torch.zeros(1, 4, 60, 80))
    with pytest.raises(ConfigError, match="odd"):
        MaterialCNNConfig(fuse_kernel=2)


def test_the_combination_is_y_a0_plus_f_of_y_a0_plus_f_of_y_m():
    torch.manual_seed(0)
    net = TwoStreamCNN(MaterialCNNConfig(geometry_channels=4, widths=(4, 4, 4), material_widths=(4, 4, 4)))
    x = torch.randn(1, 7, 40, 40)
    out = net.streams(x)
    assert torch.equal(out["affordance"], out["affordance0"])  # F starts at zero: the geometry stream's own map
    with torch.no_grad():
        for conv in (net.fuse_affordance, net.fuse_material):
            conv.weight.normal_()
            conv.bias.normal_()
        out = net.streams(x)
        ya0 = net.geometry(x[:, :4]).numpy()[0]  # the streams alone, on their own channels
        ym = net.material(x[:, 4:]).numpy()[0]
    Wa = net.fuse_affordance.weight.detach().numpy()[:, :, 0, 0]
    Wm = net.fuse_material.weight.detach().numpy()[:, :, 0, 0]
    ba, bm = net.fuse_affordance.bias.detach().numpy(), net.fuse_material.bias.detach().numpy()
    by_hand = (ya0 + np.einsum("oc,chw->ohw", Wa, ya0) + ba[:, None, None]
               + np.einsum("oc,chw->ohw", Wm, ym) + bm[:, None, None])
    np.testing.assert_allclose(out["affordance"].numpy()[0], by_hand, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(out["material"].numpy()[0], ym, rtol=1e-5, atol=1e-6)


def test_without_material_gradient_the_affordance_loss_leaves_the_material_stream_alone():
    for grad in (True, False):
        torch.manual_seed(0)
        net = TwoStreamCNN(MaterialCNNConfig(geometry_channels=4, widths=(4, 4, 4), material_widths=(4, 4, 4),
                                             material_gradient=grad))
        with torch.no_grad():
            net.fuse_material.weight.normal_()
        x = torch.randn(2, 7, 32, 32)
        y, m = torch.rand(2, 7, 32, 32).round(), torch.ones(2, 32, 32)
        mats = torch.full((2, 32, 32), IGNORE_MATERIAL, dtype=torch.int64)  # no material labels: affordance loss only
        loss = material_loss(1.0)(net, x, y, m, mats)
        loss.backward()
        g = net.material.conv_1.weight.grad
        assert torch.isfinite(loss)
        assert (g is not None and float(g.abs().sum()) > 0) == grad


# ------------------------------------------------------------------ training
def test_a_planted_material_pattern_is_learned(frames):
    model = CNNMaterialDetector(n_steps=150, random_state=0, learning_rate=1e-2, **{**TINY, "crop_size": 48})
    model.fit(frames)
    for seed in (100, 101, 102):
        test = _colour_frame(seed)
        pred = model.predict_materials(test)
        assert pred.dtype == np.uint8 and pred.shape == test.shape
        for mat in (0, METAL, WOOD):
            region = test.materials == mat
            assert (pred[region] == mat).mean() > 0.75, (seed, mat)
    P = model.predict_material_proba(test)
    assert P.shape == (*test.shape, N_MATERIAL_CLASSES)
    np.testing.assert_allclose(P.sum(axis=2), 1.0, atol=1e-5)
    assert model.loss_curve_[-1] < model.loss_curve_[0]


def test_the_same_seed_gives_the_same_weights(frames, fitted):
    again = CNNMaterialDetector(n_steps=3, random_state=0, **TINY).fit(frames)
    for (k, a), (_, b) in zip(fitted.network_.state_dict().items(), again.network_.state_dict().items()):
        assert torch.equal(a, b), k
    other = CNNMaterialDetector(n_steps=3, random_state=1, **TINY).fit(frames)
    assert not torch.equal(other.network_.material.conv_1.weight, fitted.network_.material.conv_1.weight)


def test_frames_without_material_labels_train_the_affordance_output_only(frames):
    plain = [_colour_frame(s, materials=False) for s in range(3)]
    model = CNNMaterialDetector(n_steps=3, random_state=0, **TINY).fit(plain + list(frames[:2]))
    assert np.all(np.isfinite(model.loss_curve_))
    stream = model._stream(plain, model.kinds_, ())
    x, t, m, mats = stream.batch(0)
    assert x.shape[1] == 4 + 3 and np.all(mats == IGNORE_MATERIAL)  # Depth + SNorm, then RGB
    only_plain = CNNMaterialDetector(n_steps=2, random_state=0, **TINY).fit(plain)
    assert np.all(np.isfinite(only_plain.loss_curve_))


def test_the_extended_stream_renders_objects_alone_with_their_materials():
    stream = CropStream([], ("depth", "normal"), synthetic_tools=("knife_01",), synthetic_fraction=1.0,
                        crop_size=32, batch_size=2, extended=True, synthetic_objects=("apple_01",),
                        object_fraction=1.0, materials=True, positive_fraction=0.0)
    x, t, m, mats = stream.batch(0)
    assert x.shape == (2, 4 + 3, 32, 32) and t.max() == 0  # a non-tool object affords nothing
    assert set(np.unique(mats)) <= set(range(N_MATERIAL_CLASSES))
    plain = CropStream([], ("depth",), synthetic_tools=("knife_01",), synthetic_fraction=1.0, crop_size=32,
                       batch_size=1)
    assert len(plain.batch(0)) == 3  # the chapter-3 stream is as it was


# ------------------------------------------------------------------ files and inference
def test_model_file_round_trip_through_load_estimator_and_a_flipped_byte_is_refused(fitted, frames, tmp_path):
    path = tmp_path / "m.npz"
    fitted.save(path)
    back = load_estimator(path)
    assert type(back) is CNNMaterialDetector and back.model_meta_["method"] == "cnn-material"
    assert back.config_ == fitted.config_
    np.testing.assert_array_equal(back.predict_proba(frames[0]), fitted.predict_proba(frames[0]))
    np.testing.assert_array_equal(back.predict_materials(frames[0]), fitted.predict_materials(frames[0]))
    with pytest.raises(ModelFileError, match="not a CNN model"):
        CNNDetector.load(path)  # a two-stream file is not read as the single network
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    bad = tmp_path / "bad.npz"
    bad.write_bytes(bytes(data))
    with pytest.raises(ModelFileError):
        load_estimator(bad)


def test_predict_frame_carries_the_material_map(fitted, frames):
    pred = fitted.predict_frame(frames[0])
    assert pred.labels.shape == frames[0].shape and pred.proba.shape == (*frames[0].shape, 8)
    np.testing.assert_array_equal(pred.materials, fitted.predict_materials(frames[0]))
    single = CNNDetector(n_steps=1, random_state=0, **TINY).fit(frames)
    assert single.predict_frame(frames[0]).materials is None


def test_bad_material_parameters_say_which(frames):
    with pytest.raises(ConfigError, match="fuse_kernel"):
        CNNMaterialDetector(fuse_kernel=2, **TINY).fit(frames)
    with pytest.raises(ConfigError, match="material_widths"):
        CNNMaterialDetector(material_widths=(1, 2), **TINY).fit(frames)
    with pytest.raises(ConfigError, match="synthetic_objects"):
        CNNMaterialDetector(synthetic_objects=("teapot_01",), **TINY).fit(frames)
