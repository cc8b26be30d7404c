"""``make table41`` (thesis Table 4.1): CNN against CNN + material over folds split by object, at the tiny preset."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

pytest.importorskip("torch")

from shmp.cnn import CNNDetector  # noqa: E402
from shmp.core.labels import AFFORDANCES  # noqa: E402
from shmp.experiments import thesis  # noqa: E402
from shmp.experiments.config import load_config  # noqa: E402
from shmp.experiments.runner import run_experiment  # noqa: E402
from shmp.io import UMDDataset  # noqa: E402
from shmp.io.splits import N_OBJECT_FOLDS, object_fold  # noqa: E402


def test_the_object_folds_split_tools_and_objects_by_name(tiny_extended_dataset):
    ds = UMDDataset(tiny_extended_dataset)
    seen = set()
    for k in range(1, N_OBJECT_FOLDS + 1):
        train, test = ds.split(f"object-fold:{k}")
        assert test.tools and not set(train.tools) & set(test.tools)
        seen |= set(test.tools)
    assert seen == {t for t in ds.tools if not t.startswith("scene_")}  # every tool and object, no clutter scene
    assert any(t.startswith("apple") for t in seen)  # the non-tool objects are split too
    assert object_fold(["knife_01", "apple_01"]) == object_fold(["apple_01", "knife_01"])


def test_table41_runs_end_to_end_at_tiny_beside_the_thesis(tiny_extended_dataset, tmp_path, monkeypatch):
    cfg = load_config("table41")
    assert cfg.settings["extended"] == [f"object-fold:{k}" for k in range(1, 6)] and cfg.no_affordance
    assert [m.method for m in cfg.models] == ["cnn", "cnn-material"]
    one = dataclasses.replace(cfg, settings={"extended": ["object-fold:2"]})  # one fold: the test's time
    metrics = run_experiment(one, tiny_extended_dataset, tmp_path / "out", preset="tiny", n_jobs=1,
                             cache_dir=tmp_path / "cache", progress=False)
    models = metrics["settings"]["extended"]
    for name in ("CNN", "CNN + material"):
        pooled = models[name]["pooled"]
        assert pooled["mean"]["fw"] is not None
        assert 0 <= pooled["no_affordance"]["fw"] <= 1 and pooled["no_affordance"]["n_images"] > 0
    report = (tmp_path / "out" / "report.md").read_text()
    assert "no affordance" in report and "thesis CNN + material, Table 4.1" in report
    assert "0.4551" in report or "0.455" in report
    # Table 4.1's Mean averages the eight rows (no affordance too): ours is computed the same way beside it
    mean_row = next(line for line in report.splitlines() if line.startswith("| Mean with no affordance"))
    assert "0.455, 0.094, 0.972" in mean_row and "0.403, 0.087, 0.969" in mean_row
    pooled = models["CNN"]["pooled"]
    want = np.mean([pooled["affordances"][a]["fw"] for a in AFFORDANCES] + [pooled["no_affordance"]["fw"]])
    assert f"{want:.3f}," in mean_row.split("|")[2]
    assert "| Mean of the 7 affordances" in report and f"{pooled['mean']['fw']:.3f}," in next(
        line for line in report.splitlines() if line.startswith("| Mean of the 7")).split("|")[2]
    assert json.loads((tmp_path / "out" / "metrics.json").read_text())["reference"] == "table41"
    assert thesis.metrics_reference("table41", "CNN+Material")["no_affordance"] == {"fw": 0.992, "rw": 0.290,
                                                                                    "tau": 0.991}
    # the networks are kept in the cache, named by split, model and key: a rerun (a stopped one too) trains none
    nets = sorted(p.name for p in (tmp_path / "cache" / "cnn").glob("*.npz"))
    assert len(nets) == 2 and [n.split("-")[:2] for n in nets] == [
        ["object_fold_2", "CNN"], ["object_fold_2", "CNN___material"]]
    monkeypatch.setattr(CNNDetector, "fit", lambda *a, **k: pytest.fail("a network was trained again"))
    again = run_experiment(one, tiny_extended_dataset, tmp_path / "again", preset="tiny", n_jobs=1,
                           cache_dir=tmp_path / "cache", progress=False)
    for name in ("CNN", "CNN + material"):
        assert again["settings"]["extended"][name]["pooled"] == models[name]["pooled"]
        first, second = models[name]["per_split"][0], again["settings"]["extended"][name]["per_split"][0]
        assert "reused" not in first and second["reused"]
        # the training time its file records: within the first run's (which also built and saved it), to rounding
        assert 0 < second["fit_seconds"] <= first["fit_seconds"] + 0.06
