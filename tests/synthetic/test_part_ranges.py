"""Part ranges: computed from labelled frames by a rule (qa.parts.part_ranges_from_frames), read by the generator."""

from __future__ import annotations

import json

import numpy as np
import pytest

from shmp.core.errors import ConfigError
from shmp.io.frame import FrameId
from shmp.synthetic import generate
from shmp.synthetic.qa.parts import RANGE_RULE, part_ranges_from_frames
from shmp.synthetic.ranges import DISC, PartRanges
from shmp.synthetic.tools import build_tool


class _F:
    """A stand-in frame: only its id is read when the rows are given."""

    def __init__(self, tool):
        self.id = FrameId(tool, 1)


def _row(tool, category, affordance, length, width=2.0, height=10.0):
    return {"tool": tool, "category": category, "affordance": affordance, "length_cm": length, "width_cm": width,
            "height_mm": height}


def test_rule_spans_the_measured_parts_with_margins_and_keeps_the_catalogue_for_single_tools():
    rows = [_row("knife_01", "knife", "cut", 15.0, 3.0), _row("knife_02", "knife", "cut", 20.0, 4.0),
            _row("knife_03", "knife", "cut", 80.0, 17.0),             # a measurement failure: left out
            _row("bowl_01", "bowl", "contain", 10.0), _row("bowl_02", "bowl", "contain", 14.0),
            _row("shovel_01", "shovel", "support", 9.0)]              # one tool: no range of its own
    frames = [_F(r["tool"]) for r in rows]
    pr = part_ranges_from_frames(frames, rows=rows)
    m = RANGE_RULE["margin"]
    np.testing.assert_allclose(pr.get("knife", "cut.length"), (0.15 * (1 - m), 0.20 * (1 + m)))
    np.testing.assert_allclose(pr.get("knife", "cut.width"), (0.03 * (1 - m), 0.04 * (1 + m)))
    # a bowl's radius is half its measured diameter over the disc factor
    np.testing.assert_allclose(pr.get("bowl", "contain.length"), (0.05 / DISC * (1 - m), 0.07 / DISC * (1 + m)))
    assert pr.get("shovel", "support.length") is None and pr.get("knife", "grasp.width") is None
    assert pr.frames == tuple(sorted(f.id.stem for f in frames))


def test_part_ranges_round_trip_json_and_refuse_bad_input():
    pr = PartRanges({"knife": {"cut.length": (0.1, 0.2)}}, "test", ("knife_01_00000001",))
    back = PartRanges.from_dict(json.loads(json.dumps(pr.to_dict())))
    assert back == pr and back.digest == pr.digest and back.frames == pr.frames
    assert PartRanges({"knife": {"cut.length": (0.1, 0.21)}}).digest != pr.digest
    with pytest.raises(ConfigError):
        PartRanges({"knife": {"cut.volume": (0.1, 0.2)}})
    with pytest.raises(ConfigError):
        PartRanges({"spade": {"cut.length": (0.1, 0.2)}})
    with pytest.raises(ConfigError):
        PartRanges({"knife": {"cut.length": (0.3, 0.2)}})


def test_builder_draws_the_given_range_and_nothing_else_moves():
    base = build_tool("knife_02", 0)
    long = build_tool("knife_02", 0, PartRanges({"knife": {"cut.length": (0.40, 0.41)}}))
    again = build_tool("knife_02", 0, PartRanges({"knife": {"cut.length": (0.40, 0.41)}}))
    blade = [i for i, p in enumerate(long.parts) if p.role == "blade_knife"][0]

    def extent(m):
        F = m.mesh.F[m.mesh.P == blade]
        x = m.mesh.V[np.unique(F), 0]
        return x.max() - x.min()

    assert 0.40 <= extent(long) <= 0.41 + 1e-6 and extent(base) < 0.26
    np.testing.assert_array_equal(long.mesh.V, again.mesh.V)              # same seed, same ranges: same tool
    # the other categories do not move
    np.testing.assert_array_equal(build_tool("mug_02", 0).mesh.V,
                                  build_tool("mug_02", 0, PartRanges({"knife": {"cut.length": (0.4, 0.41)}})).mesh.V)


def test_generate_records_the_ranges_and_renders_only_the_asked_tools(tmp_path):
    pr = PartRanges({"knife": {"cut.length": (0.2, 0.22)}}, "test")
    a = generate("tiny", tmp_path / "a", seed=0, progress=False, part_ranges=pr, tools=["knife_01", "mug_01"])
    man = json.loads((a / "manifest.json").read_text())
    assert man["part_ranges"]["digest"] == pr.digest and man["part_ranges"]["ranges"] == pr.as_dict()
    assert sorted(p.name for p in (a / "tools").iterdir()) == ["knife_01", "mug_01"]
    b = generate("tiny", tmp_path / "b", seed=0, progress=False, part_ranges=pr.to_dict(), tools=["knife_01"])
    for p in sorted((b / "tools" / "knife_01").iterdir()):                  # same seed, same bytes
        assert p.read_bytes() == (a / "tools" / "knife_01" / p.name).read_bytes()
    c = generate("tiny", tmp_path / "c", seed=0, progress=False, tools=["knife_01"])
    assert json.loads((c / "manifest.json").read_text())["part_ranges"] is None
    depth = sorted((c / "tools" / "knife_01").glob("*_depth.png"))[0]
    assert depth.read_bytes() != (a / "tools" / "knife_01" / depth.name).read_bytes()
