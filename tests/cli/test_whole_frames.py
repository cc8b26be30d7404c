"""``shmp predict`` on whole 640x480 frames: the tool labelled, the board's sides, its markers, the table
and the wall left alone (the default ``--roi auto``), each frame's choice of region recorded."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from shmp.cli import main
from shmp.io.umd import write_frame
from shmp.synthetic.generator import frame_number
from shmp.synthetic.render import SCENE_PARTS

pytestmark = pytest.mark.slow

#: Whole frames of tools of the category_split test side (the shipped models never saw them).
TOOLS = (("knife_12", 10), ("mug_15", 120), ("turner_07", 200))


@pytest.fixture(scope="module")
def whole_frames(tmp_path_factory, whole_synthetic_frame):
    folder = tmp_path_factory.mktemp("whole")
    parts = {}
    for tool, view in TOOLS:
        frame, part = whole_synthetic_frame(tool, view)
        stem = f"{tool}_{frame_number(view):08d}"
        write_frame(frame, folder, stem)
        parts[stem] = (part, frame.labels)
    return folder, parts


def _labels(out, stem):
    return cv2.imread(str(next(out.glob(f"{stem}*_label.png"))), cv2.IMREAD_UNCHANGED)


def test_predict_labels_the_tool_and_leaves_the_board_markers_and_table_alone(whole_frames, tmp_path):
    folder, parts = whole_frames
    auto, none = tmp_path / "auto", tmp_path / "none"
    assert main(["predict", "--input", str(folder), "--out", str(auto), "--quiet"]) == 0
    assert main(["predict", "--input", str(folder), "--out", str(none), "--quiet", "--roi", "none"]) == 0
    off_auto = off_none = 0
    for stem, (part, truth) in parts.items():
        rec = json.loads(next(auto.glob(f"{stem}*_record.json")).read_text())
        assert rec["region"] == "support-plane" and rec["settings"]["roi"] == "auto" and rec["warnings"] == []
        assert json.loads(next(none.glob(f"{stem}*_record.json")).read_text())["region"] == "whole-frame"
        lab, whole = _labels(auto, stem), _labels(none, stem)
        near = cv2.dilate((truth > 0).astype(np.uint8), np.ones((41, 41), np.uint8)) > 0
        scene = (part >= 0) & (part < len(SCENE_PARTS))          # table, rim, wall, floor, board sides, board
        side = part == SCENE_PARTS.index("board_side")
        assert (lab[side] == 0).all()                              # the board's side faces
        assert (lab[scene & ~near] > 0).mean() < 0.002             # markers, board, table, wall, floor
        assert (lab[truth > 0] > 0).mean() > 0.5                   # the tool itself is labelled
        off_auto += int((lab[~near] > 0).sum())
        off_none += int((whole[~near] > 0).sum())
    assert off_auto <= off_none
    summary = json.loads((auto / "summary.json").read_text())
    assert {f["region"] for f in summary["frames"]} == {"support-plane"}


def test_evaluate_records_each_frames_region_and_what_the_background_costs(tmp_path):
    from shmp.model import default_model_path
    from shmp.synthetic import generate

    data = tmp_path / "data"
    generate("tiny", data, seed=0, progress=False)
    out = tmp_path / "ev"
    assert main(["evaluate", "--model", str(default_model_path()), "--data", str(data), "--split", "all", "--out", str(out), "--max-frames", "3",
                 "--no-progress"]) == 0
    rows = (out / "per_frame.csv").read_text().splitlines()
    head = rows[0].split(",")
    assert "region" in head and "background_fp" in head
    regions = {r.split(",")[head.index("region")] for r in rows[1:]}
    assert regions <= {"support-plane", "whole-frame"} and regions
    assert all(int(r.split(",")[head.index("background_fp")]) >= 0 for r in rows[1:])


def test_predict_warns_naming_the_frame_whose_depth_is_not_registered(tmp_path, capsys, whole_synthetic_frame):
    """A pair whose depth is moved 24 px off its colour: shmp predict labels it, warns on stderr naming its
    RGB file, and records the warning; the registered frame beside it gets none."""
    frame, _ = whole_synthetic_frame("hammer_05", 40)
    folder = tmp_path / "in"
    write_frame(frame, folder, "good_00000001")
    frame.depth = np.roll(frame.depth, 24, axis=1)
    write_frame(frame, folder, "moved_00000001")
    out = tmp_path / "out"
    assert main(["predict", "--input", str(folder), "--out", str(out), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "moved_00000001_rgb.jpg" in err and "registered" in err and "good_00000001" not in err
    rec = json.loads(next(out.glob("moved*_record.json")).read_text())
    assert len(rec["warnings"]) == 1 and "registered" in rec["warnings"][0]
    assert json.loads(next(out.glob("good*_record.json")).read_text())["warnings"] == []
    frames = {f["name"]: f for f in json.loads((out / "summary.json").read_text())["frames"]}
    assert any("warnings" in f for n, f in frames.items() if n.startswith("moved"))
