"""``shmp train --method cnn``: a CNN model file that predict and evaluate take; fine-tuning and recalibration."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("torch")

from shmp.cli import main  # noqa: E402


@pytest.fixture(scope="module")
def cnn_model(tiny_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("cnn") / "cnn.npz"
    rc = main(["train", "--method", "cnn", "--data", str(tiny_dataset), "--split", "category_split", "--steps", "3",
               "--preset", "tiny", "--batch-size", "2", "--device", "cpu", "--max-frames-per-tool", "1", "--out", str(out), "--quiet"])
    assert rc == 0 and out.is_file() and not out.with_name(out.name + ".ckpt.npz").exists()
    return out


@pytest.mark.slow
def test_a_trained_cnn_is_a_model_that_predict_and_evaluate_take(cnn_model, tiny_dataset, tmp_path):
    from shmp import load_estimator

    m = load_estimator(cnn_model)
    assert type(m).__name__ == "CNNDetector" and m.n_steps_done_ == 3 and m.temperature_ == 1.0
    assert m.data_manifest_["n_frames"] > 0 and m.data_manifest_["synthetic_tools"] > 0
    # held-out F^w on synthetic frames of the split's test tools, after the last step
    (step, fw), = m.data_manifest_["heldout_fw"]
    assert step == 3 and 0 <= fw <= 1
    out = tmp_path / "pred"
    tool = sorted((tiny_dataset / "tools").iterdir())[0]
    assert main(["predict", "--input", str(tool), "--model", str(cnn_model), "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["counts"]["labelled"] > 0 and summary["counts"]["failed"] == 0
    ev = tmp_path / "ev"
    assert main(["evaluate", "--model", str(cnn_model), "--data", str(tiny_dataset), "--split", "category_split",
                 "--out", str(ev), "--quiet"]) == 0
    assert json.loads((ev / "metrics.json").read_text())["mean"]["fw"] is not None


@pytest.mark.slow
def test_init_fine_tunes_a_cnn_and_calibration_data_refits_its_temperature(cnn_model, tiny_dataset, real_sample_dir,
                                                                           tmp_path, capsys):
    from shmp import load_estimator

    out = tmp_path / "tuned.npz"
    rc = main(["train", "--method", "cnn", "--init", str(cnn_model), "--data", str(real_sample_dir), "--split",
               "category_split", "--steps", "2", "--batch-size", "2", "--device", "cpu", "--max-frames-per-tool", "1",
               "--calibration-data", str(real_sample_dir), "--calibration-criterion", "auto", "--out", str(out),
               "--quiet"])
    assert rc == 0, capsys.readouterr().err
    base, tuned = load_estimator(cnn_model), load_estimator(out)
    assert tuned.data_manifest_["init"]["n_steps"] == base.n_steps_done_ == 3 and tuned.n_steps_done_ == 2
    assert tuned.learning_rate == pytest.approx(3e-4) and tuned.warm_start
    rec = tuned.data_manifest_["recalibration"]
    assert rec["n_frames"] > 0 and tuned.temperature_ == rec["temperature"] and "calibration_data" in tuned.data_manifest_
    # "auto": the criterion chosen on halves of the calibration frames' tools, the one applied recorded
    a, b = (set(h) for h in rec["chosen"]["halves"])
    assert a and b and not a & b and len(a | b) == rec["n_frames"]  # one frame per tool
    assert rec["criterion"] == rec["chosen"]["criterion"] and (tuned.affordance_offsets_ is not None) == (
        rec["criterion"] != "fw")
    assert main(["train", "--data", str(tiny_dataset), "--split", "category_split", "--calibration-data",
                 str(real_sample_dir), "--calibration-criterion", "auto", "--out", str(tmp_path / "h.npz"),
                 "--quiet"]) == 2
    assert "applies to --method cnn" in capsys.readouterr().err
    # the SRF takes no calibration data; a fine-tuning start that is not a CNN file is refused
    assert main(["train", "--method", "srf", "--data", str(tiny_dataset), "--split", "category_split",
                 "--calibration-data", str(real_sample_dir), "--out", str(tmp_path / "s.npz"), "--quiet"]) == 2
    assert "not srf" in capsys.readouterr().err
    assert main(["train", "--method", "cnn", "--init", str(tmp_path / "missing.npz"), "--data", str(tiny_dataset),
                 "--split", "category_split", "--out", str(tmp_path / "c.npz"), "--quiet"]) == 2
    assert "missing.npz" in capsys.readouterr().err


@pytest.mark.slow
def test_part_ranges_file_sizes_the_cnn_s_synthetic_tools_and_is_refused_elsewhere(cnn_model, tiny_dataset, tmp_path,
                                                                                  capsys):
    from shmp import load_estimator
    from shmp.synthetic.ranges import PartRanges

    ranges = PartRanges({"knife": {"cut.length": (0.15, 0.18)}}, "a test")
    path = tmp_path / "ranges.json"
    path.write_text(json.dumps(ranges.to_dict()))
    out = tmp_path / "tuned.npz"
    assert main(["train", "--method", "cnn", "--init", str(cnn_model), "--data", str(tiny_dataset), "--split",
                 "category_split", "--steps", "1", "--batch-size", "2", "--device", "cpu", "--max-frames-per-tool",
                 "1", "--part-ranges", str(path), "--out", str(out), "--quiet"]) == 0, capsys.readouterr().err
    assert load_estimator(out).part_ranges == ranges
    assert main(["train", "--data", str(tiny_dataset), "--split", "category_split", "--part-ranges", str(path),
                 "--out", str(tmp_path / "s.npz"), "--quiet"]) == 2
    assert "--part-ranges applies to --method cnn" in capsys.readouterr().err
    path.write_text('{"knife": {"cut.length": [0.3, 0.1]}}')
    assert main(["train", "--method", "cnn", "--init", str(cnn_model), "--data", str(tiny_dataset), "--split",
                 "category_split", "--part-ranges", str(path), "--out", str(tmp_path / "c.npz"), "--quiet"]) == 2
    assert "0 <= lo <= hi" in capsys.readouterr().err and not (tmp_path / "c.npz").exists()
