"""Tests of the evaluation protocols and the Evaluation accumulator."""

from __future__ import annotations

import json

import numpy as np
import pytest
from sklearn import metrics as skm

from shmp.core.errors import ConfigError
from shmp.core.labels import AFFORDANCES, N_AFFORDANCES, N_CLASSES
from shmp.evaluation import (
    AUTHORS,
    FULL,
    Evaluation,
    Protocol,
    get_protocol,
    imresize,
    label_box,
    prepare,
)
from shmp.evaluation.metrics import kendall_tau, rank_weighted_fmeasure, weighted_fmeasure

# ----------------------------------------------------------------- imresize

def test_imresize_nearest_half_picks_odd_rows_and_columns():
    a = np.arange(10 * 14).reshape(10, 14)
    np.testing.assert_array_equal(imresize(a, 0.5, "nearest"), a[1::2, 1::2])
    # odd sizes: ceil(n / 2) outputs, the last one mirrored back inside
    b = np.arange(9 * 7).reshape(9, 7)
    out = imresize(b, 0.5, "nearest")
    assert out.shape == (5, 4)
    np.testing.assert_array_equal(out, b[np.ix_([1, 3, 5, 7, 8], [1, 3, 5, 6])])
    assert out.dtype == b.dtype


def _bilinear_half_reference(a):
    """MATLAB imresize(a, 0.5, 'bilinear'): antialiased triangle = [1 3 3 1] / 8
    on input pixels 2i-1 .. 2i+2 (0-based), edges repeated."""
    k = np.array([1, 3, 3, 1]) / 8.0
    p = np.pad(a.astype(float), ((1, 2), (1, 2)), mode="symmetric")
    h, w = (a.shape[0] + 1) // 2, (a.shape[1] + 1) // 2
    out = np.zeros((h, w))
    for i in range(h):
        for j in range(w):
            out[i, j] = k @ p[2 * i:2 * i + 4, 2 * j:2 * j + 4] @ k
    return out


def test_imresize_bilinear_half_matches_matlab_weights():
    rng = np.random.default_rng(0)
    a = rng.random((12, 16))
    np.testing.assert_allclose(imresize(a, 0.5, "bilinear"), _bilinear_half_reference(a), rtol=1e-12)
    c = rng.random((6, 8, 3))
    out = imresize(c, 0.5, "bilinear")
    assert out.shape == (3, 4, 3)
    for ch in range(3):
        np.testing.assert_allclose(out[..., ch], _bilinear_half_reference(c[..., ch]), rtol=1e-12)


def test_imresize_bilinear_keeps_constants_and_range():
    a = np.full((9, 11), 0.3)
    np.testing.assert_allclose(imresize(a, 0.5, "bilinear"), 0.3, rtol=1e-14)
    b = np.ones((8, 8))
    assert imresize(b, 0.5, "bilinear").max() <= 1.0


# ----------------------------------------------------------------- prepare

def _frame_640(rng=None):
    labels = np.zeros((480, 640), np.uint8)
    labels[100:200, 200:300] = 2       # cut: inside the authors' crop
    labels[5:20, 5:30] = 1             # grasp: outside the crop window (rows < 39)
    ranks = np.zeros((480, 640, N_AFFORDANCES), np.uint8)
    ranks[labels > 0] = 9
    ranks[labels == 2, 1] = 1
    ranks[labels == 2, 0] = 2
    ranks[labels == 1, 0] = 1
    probs = np.zeros((480, 640, N_CLASSES))
    probs[..., 0] = 1.0
    return probs, labels, ranks


def test_authors_protocol_crop_resize_bbox():
    probs, labels, ranks = _frame_640()
    p, lab, rk = prepare("authors", probs, labels, ranks)
    # crop [39:469, 19:589] -> rows 61..160, cols 181..280 of the crop; nearest
    # at 0.5 keeps crop rows 2i+1 -> i = 30..79, j = 90..139: a 50 x 50 box of 2s
    assert lab.shape == (50, 50)
    assert (lab == 2).all()
    assert rk.shape == (50, 50, N_AFFORDANCES)
    assert (rk[..., 1] == 1).all() and (rk[..., 0] == 2).all() and (rk[..., 2:] == 9).all()
    assert p.shape == (50, 50, N_CLASSES)
    np.testing.assert_allclose(p[..., 0], 1.0)


def test_authors_protocol_probabilities_follow_the_same_window():
    probs, labels, ranks = _frame_640()
    rng = np.random.default_rng(1)
    probs = rng.random((480, 640, N_CLASSES))
    p, lab, _ = prepare(AUTHORS, probs, labels, ranks)
    full = imresize(probs[39:469, 19:589], 0.5, "bilinear")
    np.testing.assert_allclose(p, full[30:80, 90:140], rtol=1e-12)
    assert p.min() >= 0 and p.max() <= 1


def test_authors_protocol_skips_fixed_crop_on_other_sizes():
    labels = np.zeros((100, 120), np.uint8)
    labels[10:30, 40:60] = 4
    probs = np.zeros((100, 120, N_CLASSES))
    probs[..., 4] = 0.5
    p, lab, rk = prepare("authors", probs, labels, None)
    assert rk is None
    # no crop; nearest keeps rows 1, 3, ..: 2i+1 in 10..29 -> i = 5..14 (10), same for 40..59 -> 20..29
    assert lab.shape == (10, 10) and (lab == 4).all()
    assert p.shape == (10, 10, N_CLASSES)


def test_protocol_resize_all_false_keeps_other_sizes_at_full_resolution():
    labels = np.zeros((100, 120), np.uint8)
    labels[10:30, 40:60] = 4
    prot = Protocol("authors-native", crop=AUTHORS.crop, scale=0.5, crop_to_labels=True, resize_all=False)
    _, lab, _ = prepare(prot, None, labels, None)
    assert lab.shape == (20, 20) and (lab == 4).all()
    _, lab640, _ = prepare(prot, None, _frame_640()[1], None)
    assert lab640.shape == (50, 50)


def test_authors_protocol_without_labels_keeps_resized_frame():
    labels = np.zeros((480, 640), np.uint8)
    p, lab, rk = prepare("authors", None, labels, None)
    assert p is None and rk is None
    assert lab.shape == (215, 285)


def test_full_protocol_is_identity():
    probs, labels, ranks = _frame_640()
    p, lab, rk = prepare("full", probs, labels, ranks)
    np.testing.assert_array_equal(lab, labels)
    np.testing.assert_array_equal(rk, ranks)
    np.testing.assert_array_equal(p, probs)


def test_protocol_lookup_and_validation():
    assert get_protocol("authors") is AUTHORS
    assert get_protocol(" FULL ") is FULL
    assert get_protocol(FULL) is FULL
    with pytest.raises(ConfigError):
        get_protocol("nope")
    with pytest.raises(ConfigError):
        Protocol("bad", crop=((0, 500), (0, 10)))
    with pytest.raises(ConfigError):
        Protocol("bad", scale=2.0)
    probs, labels, ranks = _frame_640()
    with pytest.raises(ConfigError):
        prepare("full", probs[..., :7], labels, ranks)
    with pytest.raises(ConfigError):
        prepare("full", probs * 2, labels, ranks)
    with pytest.raises(ConfigError):
        prepare("full", probs, labels.astype(float), ranks)
    with pytest.raises(ConfigError):
        prepare("full", probs, labels, ranks[..., :3])


# ----------------------------------------------------------------- Evaluation

def _small_frames(rng, n=3, h=40, w=50):
    """Frames with two or three affordances each and consistent ranks."""
    frames = []
    for t in range(n):
        gt = np.zeros((h, w), np.uint8)
        gt[5:18, 5:22] = 1 + t % 2            # grasp or cut
        gt[20:34, 25:45] = 4                   # contain
        if t == 2:
            gt[25:33, 5:15] = 7                # wrap-grasp on one frame only
        ranks = np.zeros((h, w, N_AFFORDANCES), np.uint8)
        lab = gt > 0
        ranks[lab] = 9
        for k in range(1, N_CLASSES):
            ranks[gt == k, k - 1] = 1
        ranks[gt == 4, 2] = 2                  # contain parts: scoop second
        probs = rng.random((h, w, N_CLASSES))
        probs /= probs.sum(axis=-1, keepdims=True)
        pred = np.where(rng.random((h, w)) < 0.8, gt, rng.integers(0, N_CLASSES, (h, w))).astype(np.uint8)
        frames.append((pred, probs, gt, ranks))
    return frames


def test_evaluation_matches_metrics_on_full_protocol():
    rng = np.random.default_rng(0)
    frames = _small_frames(rng)
    ev = Evaluation("full")
    for i, (pred, probs, gt, ranks) in enumerate(frames):
        ev.add(pred, probs, gt, ranks, tool=f"tool_{i:02d}", category="tool")
    per = ev.per_affordance()
    for k, name in enumerate(AFFORDANCES, start=1):
        fws = [weighted_fmeasure(p[..., k], g == k) for _, p, g, _ in frames if (g == k).any()]
        rws = [rank_weighted_fmeasure(p[..., k], r[..., k - 1]) for _, p, g, r in frames]
        assert per[name]["n_images"] == len(fws)
        if fws:
            assert per[name]["fw"] == pytest.approx(np.mean(fws), rel=1e-12)
        else:
            assert np.isnan(per[name]["fw"])
        assert per[name]["rw"] == pytest.approx(np.mean(rws), rel=1e-12)
    # pooled class accuracy against scikit-learn on all pixels
    P = np.concatenate([f[0].ravel() for f in frames])
    G = np.concatenate([f[2].ravel() for f in frames])
    present = [k for k in range(1, N_CLASSES) if (G == k).any()]
    summ = ev.summary()
    assert summ["class_accuracy"] == pytest.approx(skm.recall_score(G, P, labels=present, average="macro"))
    acc = skm.recall_score(G, P, labels=present, average=None)
    for k, a in zip(present, acc):
        assert per[AFFORDANCES[k - 1]]["accuracy"] == pytest.approx(a)
    # tau pooled over pixels equals kendall_tau on the stacked frames
    S = np.concatenate([f[1][..., 1:].reshape(-1, 7) for f in frames])
    Rk = np.concatenate([f[3].reshape(-1, 7) for f in frames])
    assert summ["tau_all_pixels"] == pytest.approx(kendall_tau(S, Rk), rel=1e-12)
    # mean row = mean of the affordances that have a value
    assert summ["fw"] == pytest.approx(np.nanmean([per[a]["fw"] for a in AFFORDANCES]))


def test_evaluation_perfect_predictions():
    rng = np.random.default_rng(1)
    ev = Evaluation("full")
    for pred, probs, gt, ranks in _small_frames(rng):
        onehot = np.eye(N_CLASSES)[gt]
        ev.add(gt, onehot, gt, ranks)
    per = ev.per_affordance()
    for name in ("grasp", "cut", "contain", "wrap-grasp"):
        assert per[name]["fw"] == pytest.approx(1.0, abs=1e-12)
        assert per[name]["accuracy"] == 1.0
    for name in ("scoop", "pound", "support"):
        assert np.isnan(per[name]["fw"]) and per[name]["n_images"] == 0
    # scores ordered exactly as the ranks (same ties) give tau = 1
    ev2 = Evaluation("full")
    for pred, probs, gt, ranks in _small_frames(rng):
        sc = np.zeros(gt.shape + (N_CLASSES,))
        sc[..., 1:] = (10.0 - ranks) / 70.0
        sc[..., 0] = 1 - sc[..., 1:].sum(axis=-1)
        ev2.add(gt, sc, gt, ranks)
    assert ev2.summary()["tau_all_pixels"] == pytest.approx(1.0)
    assert ev2.per_affordance()["contain"]["tau"] == pytest.approx(1.0)


def test_evaluation_authors_protocol_uses_prepared_arrays():
    rng = np.random.default_rng(2)
    probs, labels, ranks = _frame_640()
    probs = rng.random((480, 640, N_CLASSES))
    probs /= probs.sum(-1, keepdims=True)
    pred = labels.copy()
    ev = Evaluation("authors")
    row = ev.add(pred, probs, labels, ranks)
    p, g, r = prepare("authors", probs, labels, ranks)
    assert row["shape"] == g.shape
    assert ev.per_affordance()["cut"]["fw"] == pytest.approx(weighted_fmeasure(p[..., 2], g == 2), rel=1e-12)
    # grasp lies outside the authors' crop: not scored
    assert ev.per_affordance()["grasp"]["n_images"] == 0
    assert ev.confusion_.sum() == g.size


def test_evaluation_rw_images_present_vs_all():
    rng = np.random.default_rng(3)
    frames = _small_frames(rng)
    a, b = Evaluation("full", rw_images="all"), Evaluation("full", rw_images="present")
    for f in frames:
        a.add(*f)
        b.add(*f)
    k = 7  # wrap-grasp is on one frame only
    rws = [rank_weighted_fmeasure(p[..., k], r[..., k - 1]) for _, p, _, r in frames]
    assert a.per_affordance()["wrap-grasp"]["rw"] == pytest.approx(np.mean(rws))
    assert b.per_affordance()["wrap-grasp"]["rw"] == pytest.approx(rws[2])


def test_evaluation_merge_and_json():
    rng = np.random.default_rng(4)
    frames = _small_frames(rng, n=4)
    whole, x, y = Evaluation("full"), Evaluation("full"), Evaluation("full")
    for i, f in enumerate(frames):
        whole.add(*f)
        (x if i < 2 else y).add(*f)
    x.merge(y)
    assert json.dumps(x.to_dict(), allow_nan=False) == json.dumps(whole.to_dict(), allow_nan=False)
    d = whole.to_dict()
    assert d["n_frames"] == 4 and d["protocol"] == "full"
    assert set(d["affordances"]) == set(AFFORDANCES)
    assert d["affordances"]["pound"]["fw"] is None  # NaN -> null
    assert len(whole.rows()) == 4
    with pytest.raises(ConfigError):
        whole.merge(Evaluation("authors"))


def test_evaluation_without_probabilities_scores_accuracy_only():
    rng = np.random.default_rng(5)
    ev = Evaluation("full")
    for pred, _, gt, _ in _small_frames(rng):
        ev.add(pred, None, gt, None)
    s = ev.summary()
    assert np.isfinite(s["class_accuracy"])
    assert np.isnan(s["fw"]) and np.isnan(s["rw"]) and np.isnan(s["tau"])


@pytest.fixture
def tiny_root(request):
    synthetic = pytest.importorskip("shmp.synthetic")
    if not hasattr(synthetic, "generate"):
        pytest.skip("shmp.synthetic.generate is not available yet")
    return request.getfixturevalue("tiny_dataset")


def test_evaluation_on_tiny_preset(tiny_root):
    from shmp.io.dataset import UMDDataset

    tiny_dataset = tiny_root
    ds = UMDDataset(tiny_dataset)
    assert len(ds) > 0
    rng = np.random.default_rng(0)
    for name in ("authors", "full"):
        ev = Evaluation(name)
        for i, frame in enumerate(ds):
            if i >= 4:
                break
            onehot = np.eye(N_CLASSES)[frame.labels] * 0.9 + 0.1 / N_CLASSES
            noisy = np.where(rng.random(frame.labels.shape) < 0.9, frame.labels, 0).astype(np.uint8)
            ev.add_frame(frame, noisy, onehot)
        d = ev.to_dict()
        json.dumps(d, allow_nan=False)
        present = [a for a in AFFORDANCES if d["affordances"][a]["n_images"]]
        assert present
        for a in present:
            assert d["affordances"][a]["fw"] > 0.5
        assert 0.5 < d["mean"]["class_accuracy"] <= 1.0


# ----------------------------------------------------------------- report helpers
# (shmp.experiments.plots and .tables: tested here beside the Evaluation whose output they format)

def test_label_colors_are_distinct_and_cover_all_labels():
    from shmp.core.labels import LABEL_COLORS

    assert LABEL_COLORS.shape == (N_CLASSES, 3) and LABEL_COLORS.dtype == np.uint8
    assert len({tuple(c) for c in LABEL_COLORS}) == N_CLASSES


def test_overlay_labels_blends_and_dims():
    from shmp.core.labels import LABEL_COLORS
    from shmp.experiments.plots import overlay_labels

    rgb = np.full((4, 5, 3), 200, np.uint8)
    lab = np.zeros((4, 5), np.uint8)
    lab[1, 2] = 3
    out = overlay_labels(rgb, lab, alpha=0.5, dim_background=0.25)
    np.testing.assert_array_equal(out[0, 0], [150, 150, 150])
    np.testing.assert_array_equal(out[1, 2], np.rint(0.5 * 200 + 0.5 * LABEL_COLORS[3].astype(float)))
    with pytest.raises(ConfigError):
        overlay_labels(rgb[:3], lab)


def test_markdown_helpers():
    from shmp.experiments.tables import accuracy_table, markdown_table, mean_std, metrics_table

    t = markdown_table([["a", 0.5, np.nan], ["bb", 1, None]], ["name", "x", "y"])
    lines = t.strip().split("\n")
    assert len(lines) == 4
    rule = [c.strip() for c in lines[1].strip("|").split("|")]
    assert rule[0].startswith(":") and set(rule[0][1:]) == {"-"}
    assert all(c.endswith(":") and set(c[:-1]) == {"-"} for c in rule[1:])
    assert len({len(ln) for ln in lines}) == 1  # columns padded to one width
    assert lines[2].split("|")[2].strip() == "0.500" and lines[2].split("|")[3].strip() == "-"
    assert mean_std([0.7, 0.8]) == "75.0 ± 7.1"  # sample std (ddof=1), as MATLAB's std
    assert mean_std([0.7, 0.8], ddof=0) == "75.0 ± 5.0"
    assert mean_std([0.646]) == "64.6"
    assert mean_std([np.nan, None]) == "-"
    tab = accuracy_table({"Known": {"Appearance": [0.7, 0.8], "Geometry": [0.9]}, "Novel": {"Appearance": 0.46}})
    assert "75.0 ± 7.1" in tab and "46.0" in tab and tab.count("\n") == 4
    rng = np.random.default_rng(0)
    ev = Evaluation("full")
    for f in _small_frames(rng):
        ev.add(*f)
    d = ev.to_dict()
    mt = metrics_table({"S-HMP": d, "other": d})
    row = [ln for ln in mt.split("\n") if ln.startswith("| contain")][0]
    a = d["affordances"]["contain"]
    assert f"{a['fw']:.3f}, {a['rw']:.3f}, {a['tau']:.3f}" in row
    assert "| pound" in mt and "-, " in [ln for ln in mt.split("\n") if ln.startswith("| pound")][0]


def test_fold_std_is_the_sample_std_of_matlab():
    import statistics

    from shmp.experiments.tables import fold_std

    v = [0.732, 0.81, 0.655, 0.9, np.nan, None, 0.77]
    finite = [0.732, 0.81, 0.655, 0.9, 0.77]
    assert fold_std(v) == pytest.approx(statistics.stdev(finite), rel=1e-12)
    assert fold_std(v) == pytest.approx(np.std(finite, ddof=1), rel=1e-12)
    assert fold_std(v, ddof=0) == pytest.approx(np.std(finite), rel=1e-12)
    assert fold_std([0.5]) is None and fold_std([None, np.nan]) is None


def test_write_csv_round_trip(tmp_path):
    import csv

    from shmp.experiments.tables import write_csv

    p = write_csv(tmp_path / "r.csv", [{"tool": "mug_01", "fw": 0.5}, {"tool": "cup_02", "fw": np.nan, "x": 3}])
    with open(p, newline="") as f:
        rows = list(csv.DictReader(f))
    assert rows == [{"tool": "mug_01", "fw": "0.5", "x": ""}, {"tool": "cup_02", "fw": "", "x": "3"}]


@pytest.mark.slow
def test_plots_write_pngs(tmp_path):
    from matplotlib.image import imread

    from shmp.evaluation.metrics import confusion_matrix
    from shmp.experiments import plots as report

    rng = np.random.default_rng(0)
    feats = ["rgb", "gray", "depth", "normal", "curvature"]
    report.plot_feature_accuracy({"known": dict(zip(feats, rng.random(5))), "novel": dict(zip(feats, rng.random(5)))},
                                 path=tmp_path / "f23.png")
    report.plot_affordance_accuracy({f: rng.random(7) for f in feats}, path=tmp_path / "f24.png")
    g = rng.integers(0, N_CLASSES, 500)
    fig = report.plot_confusion(confusion_matrix(g, g), path=tmp_path / "cm.png")
    # row-normalised: a perfect prediction puts 100% on the diagonal
    assert np.allclose(np.diag(fig.axes[0].images[0].get_array()), 1.0)
    rgb = rng.integers(0, 255, (30, 40, 3), dtype=np.uint8)
    lab = rng.integers(0, N_CLASSES, (30, 40)).astype(np.uint8)
    report.plot_overlay(rgb, lab, lab, path=tmp_path / "ov.png", title="x")
    # a small tool in a large frame: the panels show the region around its labels
    big = np.zeros((240, 320), dtype=np.uint8)
    big[100:120, 150:190] = 1
    pred = np.zeros_like(big)
    pred[110:130, 160:200] = 2
    rows, cols = label_box(big, pred, margin=0.25, min_margin=4)
    assert (rows.start, rows.stop, cols.start, cols.stop) == (100 - 12, 130 + 12, 150 - 12, 200 + 12)
    assert label_box(np.zeros((5, 6), np.uint8)) == (slice(0, 5), slice(0, 6))
    rgb_big = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)
    fig = report.plot_overlay(rgb_big, pred, big)
    shapes = {ax.images[0].get_array().shape[:2] for ax in fig.axes}
    assert shapes == {(30 + 2 * 16, 50 + 2 * 16)}  # default margin: max(16 px, 25 % of 50 px)
    full = report.plot_overlay(rgb_big, pred, big, crop=False)
    assert {ax.images[0].get_array().shape[:2] for ax in full.axes} == {(240, 320)}
    ev = Evaluation("full")
    for f in _small_frames(rng):
        ev.add(*f)
    report.plot_metric_bars(ev.to_dict(), path=tmp_path / "t33.png")
    for name in ("f23", "f24", "cm", "ov", "t33"):
        im = imread(tmp_path / f"{name}.png")
        assert im.ndim == 3 and im.shape[0] > 100 and im.shape[1] > 100
    # appearance blue-green, geometry orange-yellow (Fig. 2.4)
    cols = report.feature_colors(feats + ["All"])
    assert cols[0] != cols[1] and cols[2:5] == list(report._FAMILY_SHADES["geometry"][:3])


def test_evaluation_tau_items_ranked_and_all():
    """Continuous scores in the ranks' order: tau 1 over the ranked affordances; all seven
    ('all') tops out at sqrt(11/21) with two ranked affordances, 6/sqrt(126) with one."""
    rng = np.random.default_rng(3)
    frames = _small_frames(rng)
    evs = {items: Evaluation("full", tau_items=items) for items in ("ranked", "all")}
    for pred, _, gt, ranks in frames:
        sc = np.zeros(gt.shape + (N_CLASSES,))
        sc[..., 1:] = (10.0 - ranks) / 70.0 + 1e-4 * rng.random(ranks.shape)  # no ties
        for ev in evs.values():
            ev.add(pred, sc / sc.sum(-1, keepdims=True).clip(1e-12), gt, ranks)
    ranked, full = evs["ranked"].per_affordance(), evs["all"].per_affordance()
    assert ranked["contain"]["tau"] == pytest.approx(1.0, abs=1e-12)
    assert np.isnan(ranked["grasp"]["tau"])  # one ranked affordance: no pair to order
    assert full["contain"]["tau"] == pytest.approx(np.sqrt(11 / 21), rel=1e-12)
    assert full["grasp"]["tau"] == pytest.approx(6 / np.sqrt(126), rel=1e-12)
    assert evs["ranked"].to_dict()["tau_items"] == "ranked"
    with pytest.raises(ConfigError, match="tau_items"):
        evs["ranked"].merge(evs["all"])
    with pytest.raises(ConfigError, match="tau_items"):
        Evaluation("full", tau_items="present")
