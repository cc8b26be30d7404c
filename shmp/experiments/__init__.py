"""Experiments: the thesis's tables and figures, from a small JSON config to a report.

An experiment trains models (S-HMP feature sets, with or without the CRF, the
structured random forest of section 3.4 and the affordance CNN of section 3.5)
on the training tools of some splits and scores them on the test tools, at the size
of a *preset* (``tiny``, ``demo``, ``thesis``:
:class:`~shmp.experiments.config.SizePreset`, whose synthetic dataset and
HMP architecture have the same name).

- :mod:`shmp.experiments.config`: the config schema (:class:`ExperimentConfig`,
  :class:`ModelSpec`, :func:`load_config`) and the presets (:data:`SIZE_PRESETS`);
- :mod:`shmp.experiments.plan`: split planning, the thesis's two dictionary
  groups;
- :mod:`shmp.experiments.cache` and :mod:`shmp.experiments.bank`: the on-disk
  cache and the :class:`FeatureBank` of dictionaries and per-frame features;
- :mod:`shmp.experiments.runner`: :func:`run_experiment`, :func:`run_split`,
  :func:`train_model`, :func:`train_detector` (the SRF or the CNN);
- :mod:`shmp.experiments.report`: ``metrics.json``, ``results.csv`` and
  ``report.md``, with the figures of :mod:`shmp.experiments.plots` and the
  tables of :mod:`shmp.experiments.tables`, and the thesis's published values
  beside ours (:mod:`shmp.experiments.thesis`);
- :mod:`shmp.experiments.demo`: ``make demo``.

The scoring itself (protocols, the :class:`~shmp.evaluation.Evaluation`
accumulator) is :mod:`shmp.evaluation`.
"""

from shmp.experiments.bank import FeatureBank
from shmp.experiments.config import (
    METHODS,
    SIZE_PRESETS,
    ExperimentConfig,
    ModelSpec,
    SizePreset,
    load_config,
)
from shmp.experiments.runner import run_experiment, run_split, train_detector, train_model

__all__ = [
    "ExperimentConfig", "ModelSpec", "SizePreset", "SIZE_PRESETS", "METHODS", "load_config", "FeatureBank",
    "run_experiment", "run_split", "train_model", "train_detector"]
