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


@pytest.fixture(scope="module")
def few_real(real_sample_dir, tmp_path_factory):
    """Twelve of the shipped real frames (every fourth tool): enough for three groups of tools."""
    import shutil

    root = tmp_path_factory.mktemp("real") / "real_sample"
    for tool in sorted(p.name for p in (real_sample_dir / "tools").iterdir())[::4]:
        shutil.copytree(real_sample_dir / "tools" / tool, root / "tools" / tool)
    return root


def test_real_benchmark_scores_each_frame_once_with_unseen_tools(tiny_dataset, few_real, tmp_path, monkeypatch):
    from shmp.model import SHMP

    seen = []                                   # tools of every training set, with the tools then scored
    fit = SHMP.fit_features

    def spy(self, features, encoder=None, *, frame_weight=None):
        seen.append({f.group for f in features})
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


def test_real_benchmark_refuses_bad_options(tiny_dataset, few_real, tmp_path):
    from shmp.errors import ShmpError

    with pytest.raises(ShmpError, match="mode"):
        real.run_real(tiny_dataset, few_real, tmp_path, preset="tiny", modes=("nope",))
    with pytest.raises(ShmpError, match="folds"):
        real.run_real(tiny_dataset, few_real, tmp_path, preset="tiny", folds=1)
    assert real.main(["--data", str(tiny_dataset), "--real", str(few_real), "--preset", "tiny", "--modes", "x",
                      "--out", str(tmp_path)]) == 2
