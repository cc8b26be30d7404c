"""``make real``: every real frame scored once, by models that never saw its tool."""

from __future__ import annotations

import json

import numpy as np
import pytest

from shmp.experiments import real


def test_tool_folds_partition_the_tools():
    tools = [f"t{i:02d}" for i in range(11)] + ["t03"]
    folds = real.tool_folds(tools, 4)
    flat = [t for f in folds for t in f]
    assert sorted(flat) == sorted(set(tools)) and len(flat) == len(set(flat))
    assert max(map(len, folds)) - min(map(len, folds)) <= 1
    assert len(real.tool_folds(tools, 100)) == 11            # leave one tool out at most


def test_align_moments_matches_the_source_moments_per_dimension():
    from types import SimpleNamespace

    from shmp.model.frame_features import FrameFeatures

    rng = np.random.default_rng(0)

    def frames(loc, scale, n):
        return [FrameFeatures(X=(loc + scale * rng.standard_normal((m, 4))).astype(np.float32),
                              segments=np.zeros((2, 2), np.int32), graph=SimpleNamespace()) for m in n]

    src = frames(np.array([0.0, 1.0, 5.0, 2.0]), np.array([1.0, 2.0, 0.5, 1.0]), (30, 50, 20))
    tgt = frames(np.array([3.0, -1.0, 0.0, 2.0]), np.array([0.2, 4.0, 1.0, 0.0]), (40, 60))
    f = real.align_moments(src, tgt)
    Xs = np.concatenate([x.X for x in src]).astype(np.float64)
    Xt = np.concatenate([f(x).X for x in tgt]).astype(np.float64)
    np.testing.assert_allclose(Xt[:, :3].mean(0), Xs[:, :3].mean(0), atol=1e-4)
    np.testing.assert_allclose(Xt[:, :3].std(0), Xs[:, :3].std(0), rtol=1e-4)
    # a dimension constant in the target is only shifted onto the source mean
    np.testing.assert_allclose(Xt[:, 3], Xs[:, 3].mean(), atol=1e-4)
    assert f(tgt[0]).X.dtype == np.float32 and f(tgt[0]).segments is tgt[0].segments


@pytest.fixture(scope="module")
def few_real(real_sample_dir, tmp_path_factory):
    """Twelve of the shipped real frames (every fourth tool): enough for three groups of tools."""
    import shutil

    root = tmp_path_factory.mktemp("real") / "real_sample"
    for tool in sorted(p.name for p in (real_sample_dir / "tools").iterdir())[::4]:
        shutil.copytree(real_sample_dir / "tools" / tool, root / "tools" / tool)
    return root


@pytest.mark.slow
def test_real_benchmark_scores_each_frame_once_with_unseen_tools(tiny_dataset, few_real, tmp_path, monkeypatch):
    from shmp.model import SHMP

    seen = []                                   # tools of every training set, with the tools then scored
    fit = SHMP.fit_features

    def spy(self, features, encoder=None, *, frame_weight=None, frame_domain=None):
        seen.append({f.group for f in features})
        assert frame_domain is None                              # one model over both domains (no --adapt-domains)
        return fit(self, features, encoder, frame_weight=frame_weight)

    monkeypatch.setattr(SHMP, "fit_features", spy)
    out = tmp_path / "real"
    res = real.run_real(tiny_dataset, few_real, out, preset="tiny", folds=3, modes=("real", "both"),
                        augment=1, n_jobs=1, cache_dir=tmp_path / "cache", progress=False)
    meta = json.loads((out / "metrics.json").read_text())["meta"]
    n_real = meta["n_real_frames"]
    for mode in ("real", "both"):
        for name in ("All", "All + CRF"):
            assert res[mode][name]["n_frames"] == n_real          # every real frame scored exactly once
            assert res[mode][name]["mean"]["fw"] is not None
    folds = meta["folds"]
    assert n_real == 12 and len(seen) == 2 * len(folds)
    for trained, held in zip(seen, folds * 2):
        assert not trained & set(held)                           # no tool, real, copy or synthetic, seen
    assert (out / "report.md").read_text().count("thesis") >= 2
    assert (out / "reliability.png").stat().st_size > 0 and (out / "predictions.png").stat().st_size > 0
    cal = res["both"]["All + CRF"]["calibration"]
    assert np.isfinite(cal["nll_per_pixel"]) and sum(cal["count"]) > 0
    rows = json.loads((out / "metrics.json").read_text())["results"]["both"]["All + CRF"]["frames"]
    assert sorted(r["tool"] for r in rows) == sorted(t for g in folds for t in g)   # one row per scored frame
    for aff in ("grasp", "contain"):                          # an affordance's mean is over its frames' rows
        vals = [r[f"fw_{aff}"] for r in rows if r[f"fw_{aff}"] is not None]
        mean = res["both"]["All + CRF"]["affordances"][aff]["fw"]
        assert (not vals and mean is None) or np.isclose(np.mean(vals), mean)


@pytest.mark.slow
def test_real_benchmark_adapt_domains_marks_the_real_frames(tiny_dataset, few_real, tmp_path, monkeypatch):
    from shmp.model import SHMP

    calls = []
    fit = SHMP.fit_features

    def spy(self, features, encoder=None, *, frame_weight=None, frame_domain=None):
        calls.append((np.asarray(frame_domain), [f.name in real_names for f in features]))
        return fit(self, features, encoder, frame_weight=frame_weight, frame_domain=frame_domain)

    real_names = {p.name.rsplit("_", 1)[0] for p in few_real.glob("tools/*/*_rgb.jpg")}
    monkeypatch.setattr(SHMP, "fit_features", spy)
    out = tmp_path / "adapt"
    res = real.run_real(tiny_dataset, few_real, out, preset="tiny", folds=3, modes=("synthetic", "both"),
                        n_jobs=1, cache_dir=tmp_path / "cache", progress=False, adapt_domains=True)
    assert json.loads((out / "metrics.json").read_text())["meta"]["adapt_domains"] is True
    assert len(calls) == 6
    for domain, _ in calls[:3]:                                  # synthetic only: one domain
        assert domain.ndim == 0 and domain.item() is None
    for domain, is_real in calls[3:]:                            # synthetic 0, then the real frames 1
        np.testing.assert_array_equal(domain, np.asarray(is_real, dtype=int))
        assert 0 < domain.sum() < len(domain)
    assert res["both"]["All + CRF"]["n_frames"] == 12


@pytest.mark.slow
def test_real_benchmark_recal_refits_the_synthetic_svm_on_training_real_frames(tiny_dataset, few_real, tmp_path,
                                                                               monkeypatch):
    from shmp.model import SHMP

    fits, recals = [], []
    fit, recal = SHMP.fit_features, SHMP.recalibrate

    def spy_fit(self, features, encoder=None, **kw):
        fits.append({f.group for f in features})
        return fit(self, features, encoder, **kw)

    def spy_recal(self, features, **kw):
        recals.append({f.group for f in features})
        return recal(self, features, **kw)

    monkeypatch.setattr(SHMP, "fit_features", spy_fit)
    monkeypatch.setattr(SHMP, "recalibrate", spy_recal)
    out = tmp_path / "recal"
    res = real.run_real(tiny_dataset, few_real, out, preset="tiny", folds=3, modes=("synthetic", "recal"), augment=1,
                        n_jobs=1, cache_dir=tmp_path / "cache", progress=False)
    folds = json.loads((out / "metrics.json").read_text())["meta"]["folds"]
    assert len(fits) == 3                                        # one synthetic SVM per fold, shared by both modes
    assert len(recals) == 3
    real_tools = {p.name for p in (few_real / "tools").iterdir()}
    for groups, held in zip(recals, folds):
        assert groups and groups <= real_tools and not groups & set(held)   # other groups' real frames only
    syn, rec = res["synthetic"]["All"], res["recal"]["All"]
    # the SVM's labels are the same (a temperature moves no arg-max): the class accuracies agree
    assert np.isclose(syn["mean"]["class_accuracy"], rec["mean"]["class_accuracy"])
    np.testing.assert_array_equal(np.asarray(syn["confusion"]), np.asarray(rec["confusion"]))


def test_real_benchmark_refuses_bad_options(tiny_dataset, few_real, tmp_path):
    from shmp.core.errors import ShmpError

    with pytest.raises(ShmpError, match="mode"):
        real.run_real(tiny_dataset, few_real, tmp_path, preset="tiny", modes=("nope",))
    with pytest.raises(ShmpError, match="folds"):
        real.run_real(tiny_dataset, few_real, tmp_path, preset="tiny", folds=1)
    assert real.main(["--data", str(tiny_dataset), "--real", str(few_real), "--preset", "tiny", "--modes", "x",
                      "--out", str(tmp_path)]) == 2


@pytest.mark.slow
def test_real_benchmark_scores_the_srf_on_the_same_folds(tiny_dataset, few_real, tmp_path, monkeypatch):
    """--method srf: the SRF trains on the same fold frames (no tool of the held group, no HMP
    dictionaries learned) and every real frame is scored once by the same evaluation as S-HMP."""
    from shmp.evaluation import Evaluation
    from shmp.experiments.bank import FeatureBank
    from shmp.experiments.config import SizePreset
    from shmp.srf import SRFDetector

    monkeypatch.setattr(SizePreset, "srf_params",
                        lambda self: {"n_trees": 2, "max_depth": 6, "patch_size": 16, "n_labels": 10, "n_jobs": 1})
    monkeypatch.setattr(FeatureBank, "encoder", lambda *a, **k: pytest.fail("the SRF learns no HMP dictionaries"))
    seen, models = [], []
    fit = SRFDetector.fit

    def spy(self, frames, y=None, *, frame_weight=None, manifest=None):
        seen.append(({r.tool for r in frames.records}, np.asarray(frame_weight)))
        models.append(self)
        return fit(self, frames, y, frame_weight=frame_weight, manifest=manifest)

    monkeypatch.setattr(SRFDetector, "fit", spy)
    out = tmp_path / "real"
    res = real.run_real(tiny_dataset, few_real, out, preset="tiny", folds=3, modes=("both",), n_jobs=1,
                        cache_dir=tmp_path / "cache", progress=False, method="srf")
    assert list(res["both"]) == ["SRF"]
    payload = json.loads((out / "metrics.json").read_text())
    folds = payload["meta"]["folds"]
    assert len(seen) == len(folds)
    for (trained, w), held in zip(seen, folds):
        assert not trained & set(held) and trained & {t for f in folds for t in f}    # real tools but not held ones
        assert len(set(w.tolist())) == 2                                             # synthetic 1, real balanced
    # the SRF row is shmp.evaluation's score of the fold models' predictions
    from shmp.io import UMDDataset

    rl = UMDDataset(few_real)
    ev = Evaluation("full")
    for model, held in zip(models, folds):
        for r in rl.records:
            if r.tool in held:
                frame = rl.load_labelled(r)
                pred = model.predict_frame(frame)
                ev.add(pred.labels, pred.proba, frame.labels, frame.ranks, tool=r.tool, category=r.category)
    want, got = ev.to_dict(), res["both"]["SRF"]
    assert got["n_frames"] == len(rl.records) == 12
    for a in want["affordances"]:
        assert got["affordances"][a]["fw"] == pytest.approx(want["affordances"][a]["fw"], nan_ok=True)
    assert payload["thesis_table_3_3_srf"]["mean"] == [0.460, 0.081, 0.643]
    text = (out / "report.md").read_text()
    thesis_rows = [[c.strip() for c in ln.split("|")[1:3]] for ln in text.splitlines() if ln.startswith("| thesis")]
    assert thesis_rows and all(model == "SRF" for _, model in thesis_rows)     # no S-HMP was run: no S-HMP row


def test_real_benchmark_refuses_an_unknown_method(tiny_dataset, few_real, tmp_path):
    from shmp.core.errors import ShmpError

    with pytest.raises(ShmpError, match="method"):
        real.run_real(tiny_dataset, few_real, tmp_path, preset="tiny", method="rf")
    with pytest.raises(SystemExit):  # argparse's choices
        real.main(["--data", str(tiny_dataset), "--real", str(few_real), "--preset", "tiny", "--method", "rf",
                   "--out", str(tmp_path)])


@pytest.mark.slow
def test_synthetic_root_renders_the_asked_views_once(tmp_path):
    from shmp.experiments.__main__ import synthetic_root

    root = synthetic_root("tiny", base=tmp_path, views=1)
    assert root == tmp_path / "tiny-v1"
    man = json.loads((root / "manifest.json").read_text())
    tools = [t.name for t in (root / "tools").iterdir()]
    assert tools and {man["frames"][t] for t in tools} == {1} and man["preset_definition"]["views_per_tool"] == 1
    stamp = (root / "manifest.json").stat().st_mtime_ns
    assert synthetic_root("tiny", base=tmp_path, views=1) == root          # found, not rendered again
    assert (root / "manifest.json").stat().st_mtime_ns == stamp
    assert real.DEFAULT_VIEWS["demo"] == 9


@pytest.mark.slow
def test_real_benchmark_cnn_is_nested_every_fitted_thing_sees_only_other_tools(few_real, tmp_path, monkeypatch):
    """--method cnn: the base renders no real frame's tool and trains on no real frame; each fold's fine-tuning
    and temperature see the other groups' frames only; every frame is scored once; a rerun reuses the networks."""
    pytest.importorskip("torch")
    from shmp.cnn import CNNDetector
    from shmp.core.errors import ShmpError
    from shmp.io import UMDDataset

    fits, recals = [], []
    fit, recal = CNNDetector.fit, CNNDetector.recalibrate

    def spy_fit(self, frames=(), *a, **k):
        fits.append(({r.tool for r in frames.records} if hasattr(frames, "records") else set(),
                     set(self.synthetic_tools or ()), self.warm_start))
        return fit(self, frames, *a, **k)

    def spy_recal(self, frames, **k):
        recals.append({r.tool for r in frames.records})
        return recal(self, frames, **k)

    monkeypatch.setattr(CNNDetector, "fit", spy_fit)
    monkeypatch.setattr(CNNDetector, "recalibrate", spy_recal)
    out = tmp_path / "real"
    res = real.run_real(None, few_real, out, preset="tiny", folds=2, modes=("synthetic", "both", "both-recal"),
                        augment=1, n_jobs=1, cache_dir=tmp_path / "cache", progress=False, method="cnn")
    real_tools = {r.tool for r in UMDDataset(few_real).records}
    payload = json.loads((out / "metrics.json").read_text())
    folds = payload["meta"]["folds"]
    base_frames, base_tools, base_warm = fits[0]
    assert not base_frames and not base_warm and base_tools and not base_tools & real_tools
    assert len(fits) == 1 + len(folds)                         # one base, one fine-tuning per fold (reused)
    for (trained, rendered, warm), held in zip(fits[1:], folds):
        assert warm and trained and not trained & set(held) and not rendered & real_tools
    assert len(recals) == len(folds)
    for calib, held in zip(recals, folds):
        assert calib and not calib & set(held)
    for mode in ("synthetic", "both", "both-recal"):
        assert list(res[mode]) == ["CNN", "CNN, ROI auto"] and res[mode]["CNN"]["n_frames"] == 12
        assert res[mode]["CNN"]["authors_protocol"]["mean"]["fw"] is not None
        # the ROI rows: the same network, nothing labelled off the region, so no more background cost
        whole, roi = res[mode]["CNN"]["frames"], res[mode]["CNN, ROI auto"]["frames"]
        assert {f["region"] for f in whole} == {"whole-frame"} and {f["region"] for f in roi} <= {
            "whole-frame", "support-plane"}
        assert all(b["background_fp"] <= a["background_fp"] for a, b in zip(whole, roi))
    assert payload["thesis_table_3_3_cnn"]["mean"] == [0.672, 0.109, 0.917]
    assert payload["meta"]["cnn"]["base"]["synthetic_tools"] == len(base_tools)
    text = (out / "report.md").read_text()
    assert "| thesis" in text and "CNN" in text and "F^w one-hot" in text and "bootstrap intervals" in text
    assert "Headline: nested" in text and "What the background costs" in text
    iv = res["both"]["CNN"]["bootstrap"]
    assert iv["n_frames"] == 12 and iv["mean"][0] <= res["both"]["CNN"]["mean"]["fw"] <= iv["mean"][1]
    # the one-hot column is the score of the one-hot maps of the same labels
    from shmp.core.labels import N_CLASSES
    from shmp.evaluation import Evaluation

    rl = UMDDataset(few_real)
    ev = Evaluation("full")
    for held in folds:
        m = CNNDetector.load(next((out / "cnn").glob("base.npz")))
        for r in rl.records:
            if r.tool in held:
                f = rl.load_labelled(r)
                lab = m.predict(f)
                ev.add(lab, np.eye(N_CLASSES, dtype=np.float32)[lab], f.labels, f.ranks)
    assert res["synthetic"]["CNN"]["one_hot"]["mean"]["fw"] == pytest.approx(ev.to_dict()["mean"]["fw"])
    # a rerun trains nothing: the base and the fold networks are read back from OUT/cnn
    fits.clear()
    again = real.run_real(None, few_real, out, preset="tiny", folds=2, modes=("both",), augment=1, n_jobs=1,
                          cache_dir=tmp_path / "cache", progress=False, method="cnn")
    assert fits == [] and again["both"]["CNN"]["mean"] == res["both"]["CNN"]["mean"]
    # a base that saw a real tool is refused
    bad = CNNDetector(widths=(4, 4, 4), n_steps=1, batch_size=1, crop_size=32, synthetic_fraction=1.0,
                      synthetic_tools=(sorted(real_tools)[0],), stat_frames=1, device="cpu", eval_every=0)
    fit(bad, ())
    bad.save(tmp_path / "bad.npz")
    with pytest.raises(ShmpError, match="synthetic frames only"):
        real.run_real(None, few_real, tmp_path / "r2", preset="tiny", folds=3, modes=("synthetic",), n_jobs=1,
                      cache_dir=tmp_path / "cache", progress=False, method="cnn", cnn_base=tmp_path / "bad.npz")
    with pytest.raises(ShmpError, match="synthetic dataset"):
        real.run_real(None, few_real, tmp_path / "r3", preset="tiny", method="shmp")


@pytest.fixture(scope="module")
def all_real(real_sample_dir, tmp_path_factory):
    """A writable copy of the 47 shipped real frames (frames are perturbed in place by the tests)."""
    import shutil

    root = tmp_path_factory.mktemp("allreal") / "real_sample"
    shutil.copytree(real_sample_dir / "tools", root / "tools")
    return root


def _scale_depth(root, tool, factor):
    """Rewrite the depth of ``tool``'s frame scaled by ``factor`` (its parts measure ``factor`` times larger)."""
    from shmp.io import UMDDataset
    from shmp.io.umd import write_frame

    ds = UMDDataset(root, frames="labelled")
    rec = next(r for r in ds.records if r.tool == tool)
    frame = ds.load_labelled(rec)
    frame.depth = frame.depth * np.float32(factor)
    write_frame(frame, root / "tools" / tool)


def test_nested_fold_ranges_come_from_the_training_frames_only(all_real):
    from shmp.experiments.real.data import tool_folds
    from shmp.experiments.real.nested import fold_part_ranges
    from shmp.io import UMDDataset

    ds = UMDDataset(all_real, frames="labelled")
    groups = tool_folds([r.tool for r in ds.records], 6)
    held = next(g for g in groups if "knife_03" in g)
    train_knife = next(r.tool for r in ds.records if r.category == "knife" and r.tool not in held)
    before = fold_part_ranges(ds, ds.records, held)
    assert set(before.frames) == {r.stem for r in ds.records if r.tool not in held}
    assert before.get("knife", "cut.length") is not None
    _scale_depth(all_real, "knife_03", 1.5)                    # a held-out frame changes: the fold's ranges do not
    ds = UMDDataset(all_real, frames="labelled")
    assert fold_part_ranges(ds, ds.records, held) == before
    _scale_depth(all_real, train_knife, 1.5)                   # a training frame changes: they do
    ds = UMDDataset(all_real, frames="labelled")
    after = fold_part_ranges(ds, ds.records, held)
    assert after != before and after.get("knife", "cut.length") != before.get("knife", "cut.length")
    assert after.get("mug", "contain.length") == before.get("mug", "contain.length")


@pytest.mark.slow
def test_real_benchmark_nested_generates_each_fold_from_its_training_frames(tiny_dataset, few_real, tmp_path,
                                                                          monkeypatch):
    from pathlib import Path

    from shmp.core.errors import ShmpError
    from shmp.experiments.real import run as real_run
    from shmp.experiments.real.nested import fold_part_ranges
    from shmp.io import UMDDataset

    made, make = [], real_run.make_nested_fold

    def spy(s, data, *a):
        assert not any(id(fd.dataset) in data.features for fd in made)  # an earlier fold's features are released
        fold, fd = make(s, data, *a)
        made.append(fd)
        return fold, fd

    monkeypatch.setattr(real_run, "make_nested_fold", spy)
    out = tmp_path / "nested"
    res = real.run_real(tiny_dataset, few_real, out, preset="tiny", folds=3, modes=("optimistic", "nested"),
                        augment=0, n_jobs=1, cache_dir=tmp_path / "cache", progress=False)
    meta = json.loads((out / "metrics.json").read_text())["meta"]
    ds = UMDDataset(few_real, frames="labelled")
    every = {r.stem for r in ds.records}
    assert len(meta["nested"]["nested"]) == len(meta["folds"]) == 3
    for fold, held in zip(meta["nested"]["nested"], meta["folds"]):
        assert fold["held"] == sorted(held)
        train = {r.stem for r in ds.records if r.tool not in held}
        assert set(fold["part_ranges"]["frames"]) == train            # computed from the training frames only
        assert fold["part_ranges"]["digest"] == fold_part_ranges(ds, ds.records, held).digest
        man = json.loads((Path(fold["data"]) / "manifest.json").read_text())
        assert man["part_ranges"]["digest"] == fold["part_ranges"]["digest"]   # the fold's generator used them
        assert not set(man["frames"]) & set(held)                     # held-out tools never rendered
        assert any("temperature" in n for n in fold["notes"]) and any("CRF weight" in n for n in fold["notes"])
    for fold in meta["nested"]["optimistic"]:
        assert set(fold["part_ranges"]["frames"]) == every             # the optimistic row: every frame
    for mode in ("optimistic", "nested"):                             # every real frame scored once
        assert sorted(f["tool"] for f in res[mode]["All + CRF"]["frames"]) == sorted(r.tool for r in ds.records)
    report = (out / "report.md").read_text()
    assert "## Headline: nested" in report and "Optimistic, not the headline" in report
    with pytest.raises(ShmpError, match="method 'shmp' or 'cnn'"):
        real.run_real(tiny_dataset, few_real, tmp_path / "x", preset="tiny", folds=2, modes=("nested",),
                      method="srf")


@pytest.mark.slow
def test_real_benchmark_cnn_nested_fine_tunes_each_fold_with_ranges_from_its_training_frames(few_real, tmp_path,
                                                                                            monkeypatch):
    """--method cnn, mode nested: each fold's fine-tuning renders tools sized by the ranges of its training frames
    (never a held-out one), its temperature is fitted on them, and the headline is the nested row."""
    pytest.importorskip("torch")
    from shmp.cnn import CNNDetector
    from shmp.core.errors import ShmpError
    from shmp.experiments.real.nested import fold_part_ranges
    from shmp.io import UMDDataset

    fits = []
    fit = CNNDetector.fit

    def spy_fit(self, frames=(), *a, **k):
        fits.append((self.warm_start, self.part_ranges))
        captures.append(self.capture_fraction)
        return fit(self, frames, *a, **k)

    captures, criteria = [], []
    recal = CNNDetector.recalibrate

    def spy_recal(self, frames, **k):
        criteria.append(k.get("criterion", "fw"))
        return recal(self, frames, **k)

    monkeypatch.setattr(CNNDetector, "fit", spy_fit)
    monkeypatch.setattr(CNNDetector, "recalibrate", spy_recal)
    out = tmp_path / "real"
    res = real.run_real(None, few_real, out, preset="tiny", folds=2, modes=("both-recal", "nested"), augment=0,
                        n_jobs=1, cache_dir=tmp_path / "cache", progress=False, method="cnn",
                        cnn_params={"capture_fraction": 0.25})
    assert criteria == ["fw", "fw", "auto", "auto"]   # both-recal: one temperature; nested: chosen in the fold
    assert captures == [0.0] + [0.25] * 4                     # the extra parameter: every fine-tuning, not the base
    meta = json.loads((out / "metrics.json").read_text())["meta"]
    ds = UMDDataset(few_real, frames="labelled")
    tuned = [r for w, r in fits if w]
    assert fits[0] == (False, None) and len(tuned) == 2 * len(meta["folds"])   # both-recal's, then nested's
    assert tuned[:2] == [None, None]                                           # both-recal: catalogue ranges
    for ranges, fold, held in zip(tuned[2:], meta["nested"]["nested"], meta["folds"]):
        assert ranges == fold_part_ranges(ds, ds.records, held)
        assert set(ranges.frames) == {r.stem for r in ds.records if r.tool not in held}
        assert fold["part_ranges"]["digest"] == ranges.digest and fold["data"] is None
        assert any("temperature" in n for n in fold["notes"])
        assert any((out / "cnn").glob(f"fold{fold['fold']}-nested-*-ranges-{ranges.digest}.npz"))
    assert sorted(f["tool"] for f in res["nested"]["CNN"]["frames"]) == sorted(r.tool for r in ds.records)
    report = (out / "report.md").read_text()
    assert "**CNN, nested:" in report and "part ranges computed by rule from the fold's training frames" in report
    assert "`capture_fraction=0.25`" in report
    with pytest.raises(ShmpError, match="set by the benchmark"):
        real.run_real(None, few_real, tmp_path / "x", preset="tiny", folds=2, method="cnn",
                      cnn_params={"part_ranges": None})
    with pytest.raises(ShmpError, match="only used with method"):
        real.run_real(tmp_path, few_real, tmp_path / "x", preset="tiny", folds=2, method="shmp",
                      cnn_params={"capture_fraction": 0.5})


@pytest.mark.slow
def test_real_benchmark_scores_the_two_stream_network_the_same_way(few_real, tmp_path, monkeypatch):
    """--method cnn-material: a two-stream base on extended synthetic frames, fine-tuned per fold on the real
    frames (no material labels: the material loss sees the synthetic ones only); its rows carry its name."""
    pytest.importorskip("torch")
    from shmp.cnn import CNNDetector, CNNMaterialDetector
    from shmp.core.errors import ShmpError

    fitted = []
    fit = CNNMaterialDetector.fit

    def spy_fit(self, frames=(), *a, **k):
        fitted.append((type(self).__name__, self.warm_start, self.extended))
        return fit(self, frames, *a, **k)

    monkeypatch.setattr(CNNMaterialDetector, "fit", spy_fit)
    out = tmp_path / "mat"
    res = real.run_real(None, few_real, out, preset="tiny", folds=2, modes=("both-recal",), augment=0,
                        n_jobs=1, cache_dir=tmp_path / "cache", progress=False, method="cnn-material")
    assert fitted == [("CNNMaterialDetector", False, True)] + [("CNNMaterialDetector", True, True)] * 2
    assert list(res["both-recal"]) == ["CNN + material", "CNN + material, ROI auto"]
    assert res["both-recal"]["CNN + material"]["n_frames"] == 12
    meta = json.loads((out / "metrics.json").read_text())["meta"]
    assert meta["cnn"]["model"] == "CNN-material"
    assert isinstance(CNNMaterialDetector.load(out / "cnn" / "base.npz"), CNNMaterialDetector)
    report = (out / "report.md").read_text()
    assert "**CNN + material, both-recal:" in report and "two-stream CNN with material cues" in report
    # a single-stream base is not a two-stream one
    plain = CNNDetector(widths=(4, 4, 4), n_steps=1, batch_size=1, crop_size=32, synthetic_fraction=1.0,
                        synthetic_tools=("mug_03",), stat_frames=1, device="cpu", eval_every=0).fit()
    plain.save(tmp_path / "plain.npz")
    with pytest.raises(ShmpError):
        real.run_real(None, few_real, tmp_path / "r", preset="tiny", folds=2, modes=("synthetic",), n_jobs=1,
                      cache_dir=tmp_path / "cache", progress=False, method="cnn-material",
                      cnn_base=tmp_path / "plain.npz")

