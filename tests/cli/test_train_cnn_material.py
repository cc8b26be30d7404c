"""``shmp train --method cnn-material`` (thesis chapter 4): a two-stream model file that predict and evaluate take,
and the material maps among ``shmp predict``'s outputs."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

pytest.importorskip("torch")

from shmp.cli import main  # noqa: E402
from shmp.core.labels import MATERIAL_COLORS, MATERIAL_NAMES  # noqa: E402


def test_train_cnn_material_then_predict_writes_material_maps_and_part_materials(tiny_extended_dataset, tmp_path):
    from shmp import load_estimator

    model = tmp_path / "cnnm.npz"
    rc = main(["train", "--method", "cnn-material", "--data", str(tiny_extended_dataset), "--split", "category_split",
               "--steps", "3", "--preset", "tiny", "--batch-size", "2", "--device", "cpu", "--max-frames-per-tool", "1",
               "--features", "depth+snorm", "--out", str(model), "--quiet"])
    assert rc == 0 and model.is_file()
    m = load_estimator(model)
    assert type(m).__name__ == "CNNMaterialDetector" and m.n_steps_done_ == 3 and m.kinds_ == ("depth", "normal")
    assert m.model_meta_["method"] == "cnn-material" and m.extended
    out = tmp_path / "pred"
    tool = tiny_extended_dataset / "tools" / "knife_01"
    assert main(["predict", "--input", str(tool), "--model", str(model), "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["counts"]["labelled"] > 0 and summary["counts"]["failed"] == 0
    names = [p.name[: -len("_record.json")] for p in out.glob("*_record.json")]
    assert names
    for name in names:
        colour = cv2.imread(str(out / f"{name}_material.png"), cv2.IMREAD_COLOR)[..., ::-1]
        ids = cv2.imread(str(out / f"{name}_material_ids.png"), cv2.IMREAD_UNCHANGED)
        assert ids.dtype == np.uint8 and ids.ndim == 2 and ids.max() < len(MATERIAL_NAMES)
        assert colour.shape == ids.shape + (3,)
        below = ids.shape[0] // 2  # under the legend: the colours of the ids
        np.testing.assert_array_equal(colour[below:], MATERIAL_COLORS[ids[below:]])
        parts = json.loads((out / f"{name}_parts.json").read_text())["parts"]
        for p in parts:
            assert p["material"]["name"] == MATERIAL_NAMES[p["material"]["id"]] and 0 < p["material"]["share"] <= 1
        record = json.loads((out / f"{name}_record.json").read_text())
        assert {"material", "material_ids"} <= set(record["outputs"])
    # a rerun finds every frame, material maps included, up to date; a damaged material map is redone
    (out / f"{names[0]}_material.png").write_bytes(b"x")
    assert main(["predict", "--input", str(tool), "--model", str(model), "--out", str(out), "--quiet"]) == 0
    counts = json.loads((out / "summary.json").read_text())["counts"]
    assert counts["labelled"] == 1 and counts["up to date"] == len(names) - 1
    ev = tmp_path / "ev"
    assert main(["evaluate", "--model", str(model), "--data", str(tiny_extended_dataset), "--split", "category_split",
                 "--out", str(ev), "--quiet"]) == 0
    assert json.loads((ev / "metrics.json").read_text())["mean"]["fw"] is not None


def test_a_single_cnn_writes_no_material_maps(tiny_extended_dataset, tmp_path):
    model = tmp_path / "cnn.npz"
    assert main(["train", "--method", "cnn", "--data", str(tiny_extended_dataset), "--split", "category_split",
                 "--steps", "1", "--preset", "tiny", "--batch-size", "2", "--device", "cpu", "--max-frames-per-tool",
                 "1", "--out", str(model), "--quiet"]) == 0
    out = tmp_path / "pred"
    assert main(["predict", "--input", str(tiny_extended_dataset / "tools" / "knife_01"), "--model", str(model),
                 "--out", str(out), "--quiet"]) == 0
    assert not list(out.glob("*_material*.png"))
    assert all("material" not in p for f in out.glob("*_parts.json") for p in json.loads(f.read_text())["parts"])
