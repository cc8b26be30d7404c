"""HMPEncoder: layout, pooling against a plain numpy reference, determinism, state."""

from __future__ import annotations

import dataclasses
import io
import json

import numpy as np
import pytest

from shmp.core.errors import ConfigError, ModelFileError
from shmp.hmp import (
    ARCHITECTURES,
    HMPConfig,
    HMPEncoder,
    LayerConfig,
    coding,
    get_architecture,
)
from shmp.hmp import _kernels as hk
from shmp.sparse import batch_omp

H, W = 64, 80


def _maps(seed):
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[:H, :W] / 9.0
    g = np.sin(x * rng.uniform(0.5, 2) + rng.uniform(0, 6)) * np.cos(y * rng.uniform(0.5, 2))
    g = g + 0.1 * rng.standard_normal((H, W))
    n = np.stack([np.cos(g), np.sin(g), g**2], axis=-1)
    return {"depth": g[..., None].astype(np.float32), "normal": n.astype(np.float32)}


def _segments(seed=0):
    rng = np.random.default_rng(seed)
    seg = (np.arange(H)[:, None] // 16) * 5 + (np.arange(W)[None, :] // 16)
    seg = seg.astype(np.int64)
    seg[rng.integers(0, H), rng.integers(0, W)] = seg.max() + 1  # a one-pixel segment
    return seg


@pytest.fixture(scope="module")
def fitted():
    frames = [_maps(s) for s in range(3)]
    return HMPEncoder(architecture="tiny", random_state=0).fit(frames), frames


@pytest.fixture(scope="module")
def fitted_channel():
    frames = [_maps(s) for s in range(3)]
    cfg = dataclasses.replace(get_architecture("tiny"), patch_norm="channel")
    return HMPEncoder(config=cfg, random_state=0).fit(frames), frames


def test_layout(fitted):
    enc, _ = fitted
    cfg = get_architecture("tiny")
    assert enc.kinds_ == ("depth", "normal")
    widths = {k: [cfg.layer1.atoms_for(c), cfg.layer2.n_atoms, cfg.layer3.n_atoms]
              for k, c in (("depth", 1), ("normal", 3))}
    assert enc.n_features_out_ == sum(map(sum, widths.values())) == len(enc.feature_names_out_)
    stop = 0
    for k in enc.kinds_:
        for (path, layer), w in zip((("P1", 1), ("P1", 2), ("P2", 3)), widths[k]):
            sl = enc.feature_slices_[(k, path, layer)]
            assert sl.start == stop and sl.stop - sl.start == w
            assert enc.feature_names_out_[sl.start] == f"{k}/{path}/L{layer}/0"
            stop = sl.stop
    assert enc.dictionaries_[("normal", 1)].shape == (12, 75)
    assert enc.dictionaries_[("normal", 2)].shape == (16, 16 * 12)
    assert enc.dictionaries_[("depth", 3)].shape == (16, 9 * 16)
    cols = enc.columns(kinds=["normal"], layers=[1, 2])
    np.testing.assert_array_equal(cols, np.arange(enc.feature_slices_[("normal", "P1", 1)].start,
                                                  enc.feature_slices_[("normal", "P1", 2)].stop))


def _ref_layer(inp, D, T, s, first, min_norm=0.1, patch_norm="bo"):
    """Dense |codes| of every valid position, by explicit loops over patches.

    Layer 1 after Bo et al.'s HMP code (``patch_norm="bo"``): the patch as one
    ``C * s * s`` column, its mean (``remove_dc``) removed, and the absolute
    codes divided by ``sqrt(C * s * s)``; ``"channel"``: each channel's mean
    removed, codes unscaled.
    """
    h, w, C = inp.shape
    ph, pw = h - s + 1, w - s + 1
    P = np.empty((ph, pw, C * s * s), dtype=np.float32)
    for i in range(ph):
        for j in range(pw):
            patch = inp[i:i + s, j:j + s, :].transpose(2, 0, 1).astype(np.float64)  # (C, s, s)
            if first and patch_norm == "channel":
                patch = patch - patch.mean(axis=(1, 2), keepdims=True)
            v = patch.ravel()
            if first and patch_norm == "bo":
                v = v - v.mean()
            if not first:
                v = v / max(np.linalg.norm(v), min_norm)
            P[i, j] = v
    A = np.abs(batch_omp(P.reshape(ph * pw, -1), D, T)).reshape(ph, pw, -1)
    return A / np.sqrt(C * s * s) if first and patch_norm == "bo" else A


def _ref_pool(A, q):
    hp, wp = A.shape[0] // q, A.shape[1] // q
    return A[: hp * q, : wp * q].reshape(hp, q, wp, q, -1).max(axis=(1, 3))


def _ref_segment_max(A, seg, origin, step, n_seg):
    ph, pw, K = A.shape
    out = np.zeros((n_seg, K), dtype=np.float32)
    hit = np.zeros(n_seg, bool)
    for i in range(ph):
        for j in range(pw):
            r = min(int(np.floor(origin + step * i + 0.5)), seg.shape[0] - 1)
            c = min(int(np.floor(origin + step * j + 0.5)), seg.shape[1] - 1)
            out[seg[r, c]] = np.maximum(out[seg[r, c]], A[i, j])
            hit[seg[r, c]] = True
    for s in np.flatnonzero(~hit):  # fallback: position nearest the centroid
        yy, xx = np.nonzero(seg == s)
        i = int(np.clip(np.floor((yy.mean() - origin) / step + 0.5), 0, ph - 1))
        j = int(np.clip(np.floor((xx.mean() - origin) / step + 0.5), 0, pw - 1))
        out[s] = A[i, j]
    return out


@pytest.mark.parametrize("which", ["fitted", "fitted_channel"])
def test_encode_matches_numpy_reference(which, request):
    enc, frames = request.getfixturevalue(which)
    cfg = enc.config_
    norm = cfg.patch_norm
    assert norm == ("bo" if which == "fitted" else "channel")
    seg = _segments()
    n_seg = seg.max() + 1
    X = enc.encode(frames[0], seg)
    assert X.shape == (n_seg, enc.n_features_out_) and X.dtype == np.float32
    for k in enc.kinds_:
        L1, L2, L3 = cfg.layer1, cfg.layer2, cfg.layer3
        A1 = _ref_layer(frames[0][k], enc.dictionaries_[(k, 1)], L1.n_nonzero_coefs, 5, True, patch_norm=norm)
        P1 = _ref_pool(A1, 4)
        A2 = _ref_layer(P1, enc.dictionaries_[(k, 2)], L2.n_nonzero_coefs, 4, False)
        P2 = _ref_pool(A2, 3)
        A3 = _ref_layer(P2, enc.dictionaries_[(k, 3)], L3.n_nonzero_coefs, 3, False)
        # receptive-field centres: layer 1 at 2 + i, pooled 3.5 + 4 i, layer 2 9.5 + 4 i,
        # pooled 13.5 + 12 i, layer 3 25.5 + 12 i
        refs = {1: _ref_segment_max(A1, seg, 2.0, 1.0, n_seg),
                2: _ref_segment_max(A2, seg, 9.5, 4.0, n_seg),
                3: _ref_segment_max(A3, seg, 25.5, 12.0, n_seg)}
        for (kk, path, layer), sl in enc.feature_slices_.items():
            if kk == k:
                np.testing.assert_allclose(X[:, sl], refs[layer], atol=2e-5, err_msg=f"{k} L{layer}")
    # every segment, even the one-pixel one, has non-zero top-layer features
    assert np.all(X[:, enc.columns(layers=[3])].max(axis=1) > 0)


def test_pool_band_kernel_matches_numpy_twin():
    rng = np.random.default_rng(0)
    m, T, K, pw = 60, 3, 7, 10
    idx = np.array([rng.choice(K, T, replace=False) for _ in range(m)], dtype=np.int32)
    idx[:, 2][rng.random(m) < 0.3] = -1
    coef = rng.standard_normal((m, T)).astype(np.float32)
    seg = rng.integers(-1, 5, m).astype(np.int32)
    outs = []
    for fn in (hk.pool_band, hk.pool_band_np):
        pooled = np.zeros((4, 3, K), np.float32)
        so = np.zeros((5, K), np.float32)
        fn(idx, coef, 2, pw, 3, pooled, seg, so)
        outs.append((pooled, so))
    np.testing.assert_array_equal(outs[0][0], outs[1][0])
    np.testing.assert_array_equal(outs[0][1], outs[1][1])


def test_fit_deterministic_and_seeded(fitted):
    enc, frames = fitted
    again = HMPEncoder(preset="tiny", random_state=0).fit(lambda: iter(frames))  # the alias
    other = HMPEncoder(architecture="tiny", random_state=1).fit(frames)
    for key, D in enc.dictionaries_.items():
        assert D.tobytes() == again.dictionaries_[key].tobytes()
    assert json.dumps(again.get_state()[1]) == json.dumps(enc.get_state()[1])
    assert enc.get_state()[1]["params"]["preset"] == "tiny"  # the model file's key
    assert not np.array_equal(enc.dictionaries_[("depth", 1)], other.dictionaries_[("depth", 1)])


def test_state_round_trip_without_pickle(fitted):
    enc, frames = fitted
    arrays, meta = enc.get_state()
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    buf.seek(0)
    with np.load(buf, allow_pickle=False) as z:
        loaded = {k: z[k] for k in z.files}
    enc2 = HMPEncoder.from_state(loaded, json.loads(json.dumps(meta)))
    segs = [_segments(1), _segments(2)]
    a = enc.transform(frames[:2], segs)
    b = enc2.transform(frames[:2], segs)
    assert len(a) == 2
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert enc2.feature_slices_ == enc.feature_slices_
    bad = dict(meta, version=99)
    with pytest.raises(ModelFileError):
        HMPEncoder.from_state(loaded, bad)
    with pytest.raises(ModelFileError):
        HMPEncoder.from_state({k: v for k, v in loaded.items() if "L2" not in k}, meta)


def test_architecture_names():
    assert set(ARCHITECTURES) == {"thesis", "demo", "tiny"}
    assert get_architecture("demo") is ARCHITECTURES["demo"]
    with pytest.raises(ConfigError):
        get_architecture("nope")


def test_single_path_and_custom_config():
    cfg = HMPConfig(layer1=LayerConfig(3, 6, 2, pool_size=2, n_samples=2000, n_iter=2),
                    layer2=LayerConfig(2, 5, 2, n_samples=500, n_iter=2),
                    layer3=LayerConfig(2, 5, 2), paths=("P1",))
    frames = [{"gray": _maps(s)["depth"]} for s in range(2)]
    enc = HMPEncoder(config=cfg, random_state=0).fit(frames)
    assert set(enc.feature_slices_) == {("gray", "P1", 1), ("gray", "P1", 2)}
    X = enc.encode(frames[0], _segments())
    assert X.shape == (_segments().max() + 1, 11)


def test_bad_input_raises(fitted):
    enc, frames = fitted
    with pytest.raises(ConfigError):
        HMPEncoder(architecture="tiny").fit(f for f in frames)  # one-shot generator
    with pytest.raises(ConfigError):
        HMPEncoder(architecture="nope").fit(frames)
    with pytest.raises(ConfigError):
        HMPEncoder(preset="nope").fit(frames)
    with pytest.raises(ConfigError):
        HMPEncoder(architecture="demo", preset="tiny").fit(frames)
    with pytest.raises(ConfigError):
        enc.encode(frames[0], np.zeros((H - 1, W), np.int64))
    with pytest.raises(ConfigError):
        enc.encode({"depth": frames[0]["depth"]}, _segments())
    with pytest.raises(ConfigError):
        HMPEncoder(architecture="tiny").encode(frames[0], _segments())
    with pytest.raises(ConfigError):
        LayerConfig(0, 5, 2)


@pytest.mark.parametrize("C,s,st,first", [(1, 5, 2, 1), (3, 5, 1, 1), (3, 5, 1, 2), (2, 5, 2, 2), (6, 3, 2, 0)])
def test_patch_coding_kernel_matches_numpy_twin(C, s, st, first):
    rng = np.random.default_rng(C)
    inp = rng.standard_normal((23, 19, C)).astype(np.float32)
    ph, pw = (23 - s) // st + 1, (19 - s) // st + 1
    ref = hk.extract_patches_np(inp, s, st, 1, ph, pw, first, 0.1)
    win = coding.windows(inp, s, st)[1:ph, :pw]  # the numpy path of sampling and fallbacks
    X = coding.preprocess_patches(win.reshape((-1,) + win.shape[2:]), first, 0.1)
    np.testing.assert_allclose(X, ref, atol=1e-5)
    D = rng.standard_normal((10, C * s * s)).astype(np.float32)
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    idx, coef = hk.code_patches(inp, s, st, 1, ph, pw, first, 0.1,
                                          np.ascontiguousarray(D.T), D @ D.T, 3)
    dense = np.zeros((idx.shape[0], 10), np.float32)
    for i in range(idx.shape[0]):
        ok = idx[i] >= 0
        dense[i, idx[i, ok]] = coef[i, ok]
    np.testing.assert_allclose(dense, batch_omp(ref, D, 3), atol=1e-4)


@pytest.mark.parametrize("C,s,st,mode", [(1, 5, 1, 2), (3, 4, 1, 0), (2, 3, 2, 1)])
def test_position_coding_kernel_matches_numpy_twin(C, s, st, mode):
    """code_positions codes exactly the listed positions, like Batch-OMP on those rows of the patches."""
    rng = np.random.default_rng(10 + C)
    inp = rng.standard_normal((21, 17, C)).astype(np.float32)
    ph, pw = (21 - s) // st + 1, (17 - s) // st + 1
    pos = np.sort(rng.choice(ph * pw, size=ph * pw // 3, replace=False))
    ref = hk.extract_patches_np(inp, s, st, 0, ph, pw, mode, 0.1)[pos]
    D = rng.standard_normal((12, C * s * s)).astype(np.float32)
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    idx, coef = hk.code_positions(inp, s, st, pos, pw, mode, 0.1, np.ascontiguousarray(D.T), D @ D.T, 4)
    assert idx.shape == (len(pos), 4)
    dense = np.zeros((len(pos), 12), np.float32)
    for i in range(len(pos)):
        ok = idx[i] >= 0
        dense[i, idx[i, ok]] = coef[i, ok]
    np.testing.assert_allclose(dense, batch_omp(ref, D, 4), atol=1e-4)
    e_idx, _ = hk.code_positions(inp, s, st, pos[:0], pw, mode, 0.1, np.ascontiguousarray(D.T), D @ D.T, 4)
    assert e_idx.shape == (0, 4)


def _assert_same_codes(part, full):
    """Equal within float32 rounding, but for values an OMP tie moves: when two atoms correlate equally with
    a patch, the BLAS blocking of another batch of positions may break the tie the other way and move a
    pooled unit code to the other atom (numpy 2.4 here: 2 of 1752 values); at most 0.5 % may differ."""
    bad = ~np.isclose(part, full, rtol=1e-5, atol=1e-6)
    assert bad.mean() <= 0.005, f"{bad.sum()} of {bad.size} values differ"


@pytest.mark.parametrize("arch", ["tiny", "demo"])
def test_needed_positions_code_irregular_segments_exactly_and_no_more(arch):
    """Voronoi superpixels: coding only the needed positions gives the kept segments the whole frame's
    rows, and leaves positions out at every layer."""
    rng = np.random.default_rng(7)
    maps, _, cfg, enc = _wave_frame(arch, 160, 210, seed=7, normals=True)
    seeds = rng.uniform((0, 0), (160, 210), size=(40, 2))
    yy, xx = np.mgrid[:160, :210]
    seg = np.argmin((yy[..., None] - seeds[:, 0]) ** 2 + 3 * (xx[..., None] - seeds[:, 1]) ** 2, axis=-1)
    n_seg = seg.max() + 1
    full = enc.encode(maps, seg)
    for kept_ids in ([5], [3, 17, 30], list(range(0, 40, 7))):
        keep = np.zeros(n_seg, bool)
        keep[kept_ids] = True
        part = enc.encode(maps, seg, keep=keep)
        _assert_same_codes(part[keep], full[keep])
    keep = np.zeros(n_seg, bool)
    keep[[5]] = True
    grids = coding.layer_grids(seg, n_seg, cfg)
    need = coding.needed_positions(grids, keep, cfg)
    assert [m.shape for m in need] == [g.shape for g, _ in grids]
    assert all(m.mean() < 1.0 for m in need)
    # every position whose centre is in a kept segment is needed
    assert all(m[keep[g]].all() for m, (g, _) in zip(need, grids))
    assert not any(m.any() for m in coding.needed_positions(grids, np.zeros(n_seg, bool), cfg))


def test_bo_patch_mean_keeps_constant_curvature_and_orientation():
    """Bo's whole-patch mean keeps what differs between channels (a trough's
    constant curvature, a tilted plane's normal, a bowl's shape index and
    curvedness); per-channel means erase it."""
    bowl = np.full((9, 9, 2), (0.0, -0.4), np.float32)   # curvature map of a trough: k1 = 0, k2 < 0
    plane = np.zeros((9, 9, 2), np.float32)
    bowl_sicv = np.full((9, 9, 2), (1.0, 0.4), np.float32)  # sicv map of a bowl: SI = +1, tanh(C s) > 0
    tilted = np.broadcast_to(np.float32([0.3, 0.0, -0.95]), (9, 9, 3))
    facing = np.broadcast_to(np.float32([0.0, 0.0, -1.0]), (9, 9, 3))
    for a, b in ((bowl, plane), (tilted, facing), (bowl_sicv, plane)):
        pa, pb = (coding.windows(np.ascontiguousarray(m), 5, 1).reshape((-1, m.shape[2], 5, 5)) for m in (a, b))
        chan = [coding.preprocess_patches(p, coding.PATCH_MODES["channel"], 0.1) for p in (pa, pb)]
        np.testing.assert_array_equal(chan[0], chan[1])  # indistinguishable: all zero
        bo = [coding.preprocess_patches(p, coding.PATCH_MODES["bo"], 0.1) for p in (pa, pb)]
        assert np.abs(bo[0] - bo[1]).max() > 0.1
        np.testing.assert_allclose(bo[0].mean(axis=1), 0.0, atol=1e-6)  # one mean removed
    # a bowl's codes are not a plane's once coded end to end
    D = np.random.default_rng(0).standard_normal((6, 50)).astype(np.float32)
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    cfg = get_architecture("tiny")
    out = []
    for m in (bowl, plane):
        pooled, _ = coding.code_layer(m, 5, 1, coding.Coder(D, 2), coding.layer_mode(cfg, 0), 0.1, 5, None, 0,
                                      None, 1, scale=coding.layer1_scale(cfg, 50))
        out.append(pooled)
    assert out[0].max() > 0 and out[1].max() == 0
    assert cfg.patch_norm == "bo" and coding.layer1_scale(cfg, 50) == pytest.approx(1 / np.sqrt(50))
    chan = HMPConfig.from_dict(json.loads(json.dumps(dataclasses.replace(cfg, patch_norm="channel").to_dict())))
    assert chan.patch_norm == "channel" and coding.layer1_scale(chan, 50) == 1.0  # stored and read back


def test_centroids_kernel_matches_numpy_twin():
    seg = _segments(3)
    n = seg.max() + 3  # two labels that do not occur
    for a, b in zip(hk.centroids(seg, n), hk.centroids_np(seg, n)):
        np.testing.assert_allclose(a, b)


def _wave_frame(arch, h, w, seed, normals):
    """A noisy wave as depth (and normals), 25x25 square segments, and an encoder fitted on it."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[:h, :w] / 7.0
    g = (np.sin(x * 0.9) * np.cos(y * 1.3) + 0.1 * rng.standard_normal((h, w))).astype(np.float32)
    maps = {"depth": g[..., None]}
    if normals:
        maps["normal"] = np.stack([np.cos(g), np.sin(g), g * g], -1).astype(np.float32)
    cfg = dataclasses.replace(get_architecture(arch), upper_crop=None)
    enc = HMPEncoder(config=cfg, random_state=0).fit([maps])
    seg = ((np.arange(h)[:, None] // 25) * -(-w // 25) + np.arange(w)[None, :] // 25).astype(np.int64)
    return maps, seg, cfg, enc


@pytest.mark.parametrize("arch", ["tiny", "demo"])
def test_roi_window_codes_kept_segments_as_the_whole_frame(arch):
    """Coding only the window of some segments gives them the whole frame's rows."""
    maps, seg, cfg, enc = _wave_frame(arch, 150, 190, seed=3, normals=True)
    n_seg = seg.max() + 1
    full = enc.encode(maps, seg)
    for kept_ids in ([20], [0, 1, 9], [n_seg - 1], [27, 28, 35, 36]):
        keep = np.zeros(n_seg, bool)
        keep[kept_ids] = True
        part = enc.encode(maps, seg, keep=keep)
        _assert_same_codes(part[keep], full[keep])
        assert not part[~keep].any()
        y0, _y1, x0, _x1 = coding.roi_window(seg, keep, cfg)
        _size, step = coding.receptive_field(cfg)
        assert y0 % step == 0 and x0 % step == 0
    assert coding.roi_window(seg, np.zeros(n_seg, bool), cfg) is None
    assert not enc.encode(maps, seg, keep=np.zeros(n_seg, bool)).any()
    with pytest.raises(ConfigError):
        enc.encode(maps, seg, keep=np.ones(3, bool))


@pytest.mark.parametrize("arch", ["tiny", "demo"])
def test_roi_windows_code_distant_groups_apart_and_exactly(arch):
    """Two groups of kept segments far apart get a window each; their rows are the whole frame's."""
    maps, seg, cfg, enc = _wave_frame(arch, 200, 400, seed=5, normals=False)
    n_seg = seg.max() + 1
    full = enc.encode(maps, seg)
    keep = np.zeros(n_seg, bool)
    keep[[0, 1]] = True                      # top-left corner
    keep[[n_seg - 1, n_seg - 17]] = True     # bottom-right corner
    wins = coding.roi_windows(seg, keep, cfg)
    single = coding.roi_window(seg, keep, cfg)
    area = sum((b[1] - b[0]) * (b[3] - b[2]) for b, _ in wins)
    if len(wins) == 2:
        assert area < (single[1] - single[0]) * (single[3] - single[2])
    assert sorted(np.concatenate([ids for _, ids in wins]).tolist()) == sorted(np.flatnonzero(keep).tolist())
    _size, step = coding.receptive_field(cfg)
    assert all(b[0] % step == 0 and b[2] % step == 0 for b, _ in wins)
    part = enc.encode(maps, seg, keep=keep)
    _assert_same_codes(part[keep], full[keep])
    assert not part[~keep].any()
    # neighbours merge into one window, the same as roi_window's
    near = np.zeros(n_seg, bool)
    near[[0, 1, 16]] = True
    assert [b for b, _ in coding.roi_windows(seg, near, cfg)] == [coding.roi_window(seg, near, cfg)]
    assert coding.roi_windows(seg, np.zeros(n_seg, bool), cfg) == []
    if arch == "tiny":
        assert len(wins) == 2


def test_receptive_field_of_the_thesis_paths():
    """Thesis 2.7.1 counts 16x16 and 36x36 pixels for the tops of P1 and P2 (cells x pools);
    with the 5x5 layer-1 patches and the pooling windows they see 20 and 52."""
    th = get_architecture("thesis")
    assert coding.receptive_field(dataclasses.replace(th, paths=("P1",))) == (5 + 3 + 12, 4)
    size, step = coding.receptive_field(th)
    assert step == 12 and size == 5 + 3 + 12 + 8 + 24


#: ``to_dict()`` of the demo and tiny architectures, which store no ``subsample`` or ``tol``
#: (their experiments' caches and results are keyed on it: it must not change)
_DEMO_TINY_DICT = {
    "demo": '{"crops_per_frame": 3, "layer1": {"n_atoms": 24, "n_atoms_multi": 48, "n_iter": 5, "n_nonzero_coefs": 3, '
            '"n_samples": 200000, "patch_size": 5, "pool_size": 2, "stride": 2}, "layer2": {"n_atoms": 128, '
            '"n_atoms_multi": null, "n_iter": 5, "n_nonzero_coefs": 4, "n_samples": 20000, "patch_size": 4, '
            '"pool_size": 2, "stride": 2}, "layer3": {"n_atoms": 128, "n_atoms_multi": null, "n_iter": 5, '
            '"n_nonzero_coefs": 4, "n_samples": 10000, "patch_size": 3, "pool_size": null, "stride": 1}, '
            '"min_norm": 0.1, "patch_norm": "bo", "paths": ["P1", "P2"], "upper_crop": 128}',
    "tiny": '{"crops_per_frame": 4, "layer1": {"n_atoms": 8, "n_atoms_multi": 12, "n_iter": 3, "n_nonzero_coefs": 2, '
            '"n_samples": 4000, "patch_size": 5, "pool_size": 4, "stride": 1}, "layer2": {"n_atoms": 16, '
            '"n_atoms_multi": null, "n_iter": 3, "n_nonzero_coefs": 3, "n_samples": 1500, "patch_size": 4, '
            '"pool_size": 3, "stride": 1}, "layer3": {"n_atoms": 16, "n_atoms_multi": null, "n_iter": 3, '
            '"n_nonzero_coefs": 3, "n_samples": 400, "patch_size": 3, "pool_size": null, "stride": 1}, '
            '"min_norm": 0.1, "patch_norm": "bo", "paths": ["P1", "P2"], "upper_crop": null}',
}


def test_ksvd_options_round_trip_and_configs_without_them_are_classic():
    for name, stored in _DEMO_TINY_DICT.items():  # demo and tiny: byte for byte
        assert json.dumps(get_architecture(name).to_dict(), sort_keys=True) == stored
        for L in get_architecture(name).layers():
            assert L.subsample is None and L.tol is None
    thesis = get_architecture("thesis")
    assert all(L.subsample is None and L.tol is None for L in thesis.layers())   # classic: see ARCHITECTURES
    minibatch = dataclasses.replace(thesis, layer1=dataclasses.replace(thesis.layer1, n_iter=40, subsample=25_000),
                                    layer2=dataclasses.replace(thesis.layer2, n_iter=12, subsample=25_000))
    assert HMPConfig.from_dict(json.loads(json.dumps(minibatch.to_dict()))) == minibatch
    cfg = dataclasses.replace(thesis, layer3=dataclasses.replace(thesis.layer3, subsample=5000, tol=1e-3))
    d = json.loads(json.dumps(cfg.to_dict()))
    assert d["layer3"]["subsample"] == 5000 and d["layer3"]["tol"] == 1e-3
    assert HMPConfig.from_dict(d) == cfg
    # a config without the keys reads as classic K-SVD
    back = HMPConfig.from_dict(json.loads(_DEMO_TINY_DICT["tiny"]))
    assert back == get_architecture("tiny") and all(L.subsample is None and L.tol is None for L in back.layers())
    assert json.dumps(back.to_dict(), sort_keys=True) == _DEMO_TINY_DICT["tiny"]
    for bad in ({"subsample": 0}, {"subsample": 2.5}, {"subsample": True}, {"tol": -1.0}, {"tol": "x"}):
        with pytest.raises(ConfigError):
            LayerConfig(5, 8, 2, **bad)


def test_batch_size_keeps_the_passes_for_fewer_samples():
    from shmp.hmp.learning import batch_size

    L = LayerConfig(5, 75, 4, n_samples=1_000_000, n_iter=40, subsample=25_000)
    assert batch_size(L, 1_000_000, 150) == 25_000 and batch_size(L, 2_000_000, 150) == 25_000
    assert batch_size(L, 200_000, 150) == 5_000                 # one pass, as at 1M
    assert batch_size(L, 20_000, 150) == 1_500                  # not below 10 uses of each atom
    assert batch_size(L, 1_000, 150) is None                    # all of them: classic
    assert batch_size(LayerConfig(5, 75, 4), 10**6, 75) is None


def test_layer_ksvd_options_reach_ksvd(monkeypatch):
    """learn_layer passes a layer's subsample and tol to shmp.sparse.ksvd; without them, None (classic)."""
    from shmp.hmp import learning
    from shmp.sparse import ksvd as real_ksvd

    seen = []

    def spy(X, n_atoms, T, **kw):
        seen.append((kw["subsample"], kw["tol"], kw["n_iter"]))
        return real_ksvd(X, n_atoms, T, **kw)

    monkeypatch.setattr(learning, "ksvd", spy)
    tiny = get_architecture("tiny")
    cfg = dataclasses.replace(tiny, layer1=dataclasses.replace(tiny.layer1, subsample=1000, tol=1e-4, n_iter=6))
    frames = [_maps(s) for s in range(2)]
    enc = HMPEncoder(config=cfg, random_state=0).fit(frames)
    assert seen[:2] == [(1000, 1e-4, 6)] * 2            # layer 1, both kinds
    assert all(s[:2] == (None, None) for s in seen[2:])  # layers 2 and 3: classic
    # the same draw of samples and seeds as ksvd called with the option: a different dictionary from classic
    seen.clear()
    classic = HMPEncoder(config=tiny, random_state=0).fit(frames)
    assert not np.allclose(enc.dictionaries_[("depth", 1)], classic.dictionaries_[("depth", 1)])
    # deterministic by seed
    again = HMPEncoder(config=cfg, random_state=0).fit(frames)
    np.testing.assert_array_equal(enc.dictionaries_[("depth", 1)], again.dictionaries_[("depth", 1)])
    # a model file round trip keeps the options
    arrays, meta = enc.get_state()
    assert HMPEncoder.from_state(arrays, json.loads(json.dumps(meta))).config_ == cfg
