"""Split planning: which frames train, which are scored, with which dictionaries.

For one split of a setting, :func:`plan_split` takes the training and test
sides (at most the preset's frames per tool) and lists the dictionary sets
to learn, each with the test frames it codes:

``per-split``
    One set, learned on the split's training tools, codes every test frame.
``two-groups``
    Thesis section 2.7.1: the tools are dealt into two groups
    (:func:`dictionary_groups`); a test tool is coded by the dictionaries of
    the group it is not in (:func:`two_group_plan`), so no dictionary ever
    saw a tool it codes for scoring.

Either way the SVM of a dictionary set learns from every training frame
coded by it.

Besides the splits of :meth:`shmp.io.UMDDataset.split`, a split can be
``clutter`` (Table 3.4): train on every tool, score the clutter scenes
(``clutter/scene_0N``); ``clutter:<split>`` trains on that split's training
tools instead (:func:`split_sides`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shmp.core.errors import DataError
from shmp.io import category_of

__all__ = [
    "CLUTTER",
    "DictionarySet",
    "SplitPlan",
    "dictionary_groups",
    "plan_split",
    "split_sides",
    "two_group_plan",
]

#: The category of the clutter scenes (:func:`shmp.io.category_of`) and the split that scores them.
CLUTTER = "clutter"


@dataclass(frozen=True)
class DictionarySet:
    """One set of HMP dictionaries of a split.

    Attributes
    ----------
    train : UMDDataset
        The frames the dictionaries are learned from.
    scored : list of FrameRecord
        The test frames coded (and scored) with them.
    label : str
        Names the set in progress messages.
    """

    train: object
    scored: list
    label: str


@dataclass(frozen=True)
class SplitPlan:
    """The training side, test side and dictionary sets of one split."""

    split: str
    train: object
    test: object
    dictionaries: tuple


def split_sides(ds, split: str):
    """The training and test sides of ``split``, clutter included.

    Parameters
    ----------
    ds : UMDDataset
    split : str
        Anything :meth:`UMDDataset.split` takes, or ``clutter``: train on the
        frames of every tool, test on every clutter scene (thesis section
        3.6.5, Table 3.4: the three scenes of novel tools in clutter), or
        ``clutter:<split>``: train on the training tools of ``<split>``.

    Returns
    -------
    (UMDDataset, UMDDataset)
        No clutter frame is ever on the training side.
    """
    name, _, base = str(split).strip().partition(":")
    if name != CLUTTER:
        return ds.split(split)
    train = ds.split(base)[0] if base else ds
    train = train.with_records([r for r in train.records if r.category != CLUTTER])
    return train, ds.select(categories=[CLUTTER])


def plan_split(ds, split: str, preset, dictionaries: str = "per-split", seed: int = 0) -> SplitPlan:
    """Plan one split of an experiment.

    Parameters
    ----------
    ds : UMDDataset
    split : str
        Anything :meth:`UMDDataset.split` takes (``category_split``, ``fold:3``, ...)
        or ``clutter`` (:func:`split_sides`).
    preset : SizePreset
        Its ``train_per_tool`` and ``test_per_tool`` cap each side.
    dictionaries : {"per-split", "two-groups"}
    seed : int
        Deals the tools into the two groups.

    Returns
    -------
    SplitPlan

    Raises
    ------
    DataError
        If either side of the split has no labelled frame.
    """
    train, test = split_sides(ds, split)
    train = train.subsample(per_tool=preset.train_per_tool)
    test = test.subsample(per_tool=preset.test_per_tool)
    if len(train) == 0 or len(test) == 0:
        raise DataError(ds.given_root, f"split {split}: {len(train)} training and {len(test)} test frames "
                                       "with labels; both sides need frames")
    if dictionaries == "per-split":
        sets = (DictionarySet(train, list(test.records), f"for {split}"),)
    else:
        sets = tuple(DictionarySet(ds.select(dict_tools), scored, "group")
                     for dict_tools, scored in two_group_plan(ds.tools, test.records, seed))
    return SplitPlan(split, train, test, sets)


def dictionary_groups(tools, seed: int):
    """The thesis's two dictionary groups: tools of each category dealt alternately.

    Returns
    -------
    (set of str, set of str)
        Every category's tools, shuffled by ``seed``, alternate between the
        groups, so both hold every category (with two or more tools).
    """
    rng = np.random.default_rng(seed)
    by_cat: dict[str, list[str]] = {}
    for t in sorted(tools):
        by_cat.setdefault(category_of(t), []).append(t)
    a, b = set(), set()
    for cat in sorted(by_cat):
        ts = list(by_cat[cat])
        rng.shuffle(ts)
        for i, t in enumerate(ts):
            (a if i % 2 == 0 else b).add(t)
    return a, b


def two_group_plan(tools, test_records, seed: int):
    """``[(dictionary tools, test records scored with them), ...]`` of the two-groups mode.

    Each test record goes with the dictionaries learned on the group of
    tools (:func:`dictionary_groups`) that does not hold its tool; a group
    with no test record to score is left out.
    """
    ga, gb = dictionary_groups(tools, seed)
    plan = []
    for mine, other in ((ga, gb), (gb, ga)):
        scored = [r for r in test_records if r.tool in mine]
        if scored:
            plan.append((sorted(other), scored))
    return plan
