"""Bootstrap intervals over frames (:func:`shmp.evaluation.bootstrap_intervals`)."""

from __future__ import annotations

import numpy as np
import pytest

from shmp.core.errors import ConfigError
from shmp.core.labels import AFFORDANCES
from shmp.evaluation import Evaluation, bootstrap_intervals


def _rows(values: dict, n: int):
    """``n`` frames; ``values[aff]`` a list of n scores (None: absent); other affordances absent."""
    return [{f"fw_{a}": (values[a][i] if a in values else None) for a in AFFORDANCES} for i in range(n)]


def test_a_constant_score_has_a_zero_width_interval_and_absent_affordances_none():
    out = bootstrap_intervals(_rows({"grasp": [0.5] * 6}, 6), n_resamples=200)
    assert out["grasp"] == [0.5, 0.5] and out["mean"] == [0.5, 0.5]
    assert out["cut"] is None and out["n_frames"] == 6 and out["level"] == 0.95


def test_the_interval_holds_the_estimate_narrows_with_more_frames_and_is_seeded():
    rng = np.random.default_rng(0)
    vals = list(rng.uniform(0.2, 0.9, 10))
    few = bootstrap_intervals(_rows({"pound": vals}, 10), n_resamples=4000, seed=1)
    many = bootstrap_intervals(_rows({"pound": vals * 9}, 90), n_resamples=4000, seed=1)
    lo, hi = few["pound"]
    assert lo < np.mean(vals) < hi
    assert (many["pound"][1] - many["pound"][0]) < 0.5 * (hi - lo)       # sqrt(9) = 3 times narrower, about
    assert bootstrap_intervals(_rows({"pound": vals}, 10), n_resamples=4000, seed=1) == few
    # the mean over affordances averages those present in a resample, as Evaluation does
    two = bootstrap_intervals(_rows({"pound": [0.2] * 4, "cut": [0.8] * 4}, 4), n_resamples=100)
    assert two["mean"] == pytest.approx([0.5, 0.5])


def test_the_rows_of_an_evaluation_are_what_it_takes():
    ev = Evaluation("full")
    rng = np.random.default_rng(3)
    for _ in range(5):
        gt = np.zeros((20, 20), np.uint8)
        gt[5:12, 5:12] = 1
        P = np.zeros((20, 20, 8), np.float32)
        P[..., 1] = rng.uniform(size=(20, 20))
        P[..., 0] = 1 - P[..., 1]
        ev.add(np.argmax(P, axis=2).astype(np.uint8), P, gt)
    out = bootstrap_intervals(ev.rows(), n_resamples=500)
    mean = ev.to_dict()["affordances"]["grasp"]["fw"]
    assert out["grasp"][0] <= mean <= out["grasp"][1] and out["scoop"] is None


def test_bad_arguments_are_refused():
    with pytest.raises(ConfigError):
        bootstrap_intervals([], n_resamples=0)
    with pytest.raises(ConfigError):
        bootstrap_intervals([], level=1.0)
    assert bootstrap_intervals([])["mean"] is None
