"""Experiment protocols end to end on the tiny preset: runner, cache, evaluate, demo pieces, notebook."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from shmp.core.errors import ConfigError
from shmp.experiments.cache import ArrayStore, config_key, frame_key
from shmp.experiments.config import (
    SIZE_PRESETS,
    ExperimentConfig,
    ModelSpec,
    load_config,
)
from shmp.experiments.plan import dictionary_groups, two_group_plan
from shmp.experiments.runner import run_experiment, train_model
from shmp.io import UMDDataset
from shmp.resources import EXPERIMENTS

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("feature_cache")


@pytest.fixture(scope="session")
def known_novel(tiny_dataset, cache_dir, tmp_path_factory):
    """A small Table-2.2-like run on the category and novel splits (the notebook reuses its cache)."""
    cfg = ExperimentConfig(
        name="t22", settings={"known": ["category_split"], "novel": ["novel_split"]},
        models=(ModelSpec("Appearance", "appearance", False), ModelSpec("Geometry", "geometry", False),
                ModelSpec("All", "all", False), ModelSpec("All + CRF", "all", True)),
        tables=("accuracy", "metrics"), overlays=2)
    out = tmp_path_factory.mktemp("t22")
    metrics = run_experiment(cfg, tiny_dataset, out, preset="tiny", n_jobs=2, cache_dir=cache_dir, progress=False)
    return cfg, metrics, out


@pytest.mark.slow
def test_experiment_outputs(known_novel, tiny_dataset):
    _, _, out = known_novel
    for f in ("metrics.json", "results.csv", "report.md", "accuracy.png", "affordance_accuracy.png",
              "confusion_known.png", "confusion_novel.png"):
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f
    on_disk = json.loads((out / "metrics.json").read_text())
    assert on_disk["settings"].keys() == {"known", "novel"}
    for setting in ("known", "novel"):
        for name in ("Geometry", "All", "All + CRF"):
            m = on_disk["settings"][setting][name]
            acc = m["class_accuracy_mean"]
            assert 0.0 <= acc <= 1.0
            ps = m["per_split"][0]
            # pooled confusion counts every scored pixel exactly once per model
            assert np.asarray(ps["confusion"]).sum() > 0
            # class accuracy is the mean over affordances of the per-class recalls
            per = [ps["affordances"][a]["accuracy"] for a in ps["affordances"]]
            per = [p for p in per if p is not None]
            assert acc == pytest.approx(np.mean(per))
    text = (out / "report.md").read_text()
    assert "| known" in text and "F^w" in text and "overlay_" in text


@pytest.mark.slow
def test_no_test_tool_in_training(known_novel, tiny_dataset):
    _, metrics, _ = known_novel
    ds = UMDDataset(tiny_dataset)
    for setting, split in (("known", "category_split"), ("novel", "novel_split")):
        train, test = ds.split(split)
        ps = metrics["settings"][setting]["All"]["per_split"][0]
        assert ps["n_train"] == len(train) and ps["n_test"] == len(test)
        assert not set(train.tools) & set(test.tools)


@pytest.mark.slow
def test_rerun_uses_the_cache(known_novel, tiny_dataset, cache_dir, tmp_path, monkeypatch):
    cfg, metrics, _ = known_novel
    import shmp.model

    def boom(*a, **k):
        raise AssertionError("recomputed features although they are cached")

    monkeypatch.setattr(shmp.model.SHMP, "extract", boom)
    monkeypatch.setattr(shmp.model.SHMP, "fit_encoder", boom)
    again = run_experiment(cfg, tiny_dataset, tmp_path, preset="tiny", n_jobs=1, cache_dir=cache_dir, progress=False)
    # same seed, same data: identical numbers
    for s in metrics["settings"]:
        for name in metrics["settings"][s]:
            assert again["settings"][s][name]["class_accuracy_mean"] == metrics["settings"][s][name]["class_accuracy_mean"]


def test_cache_keys_follow_content(tiny_dataset, tmp_path):
    ds = UMDDataset(tiny_dataset)
    a, b = ds.records[0], ds.records[1]
    assert frame_key(a) != frame_key(b) and frame_key(a) == frame_key(a)
    assert config_key(1, {"x": 2}) == config_key(1, {"x": 2}) != config_key(1, {"x": 3})
    store = ArrayStore(tmp_path)
    store.save("ns", "ab12", {"x": np.arange(3)}, {"m": 1})
    arrays, meta = store.load("ns", "ab12")
    assert meta == {"m": 1} and arrays["x"].tolist() == [0, 1, 2]
    store.path("ns", "ab12").write_bytes(b"damaged")
    assert store.load("ns", "ab12") is None  # recomputed, never trusted


@pytest.mark.slow
def test_known_folds_with_two_dictionary_groups(tiny_dataset, cache_dir, tmp_path):
    """The 10-fold protocol (two folds here) with the thesis's two dictionary groups."""

    cfg = ExperimentConfig(name="known2", settings={"known": ["fold:1", "fold:2"]},
                           models=(ModelSpec("Geometry", "geometry", False),), dictionaries="two-groups",
                           protocol="full", overlays=0)
    m = run_experiment(cfg, tiny_dataset, tmp_path, preset="tiny", n_jobs=2, cache_dir=cache_dir, progress=False)
    g = m["settings"]["known"]["Geometry"]
    assert [ps["split"] for ps in g["per_split"]] == ["fold:1", "fold:2"]
    assert g["class_accuracy_std"] is not None
    accs = [ps["mean"]["class_accuracy"] for ps in g["per_split"]]
    assert g["class_accuracy_mean"] == pytest.approx(np.mean(accs))
    assert g["class_accuracy_std"] == pytest.approx(np.std(accs, ddof=1))  # MATLAB's std over folds
    assert "±" in (tmp_path / "report.md").read_text()
    for ps in g["per_split"]:  # each SVM learns from the whole training side of the fold
        train = UMDDataset(tiny_dataset).split(ps["split"])[0].subsample(per_tool=SIZE_PRESETS["tiny"].train_per_tool)
        assert ps["n_train"] == len(train.records)
        assert ps["n_train_per_svm"] == [len(train.records)] * 2


def test_two_group_plan_never_codes_a_test_tool_with_its_own_dictionaries(tiny_dataset):
    """Each test tool is scored with the dictionaries of the other group only."""
    ds = UMDDataset(tiny_dataset)
    for split in ("fold:1", "fold:2", "category_split"):
        _, test = ds.split(split)
        plan = two_group_plan(ds.tools, test.records, seed=0)
        scored = [r.stem for _, recs in plan for r in recs]
        assert sorted(scored) == sorted(r.stem for r in test.records)  # every test frame, once
        assert len(plan) == 2  # test tools fall in both groups: two dictionary sets
        for dict_tools, recs in plan:
            assert not set(dict_tools) & {r.tool for r in recs}
            assert set(dict_tools) < set(ds.tools)


def test_two_dictionary_groups():
    tools = [f"{c}_{i:02d}" for c in ("mug", "knife", "bowl") for i in range(1, 6)]
    a, b = dictionary_groups(tools, seed=0)
    assert a | b == set(tools) and not a & b
    for c in ("mug", "knife", "bowl"):
        na = sum(t.startswith(c) for t in a)
        assert abs(na - (5 - na)) <= 1  # every category on both sides
    assert dictionary_groups(tools, seed=0) == (a, b)


@pytest.mark.slow
@pytest.mark.subprocess
def test_train_save_evaluate_cli(known_novel, tiny_dataset, cache_dir, tmp_path):
    from shmp.experiments.bank import FeatureBank

    ds = UMDDataset(tiny_dataset)
    bank = FeatureBank(ds, SIZE_PRESETS["tiny"].model_params(), ArrayStore(cache_dir), progress=False)
    model = train_model(ds, "novel_split", ModelSpec("All + CRF", "all", True), "tiny", bank,
                        kinds=("rgb", "gray", "depth", "normal", "curvature"))
    path = tmp_path / "m.npz"
    model.save(path)
    for protocol in ("authors", "full"):
        out = tmp_path / protocol
        r = subprocess.run([sys.executable, "-m", "shmp", "evaluate", "--model", str(path), "--data",
                            str(tiny_dataset), "--split", "novel_split", "--out", str(out), "--protocol", protocol,
                            "--no-progress", "--overlays", "1"], check=False, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr[-2000:]
        d = json.loads((out / "metrics.json").read_text())
        _, test = ds.split("novel_split")
        assert d["n_frames"] == len(test) and d["protocol"] == protocol
        assert set(d["affordances"]) == {"grasp", "cut", "scoop", "contain", "pound", "support", "wrap-grasp"}
        assert (out / "report.md").is_file() and (out / "confusion.png").is_file()


def test_feature_bank_keeps_roi_features_apart(tiny_dataset, tmp_path):
    """A bank with ``roi`` caches other entries: the ROI frames' inactive rows are zero, the active ones
    those of the whole frame; a bank without it reads back its own whole-frame features."""
    from shmp.experiments.bank import FeatureBank

    ds = UMDDataset(tiny_dataset)
    recs = ds.records[:3]
    store = ArrayStore(tmp_path / "store")
    params = SIZE_PRESETS["tiny"].model_params()
    full_bank = FeatureBank(ds, params, store, progress=False)
    enc, key = full_bank.encoder(ds.with_records(recs), ("depth", "normal"), 0)
    full = full_bank.features(recs, enc, key)
    roi = FeatureBank(ds, {**params, "roi": "support-plane"}, store, progress=False).features(recs, enc, key)
    assert len(list((tmp_path / "store" / "features").rglob("*.npz"))) == 2 * len(recs)
    for stem, (ff, _) in roi.items():
        f0 = full[stem][0]
        assert f0.active is None and ff.active is not None and 0 < ff.active.sum() < len(ff.active)
        np.testing.assert_allclose(ff.X[ff.active], f0.X[ff.active], rtol=1e-3, atol=1e-3)   # float16 cache
        assert not ff.X[~ff.active].any()
    again = FeatureBank(ds, params, store, progress=False).features(recs, enc, key)
    assert all(again[s][0].active is None for s in again)


@pytest.mark.slow
def test_feature_ablation_notebook(tiny_dataset, cache_dir, tmp_path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(REPO / "notebooks" / "feature_ablation.ipynb", as_version=4)
    env = {"SHMP_PRESET": "tiny", "SHMP_DATA": str(tiny_dataset), "SHMP_RESULTS": str(tmp_path / "none"),
           "SHMP_NOTEBOOK_OUT": str(tmp_path / "nb"), "SHMP_CACHE": str(cache_dir)}
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        nbclient.NotebookClient(nb, timeout=900, kernel_name="python3",
                                resources={"metadata": {"path": str(REPO / "notebooks")}}).execute()
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    out = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    assert "appearance" in out and "geometry" in out
    m = json.loads((tmp_path / "nb" / "metrics.json").read_text())
    assert set(m["settings"]) == {"known", "novel"}
    assert {"rgb", "gray", "depth", "normal", "curvature"} <= set(m["settings"]["known"])


def test_cache_keys_change_with_the_cache_version(monkeypatch):
    """Raising CACHE_VERSION (a code change that alters features) retires every entry."""
    from shmp.experiments import cache

    before = config_key("features", {"x": 1})
    monkeypatch.setattr(cache, "CACHE_VERSION", cache.CACHE_VERSION + 1)
    assert config_key("features", {"x": 1}) != before


def _config(**options):
    d = {"name": "x", "settings": {"known": ["category_split"]}, "models": [{"name": "All", "features": "all"}]}
    d.update(options)
    return d


@pytest.mark.parametrize("options, option", [
    ({"tables": ["accuracy", "metrix"]}, "tables"),  # a typo in a table kind
    ({"tabels": ["accuracy"]}, "tabels"),  # a typo in an option's name
    ({"dictionaries": "two-group"}, "dictionaries"),
    ({"protocol": "author"}, "protocol"),
    ({"models": [{"name": "All", "features": "al"}]}, "features"),
    ({"models": [{"name": "All"}, {"name": "All", "crf": True}]}, "models"),
    ({"overlays": -1}, "overlays"),
    ({"reference": "table23"}, "reference"),  # not a thesis table
])
def test_config_typos_are_refused_naming_the_file_and_option(tmp_path, options, option):
    """Every option is checked once, when the config is made; load_config names the file."""
    p = tmp_path / "typo.json"
    p.write_text(json.dumps(_config(**options)))
    with pytest.raises(ConfigError, match=option) as e:
        load_config(p)
    assert str(p) in str(e.value)
    with pytest.raises(ConfigError, match=option):
        ExperimentConfig.from_dict(_config(**options))


def test_shipped_configs_load():
    from shmp.core.features import resolve_features
    from shmp.experiments.config import TABLE_KINDS
    from shmp.experiments.thesis import TABLE_3_5

    cfgs = {}
    for p in sorted(EXPERIMENTS.glob("*.json")):
        cfg = cfgs[p.stem] = load_config(p)
        assert cfg.name == p.stem and all(t in TABLE_KINDS for t in cfg.tables)
    folds = [f"fold:{k}" for k in range(1, 11)]
    # Fig. 2.3 / 2.4 on the known-category 10-fold with the two dictionary groups
    assert cfgs["features"].settings["known"] == folds and cfgs["features"].dictionaries_for("known") == "two-groups"
    # Table 3.3's S-HMP codes the features of section 3.3
    shmp_spec = next(m for m in cfgs["table33"].models if m.name == "S-HMP")
    assert resolve_features(shmp_spec.features) == ("depth", "normal", "curvature", "sicv") and shmp_spec.crf
    # Table 3.3's SRF: the structured random forest on the same features
    srf_spec = next(m for m in cfgs["table33"].models if m.method == "srf")
    assert srf_spec.kinds() == ("depth", "normal", "curvature", "sicv") and not srf_spec.crf
    # Table 3.5: the thesis's four feature combinations, in its order, for S-HMP and for the SRF
    combos = [("depth",), ("depth", "normal"), ("depth", "normal", "curvature"), ("depth", "normal", "curvature", "sicv")]
    for method, prefix in (("shmp", ""), ("srf", "SRF "), ("cnn", "CNN ")):
        specs = [m for m in cfgs["table35"].models if m.method == method]
        assert [m.name.removeprefix(prefix) for m in specs] == list(TABLE_3_5)
        assert [m.kinds() for m in specs] == combos
    # Table 3.3's and Table 3.4's CNN: the network on every feature of section 3.3
    for name in ("table33", "clutter"):
        cnn_spec = next(m for m in cfgs[name].models if m.method == "cnn")
        assert cnn_spec.kinds() == ("depth", "normal", "curvature", "sicv") and not cnn_spec.crf
    assert cfgs["clutter"].settings == {"clutter": ["clutter"]}
    refs = {n: c.reference for n, c in cfgs.items()}
    assert refs["table22"] == refs["known"] == refs["novel"] == "table22"
    assert (refs["table33"], refs["clutter"], refs["table35"]) == ("table33", "table34", "table35")
    # every experiment but the demo is a Make target
    make = (REPO / "Makefile").read_text()
    line = next(ln for ln in make.splitlines() if ln.startswith("EXPERIMENTS :="))
    assert set(line.split(":=")[1].split()) == set(cfgs) - {"demo"}


@pytest.mark.slow
def test_all_plus_crf_is_scored_on_what_the_crf_produces(known_novel):
    """"All" scores the SVM's maps, "All + CRF" the CRF's marginals: with w > 0 their F^w differ."""
    _, metrics, _ = known_novel
    for setting in ("known", "novel"):
        s = metrics["settings"][setting]
        a, c = s["All"]["per_split"][0], s["All + CRF"]["per_split"][0]
        if c.get("crf_weight", 1.0) > 0:
            assert a["mean"]["fw"] != c["mean"]["fw"]


def test_crf_weight_is_chosen_on_the_background_excluded_accuracy():
    """Table 2.2's measure (affordances only) picks the smoothing that repairs a part at the
    background's expense; the criterion with the background as a class keeps w = 0."""
    from types import SimpleNamespace

    from shmp.evaluation.metrics import class_accuracy
    from shmp.model.training import choose_crf_weight

    # one row of three segments: grasp (sure), grasp (mistaken for cut), background (unsure)
    U = np.full((3, 8), 5.0)
    U[0, 1] = 0.0
    U[1, 2], U[1, 1] = 0.0, 0.2
    U[2, 0], U[2, 1] = 0.0, 0.3
    seg = np.arange(3).reshape(1, 3)
    gt = np.array([[1, 1, 0]], np.uint8)
    feats = [SimpleNamespace(graph=SimpleNamespace(edges=np.array([[0, 1], [1, 2]])), segments=seg, labels=gt,
                             weights=np.ones(2)) for _ in range(4)]
    groups = np.array(["tool_a", "tool_a", "tool_b", "tool_b"])
    grid = (0.0, 10.0)
    w, scores, g = choose_crf_weight([U] * 4, feats, groups, grid=grid, n_splits=2)
    assert w == 10.0 and g.tolist() == [0.0, 10.0]
    # the fold scores are class_accuracy of the CRF labels, background excluded
    assert scores[0] == pytest.approx([class_accuracy(np.array([[1, 2, 0]]), gt)] * 2)  # w = 0: 0.5
    assert scores[1] == pytest.approx([class_accuracy(np.array([[1, 1, 1]]), gt)] * 2)  # w = 10: 1.0
    w_old, scores_old, _ = choose_crf_weight([U] * 4, feats, groups, grid=grid, n_splits=2, include_background=True)
    assert w_old == 0.0
    assert scores_old[0] == pytest.approx([class_accuracy(np.array([[1, 2, 0]]), gt, include_background=True)] * 2)


def test_clutter_split_trains_on_tools_and_scores_the_scenes(tiny_dataset):
    from shmp.experiments.plan import split_sides

    ds = UMDDataset(tiny_dataset)
    train, test = split_sides(ds, "clutter")
    scenes = [r for r in ds.records if r.category == "clutter"]
    assert scenes and sorted(r.stem for r in test.records) == sorted(r.stem for r in scenes)
    assert sorted(r.stem for r in train.records) == sorted(r.stem for r in ds.records if r.category != "clutter")
    for r in test.records:  # the scenes carry ranked labels like the tools
        assert ds.load(r).ranks is not None
    tr2, te2 = split_sides(ds, "clutter:category_split")
    assert set(tr2.tools) == set(ds.split("category_split")[0].tools) - {r.tool for r in scenes}
    assert [r.stem for r in te2.records] == [r.stem for r in test.records]


@pytest.mark.slow
def test_clutter_experiment_reports_the_thesis_beside_ours(tiny_dataset, cache_dir, tmp_path):
    """Table 3.4: trained on the tools, scored on the clutter scenes, the thesis's S-HMP column beside ours."""
    cfg = ExperimentConfig(name="clutter", settings={"clutter": ["clutter"]},
                           models=(ModelSpec("Geometry", "geometry", False),), tables=("metrics",),
                           reference="table34", overlays=0)
    m = run_experiment(cfg, tiny_dataset, tmp_path, preset="tiny", n_jobs=1, cache_dir=cache_dir, progress=False)
    ps = m["settings"]["clutter"]["Geometry"]["per_split"][0]
    ds = UMDDataset(tiny_dataset)
    assert ps["n_test"] == sum(r.category == "clutter" for r in ds.records)
    assert ps["n_train"] == sum(r.category != "clutter" for r in ds.records)
    assert m["reference"] == "table34" and list(m["thesis"]["HMP"]["Mean"]) == [0.250, 0.105, 0.563]
    text = (tmp_path / "report.md").read_text()
    row = next(ln for ln in text.splitlines() if ln.startswith("| Mean"))
    assert "0.250, 0.105, 0.563" in row and "thesis S-HMP, Table 3.4" in text


def test_thesis_values_beside_ours_in_the_tables():
    from shmp.experiments import thesis
    from shmp.experiments.tables import ablation_table, accuracy_table, metrics_table

    tab = accuracy_table({"known": {"Appearance": [0.7, 0.8], "All + CRF": [0.9]}, "novel": {"All": [0.5]}},
                         reference=thesis.accuracy_reference("table22"))
    lines = tab.splitlines()
    known_thesis = next(ln for ln in lines if ln.startswith("| known (thesis)"))
    assert "73.2 ± 3.5" in known_thesis and "86.5 ± 5.0" in known_thesis
    assert "64.8" in next(ln for ln in lines if ln.startswith("| novel (thesis)"))
    assert thesis.accuracy_reference("table33") == {} and thesis.metrics_reference("table22") is None
    ref = thesis.metrics_reference("table33")
    assert ref["affordances"]["cut"] == {"fw": 0.373, "rw": 0.043, "tau": 0.831}
    assert "0.557, 0.082, 0.751" in next(ln for ln in metrics_table({"t": ref}).splitlines() if ln.startswith("| Mean"))
    ab = ablation_table({"Depth": 0.5, "Depth+SNorm": 0.52, "Depth+SNorm+PCurv": None,
                         "Depth+SNorm+PCurv+SI+CV": 0.49}, thesis.ablation_reference("table35"))
    rows = {ln.split("|")[1].strip(): [c.strip() for c in ln.split("|")[2:-1]] for ln in ab.splitlines()[2:]}
    assert rows["Depth"] == ["0.500", "0.539"]
    assert rows["Depth+SNorm"] == ["0.520 (+0.020)", "0.547 (+0.008)"]
    assert rows["Depth+SNorm+PCurv"] == ["-", "0.562 (+0.023)"]
    assert rows["Depth+SNorm+PCurv+SI+CV"] == ["0.490 (-0.010)", "0.557 (+0.018)"]
    with pytest.raises(ConfigError, match="thesis table"):
        thesis.accuracy_reference("table99")


# ---------------------------------------------------------------- the SRF beside S-HMP
#: A small forest for the tests (the presets use the thesis's K = 8, D_t = 64).
_SMALL_SRF = {"n_trees": 2, "max_depth": 8, "patch_size": 16, "n_labels": 10, "n_jobs": 1}


@pytest.fixture
def small_srf(monkeypatch):
    from shmp.experiments.config import SizePreset

    monkeypatch.setattr(SizePreset, "srf_params", lambda self: dict(_SMALL_SRF))
    return dict(_SMALL_SRF)


def _score_directly(model, ds, records, protocol="authors"):
    """An Evaluation of ``model``'s predictions of ``records``, by hand."""
    from shmp.evaluation import Evaluation

    ev = Evaluation(protocol)
    for r in records:
        frame = ds.load_labelled(r)
        pred = model.predict_frame(frame)
        ev.add(pred.labels, pred.proba, frame.labels, frame.ranks, tool=r.tool, category=r.category)
    return ev.to_dict()


def _assert_same_scores(got, want):
    assert got["n_frames"] == want["n_frames"]
    for a, w in want["affordances"].items():
        for k in ("fw", "rw", "tau", "accuracy"):
            assert got["affordances"][a][k] == pytest.approx(w[k], nan_ok=True), (a, k)
    assert got["mean"]["fw"] == pytest.approx(want["mean"]["fw"])


@pytest.mark.slow
def test_srf_model_is_scored_beside_shmp_by_the_same_evaluation(tiny_dataset, cache_dir, tmp_path, small_srf):
    """An SRF model of a config trains on the split's training frames and its row is what scoring the
    detector's predictions of the test frames with shmp.evaluation gives; the report shows the thesis's
    S-HMP and SRF columns beside ours."""
    from shmp.srf import SRFDetector

    cfg = ExperimentConfig(name="t33", settings={"novel": ["novel_split"]},
                           models=(ModelSpec("Geometry", "geometry", False), ModelSpec("SRF", "chapter3", False, "srf")),
                           tables=("metrics",), reference="table33", overlays=1)
    m = run_experiment(cfg, tiny_dataset, tmp_path, preset="tiny", n_jobs=1, cache_dir=cache_dir, progress=False)
    s = m["settings"]["novel"]
    assert list(s) == ["Geometry", "SRF"] and s["SRF"]["method"] == "srf" and s["Geometry"]["method"] == "shmp"
    ds = UMDDataset(tiny_dataset)
    train, test = ds.split("novel_split")
    ps = s["SRF"]["per_split"][0]
    assert ps["n_train"] == len(train) and ps["n_test"] == len(test) == s["Geometry"]["per_split"][0]["n_test"]
    model = SRFDetector(**small_srf, features="chapter3", random_state=0).fit(train)
    assert ps["n_patches"] == model.n_patches_
    _assert_same_scores(ps, _score_directly(model, ds, test.records))
    _assert_same_scores(s["SRF"]["pooled"], _score_directly(model, ds, test.records))
    text = (tmp_path / "report.md").read_text()
    assert "thesis S-HMP, Table 3.3" in text and "thesis SRF, Table 3.3" in text
    mean = next(ln for ln in text.splitlines() if ln.startswith("| Mean"))
    assert "0.557, 0.082, 0.751" in mean and "0.460, 0.081, 0.643" in mean
    assert any(r["model"] == "SRF" for r in _csv_rows(tmp_path / "results.csv"))


def _csv_rows(path):
    import csv

    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("model, option", [
    ({"name": "SRF", "method": "rf"}, "method"),                   # not a method
    ({"name": "SRF", "method": "srf", "crf": True}, "crf"),        # the SRF has no CRF
    ({"name": "SRF", "method": "srf", "features": "rgb"}, "features"),  # not a kind of section 3.3
])
def test_srf_model_options_are_checked(tmp_path, model, option):
    p = tmp_path / "srf.json"
    p.write_text(json.dumps(_config(models=[model])))
    with pytest.raises(ConfigError, match=option) as e:
        load_config(p)
    assert str(p) in str(e.value)


def test_srf_models_code_no_hmp_kinds():
    """The HMP encoder of an experiment codes what its S-HMP models need; an SRF model adds nothing."""
    from shmp.core.features import CHAPTER2_KINDS

    cfg = ExperimentConfig(name="x", settings={"k": ["category_split"]},
                           models=(ModelSpec("All", "all"), ModelSpec("SRF", "chapter3", method="srf")))
    assert cfg.coded_kinds() == list(CHAPTER2_KINDS)
    assert ModelSpec("SRF", "all", method="srf").kinds() == ("depth", "normal", "curvature", "sicv")


@pytest.mark.slow
def test_evaluate_model_takes_an_srf_file(tiny_dataset, cache_dir, tmp_path, small_srf):
    from shmp.experiments.bank import FeatureBank
    from shmp.experiments.evaluate import evaluate_model
    from shmp.model import load_estimator
    from shmp.srf import SRFDetector

    ds = UMDDataset(tiny_dataset)
    bank = FeatureBank(ds, SIZE_PRESETS["tiny"].model_params(), ArrayStore(cache_dir), progress=False)
    model = train_model(ds, "novel_split", ModelSpec("SRF", "chapter3", method="srf"), "tiny", bank)
    assert isinstance(model, SRFDetector) and model.n_trees == small_srf["n_trees"]
    path = tmp_path / "srf.npz"
    model.save(path)
    assert isinstance(load_estimator(path), SRFDetector)
    ev, _, bad = evaluate_model(path, tiny_dataset, "novel_split", progress=False)
    _, test = ds.split("novel_split")
    assert not bad
    _assert_same_scores(ev.to_dict(), _score_directly(model, ds, test.records))


def test_ablation_lists_each_method_against_its_thesis_column():
    from shmp.experiments.report import _ablation_section

    kinds = {"Depth": ["depth"], "Depth+SNorm": ["depth", "normal"]}

    def model(method, fw, k):
        return {"method": method, "kinds": kinds[k], "pooled": {"mean": {"fw": fw}}}

    metrics = {"settings": {"novel": {"Depth": model("shmp", 0.5, "Depth"),
                                      "Depth+SNorm": model("shmp", 0.6, "Depth+SNorm"),
                                      "SRF Depth": model("srf", 0.3, "Depth"),
                                      "SRF Depth+SNorm": model("srf", 0.35, "Depth+SNorm")}}}
    text = "\n".join(_ablation_section(metrics, "table35"))
    rows = {ln.split("|")[1].strip(): [c.strip() for c in ln.split("|")[2:-1]] for ln in text.splitlines()
            if ln.startswith("| ") and not ln.startswith("| Feature")}
    assert rows["Depth+SNorm"] == ["0.600 (+0.100)", "0.547 (+0.008)"]        # S-HMP: change over S-HMP's Depth
    assert rows["SRF Depth"] == ["0.300", "0.323"]                            # the SRF's own baseline
    assert rows["SRF Depth+SNorm"] == ["0.350 (+0.050)", "0.444 (+0.121)"]    # and the thesis's SRF column
    assert "F^w (thesis SRF)" in text and "F^w (thesis S-HMP)" in text


# ---------------------------------------------------------------- the CNN beside S-HMP
@pytest.mark.parametrize("model, option", [
    ({"name": "CNN", "method": "cnn", "crf": True}, "crf"),             # the CNN has no CRF
    ({"name": "CNN", "method": "cnn", "features": "rgb"}, "features"),  # not a kind of section 3.3
    ({"name": "CNN", "method": "cnns"}, "method"),
])
def test_cnn_model_options_are_checked(tmp_path, model, option):
    p = tmp_path / "cnn.json"
    p.write_text(json.dumps(_config(models=[model])))
    with pytest.raises(ConfigError, match=option) as e:
        load_config(p)
    assert str(p) in str(e.value)


def test_a_config_with_a_cnn_model_loads_and_codes_no_hmp_kinds(tmp_path):
    from shmp.core.features import CHAPTER2_KINDS
    from shmp.experiments.config import FRAME_METHODS, METHODS

    assert "cnn" in METHODS and set(FRAME_METHODS) == {"srf", "cnn", "cnn-material"}
    p = tmp_path / "cnn.json"
    p.write_text(json.dumps(_config(models=[{"name": "All", "features": "all"},
                                            {"name": "CNN", "method": "cnn", "features": "depth+snorm"}])))
    cfg = load_config(p)
    cnn = cfg.models[1]
    assert cnn.method == "cnn" and not cnn.crf and cnn.kinds() == ("depth", "normal")
    assert ModelSpec("CNN", "all", method="cnn").kinds() == ("depth", "normal", "curvature", "sicv")
    assert ModelSpec("CNN", ["SNorm", "depth"], method="cnn").kinds() == ("depth", "normal")
    assert cfg.coded_kinds() == list(CHAPTER2_KINDS)  # the CNN reads the frames, not HMP codes
    with pytest.raises(ConfigError, match="has no CRF"):
        ModelSpec("CNN", "all", True, "cnn")


def test_cnn_params_per_preset():
    """Every preset's CNN parameters are CNNDetector parameters; tiny is small, demo and thesis Table 3.1."""
    from shmp.cnn import CNNDetector

    names = set(CNNDetector().get_params())
    p = {k: SIZE_PRESETS[k].cnn_params() for k in ("tiny", "demo", "thesis")}
    for params in p.values():
        assert set(params) <= names
        assert not {"features", "random_state", "synthetic_tools"} & set(params)  # the runner's, per model and split
        CNNDetector(**params).get_params()  # stores them as given
    assert max(p["tiny"]["widths"]) <= 32 and p["tiny"]["n_steps"] <= 50 and p["tiny"]["crop_size"] <= 64
    assert p["tiny"]["device"] == "cpu"  # the tests: the same seed, the same weights
    assert p["demo"]["widths"] == p["thesis"]["widths"] == (64, 128, 256)  # Table 3.1
    assert p["demo"]["crop_size"] == 96 and p["demo"]["batch_size"] == 8
    # the demo fits 2 CPU cores: at about 1 s a step (up to 1.8 s with the cores shared), within an hour
    assert 1000 <= p["demo"]["n_steps"] <= 60 * 60 / 1.8
    assert p["thesis"]["n_steps"] > p["demo"]["n_steps"]
    SIZE_PRESETS["tiny"].cnn_params()["widths"] = (1, 1, 1)  # a copy: the preset is unchanged
    assert SIZE_PRESETS["tiny"].cnn_params()["widths"] == p["tiny"]["widths"]


def test_ablation_lists_the_cnn_against_the_thesis_cnn_column():
    from shmp.experiments import thesis
    from shmp.experiments.report import _ablation_section

    assert [v["CNN"][0] for v in thesis.TABLE_3_5.values()] == [0.430, 0.659, 0.663, 0.672]
    assert thesis.metrics_reference("table33", thesis.METHOD_COLUMNS["cnn"])["mean"] == {
        "fw": 0.672, "rw": 0.109, "tau": 0.917}
    assert thesis.metrics_reference("table34", "CNN")["mean"] == {"fw": 0.298, "rw": 0.142, "tau": 0.695}

    def model(method, fw, kinds):
        return {"method": method, "kinds": kinds, "pooled": {"mean": {"fw": fw}}}

    metrics = {"settings": {"novel": {"Depth": model("shmp", 0.5, ["depth"]),
                                      "CNN Depth": model("cnn", 0.4, ["depth"]),
                                      "CNN Depth+SNorm": model("cnn", 0.6, ["depth", "normal"])}}}
    text = "\n".join(_ablation_section(metrics, "table35"))
    rows = {ln.split("|")[1].strip(): [c.strip() for c in ln.split("|")[2:-1]] for ln in text.splitlines()
            if ln.startswith("| ") and not ln.startswith("| Feature")}
    assert rows["CNN Depth"] == ["0.400", "0.430"]
    assert rows["CNN Depth+SNorm"] == ["0.600 (+0.200)", "0.659 (+0.228)"]
    assert "F^w (thesis CNN)" in text and "CNN:" in text


@pytest.mark.slow
def test_cnn_model_is_scored_beside_shmp_and_never_sees_a_test_tool(tiny_dataset, cache_dir, tmp_path,
                                                                     monkeypatch):
    """A CNN model of a config trains on the split's training frames and renders synthetic frames of its
    training tools only; its row in metrics.json and the report is what scoring its predictions of the
    test frames with shmp.evaluation gives, beside the thesis's CNN column."""
    pytest.importorskip("torch")
    from shmp.cnn import CNNDetector
    from shmp.experiments import runner
    from shmp.io.splits import load_split

    fitted = []

    class Recording(CNNDetector):
        def fit(self, frames=(), y=None, **kw):
            fitted.append((self, sorted({f.name for f in frames}), sorted(frames.tools)))
            return super().fit(frames, y, **kw)

    monkeypatch.setattr(runner, "CNNDetector", Recording)
    cfg = ExperimentConfig(name="t33", settings={"novel": ["novel_split"]},
                           models=(ModelSpec("Geometry", "geometry", False), ModelSpec("CNN", "all", False, "cnn")),
                           tables=("metrics",), reference="table33", overlays=1)
    m = run_experiment(cfg, tiny_dataset, tmp_path, preset="tiny", n_jobs=1, cache_dir=cache_dir, progress=False)
    s = m["settings"]["novel"]
    assert list(s) == ["Geometry", "CNN"] and s["CNN"]["method"] == "cnn"
    assert s["CNN"]["kinds"] == ["depth", "normal", "curvature", "sicv"]
    ds = UMDDataset(tiny_dataset)
    train, test = ds.split("novel_split")
    split = load_split("novel_split", ds.root)
    # one CNN, trained on the training side only; the generator rendered training tools only
    (model, frame_names, frame_tools), = fitted
    assert frame_tools == sorted(train.tools) and not set(frame_tools) & set(test.tools)
    assert len(frame_names) == len(train)
    assert model.synthetic_tools and set(model.synthetic_tools) <= set(split.train)
    assert set(train.tools) <= set(model.synthetic_tools) and not set(model.synthetic_tools) & set(split.test)
    ps = s["CNN"]["per_split"][0]
    tiny = SIZE_PRESETS["tiny"].cnn_params()
    assert ps["n_train"] == len(train) and ps["n_test"] == len(test) == s["Geometry"]["per_split"][0]["n_test"]
    assert ps["n_steps"] == model.n_steps_done_ == tiny["n_steps"] and ps["fit_seconds"] > 0
    assert ps["synthetic_tools"] == list(model.synthetic_tools)
    _assert_same_scores(ps, _score_directly(model, ds, test.records))
    _assert_same_scores(s["CNN"]["pooled"], _score_directly(model, ds, test.records))
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["settings"]["novel"]["CNN"]["pooled"]["mean"]["fw"] == pytest.approx(s["CNN"]["pooled"]["mean"]["fw"])
    assert saved["thesis"]["CNN"]["Mean"] == [0.672, 0.109, 0.917]
    text = (tmp_path / "report.md").read_text()
    assert "thesis S-HMP, Table 3.3" in text and "thesis CNN, Table 3.3" in text
    header = next(ln for ln in text.splitlines() if ln.startswith("| Affordance"))
    assert "CNN (F^w, R^w, tau)" in header and "thesis CNN, Table 3.3 (F^w, R^w, tau)" in header
    mean = next(ln for ln in text.splitlines() if ln.startswith("| Mean"))
    assert "0.557, 0.082, 0.751" in mean and "0.672, 0.109, 0.917" in mean
    assert any(r["model"] == "CNN" for r in _csv_rows(tmp_path / "results.csv"))
