"""The configuration of an experiment: its JSON schema and the size presets.

An experiment is a small JSON config (``experiments/<name>.json``)::

    {"name": "table22",
     "settings": {"known": ["fold:1", ..., "fold:10"], "novel": ["novel_split"]},
     "models": [{"name": "Appearance", "features": "appearance", "crf": false},
                {"name": "All + CRF", "features": "all", "crf": true},
                {"name": "SRF", "method": "srf", "features": "chapter3"}],
     "tables": ["accuracy"], "reference": "table22"}

A model is S-HMP (``"method": "shmp"``, the default: superpixels, HMP
codes, SVM, optionally the CRF), the structured random forest of thesis
section 3.4 (``"method": "srf"``, :class:`shmp.srf.SRFDetector`) or the
affordance CNN of section 3.5 (``"method": "cnn"``, :class:`shmp.cnn.CNNDetector`,
the ``shmp[cnn]`` extra), trained on the same frames of every split and
scored by the same evaluation.

read by :func:`load_config` into an :class:`ExperimentConfig`, which checks
every option once, when it is made. How big every stage runs is the
experiment's *preset* (:class:`SizePreset`, ``PRESET=`` of the Make targets,
``--preset`` of ``python -m shmp.experiments``); in :mod:`shmp.experiments`
"preset" means only that.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from numbers import Integral
from pathlib import Path

from shmp.cnn.inputs import resolve_kinds as resolve_cnn_kinds
from shmp.core.errors import ConfigError, DataError
from shmp.core.features import CHAPTER2_KINDS, RAW_FEATURE_KINDS, resolve_features
from shmp.evaluation import get_protocol
from shmp.experiments.thesis import REFERENCES
from shmp.resources import EXPERIMENTS
from shmp.srf.features import resolve_srf_kinds

__all__ = [
    "DICTIONARY_MODES",
    "FRAME_METHODS",
    "METHODS",
    "SIZE_PRESETS",
    "TABLE_KINDS",
    "ExperimentConfig",
    "ModelSpec",
    "SizePreset",
    "get_size_preset",
    "load_config",
]

#: What a report can show: Table 2.2's average class accuracy (``accuracy``;
#: ``features`` is the same table for the per-feature runs of Fig. 2.3 and
#: 2.4), Table 3.3's F^w, R^w and tau (``metrics``) and Table 3.5's mean F^w
#: per feature set with its change over the first (``ablation``).
TABLE_KINDS = ("accuracy", "metrics", "features", "ablation")
#: How a setting's dictionaries are learned: on each split's training tools,
#: or the thesis's two dictionary groups (:mod:`shmp.experiments.plan`).
DICTIONARY_MODES = ("per-split", "two-groups")
#: The methods a model can be: S-HMP (chapter 2, with the features of section 3.3), the
#: structured random forest (section 3.4, :class:`shmp.srf.SRFDetector`) or the affordance
#: CNN (section 3.5, :class:`shmp.cnn.CNNDetector`).
METHODS = ("shmp", "srf", "cnn", "cnn-material")
#: The methods that label whole frames (a detector with ``predict_frame``), not superpixels of HMP codes;
#: ``cnn-material`` is the two-stream network of chapter 4 (:class:`shmp.cnn.CNNMaterialDetector`).
FRAME_METHODS = ("srf", "cnn", "cnn-material")

_CONFIG_KEYS = ("name", "description", "settings", "models", "tables", "protocol", "dictionaries", "overlays",
                "reference", "no_affordance")
_MODEL_KEYS = ("name", "features", "crf", "method")


@dataclass(frozen=True)
class ModelSpec:
    """One column of a results table: a method and feature set, with or without the CRF.

    Parameters
    ----------
    name : str
        Column name in the tables and ``metrics.json``.
    features : str or list of str
        A feature set or raw kinds: for S-HMP those of
        :func:`shmp.core.features.resolve_features`; for the SRF those of
        :func:`shmp.srf.features.resolve_srf_kinds` (kinds of section 3.3;
        its ``"all"`` and ``"chapter3"`` are depth, normal, curvature and sicv);
        for the CNN those of :func:`shmp.cnn.inputs.resolve_kinds` (``"depth"``,
        ``"depth+snorm"``, ``"depth+snorm+pcurv"``, ``"all"``: the rows of
        Table 3.5, or a list of kinds).
    crf : bool
        Label with the CRF (else the arg-max of the SVM); S-HMP only.
    method : {"shmp", "srf", "cnn"}
        S-HMP, the structured random forest of thesis section 3.4 or the
        affordance CNN of section 3.5 (:data:`METHODS`).

    Raises
    ------
    ConfigError
        On an unknown method, feature set or kind, or a CRF asked of the SRF or the CNN.
    """

    name: str
    features: object = "all"
    crf: bool = False
    method: str = "shmp"

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(f"a model's name must be a non-empty string, got {self.name!r}")
        if self.method not in METHODS:
            raise ConfigError(f"model {self.name!r}: option 'method' must be one of {list(METHODS)}, "
                              f"got {self.method!r}")
        if self.method in FRAME_METHODS and self.crf:
            raise ConfigError(f"model {self.name!r}: option 'crf': the {self.method.upper()} (method "
                              f"{self.method!r}) has no CRF")
        try:
            self.kinds()
        except ConfigError as e:
            raise ConfigError(f"model {self.name!r}: option 'features': {e}") from None

    def kinds(self) -> tuple[str, ...]:
        """The raw feature kinds the model reads, as its method resolves ``features``."""
        if self.method == "srf":
            return tuple(resolve_srf_kinds(self.features))
        if self.method in ("cnn", "cnn-material"):
            return tuple(resolve_cnn_kinds(self.features))
        return tuple(resolve_features(self.features))


@dataclass(frozen=True)
class SizePreset:
    """An experiment's preset: how big every stage runs (``PRESET=`` of the Make targets).

    A preset names a synthetic dataset size (``shmp generate --preset``) and
    fixes, for the experiments on it, the HMP architecture, the number of
    superpixels and the frames used on each side.

    Attributes
    ----------
    name : str
        ``tiny``, ``demo`` or ``thesis``; also the synthetic dataset of that size.
    architecture : str
        Named HMP architecture of :class:`~shmp.hmp.HMPEncoder` (``tiny``,
        ``demo``, ``thesis``: the preset's own name).
    n_segments : int
        Superpixels of a frame of ``segment_reference`` size (the thesis:
        about 300 for 640x480); frames of other sizes get superpixels of the
        same size in pixels.
    train_per_tool, test_per_tool : int or None
        At most this many frames per tool on each side (evenly spread).
    dict_frames : int
        Frames sampled for dictionary learning.
    segment_reference : tuple (H, W)
        The frame size ``n_segments`` refers to: the preset's synthetic
        frame size.
    """

    name: str
    architecture: str
    n_segments: int
    train_per_tool: int | None
    test_per_tool: int | None
    dict_frames: int
    segment_reference: tuple = (480, 640)

    def model_params(self) -> dict:
        """The :class:`~shmp.model.SHMP` parameters of segmentation and coding at this size.

        One worker per model (``n_jobs=1``): the experiments spread frames
        over processes instead.
        """
        return {"hmp_preset": self.architecture, "n_segments": self.n_segments, "dict_frames": self.dict_frames,
                "segment_reference": tuple(self.segment_reference), "n_jobs": 1}

    def srf_params(self) -> dict:
        """The :class:`~shmp.srf.SRFDetector` parameters of the SRF models at this size.

        The thesis's forest at every size (section 3.4: K = 8 trees, D_t =
        64, N = 16, |L| = 10); its training patches are bounded by the
        detector's ``patches_per_frame`` and ``max_patches``. One thread per
        model, as :meth:`model_params`.
        """
        return {"n_trees": 8, "max_depth": 64, "patch_size": 16, "n_labels": 10, "n_jobs": 1}

    def cnn_params(self) -> dict:
        """The :class:`~shmp.cnn.CNNDetector` parameters of the CNN models at this size.

        ``thesis`` and ``demo`` train the network of Table 3.1 (widths 64,
        128, 256) on batches of 8 crops of 96 pixels at the working
        resolution; ``thesis`` for 12000 steps (the full schedule: hours on 2
        CPU cores, minutes on a GPU), ``demo`` for 2000 (a step of a 640 x 480
        frame's crops costs about 1 s on 2 CPU cores, 1.8 s with the cores
        shared, so a model trains in 35 to 60 minutes). ``tiny`` is a small
        network of a few dozen steps on small crops, on the CPU (the tests). The runner adds ``features``, ``random_state`` and
        ``synthetic_tools`` (the split's training tools, so that the frames
        rendered during training never show a test tool).
        """
        return dict(_CNN_PARAMS[self.name])

    def cnn_finetune_params(self) -> dict:
        """What changes from :meth:`cnn_params` when a trained CNN is fine-tuned on a few real frames.

        The real-data benchmark (:mod:`shmp.experiments.real.cnn`) fine-tunes
        a network trained on synthetic frames only: fewer steps at a third of
        the learning rate, half the crops from the real frames (with their
        augmented copies) and half synthetic, so the network keeps what the
        synthetic variety taught it.
        """
        return dict(_CNN_FINETUNE_PARAMS[self.name])


#: :meth:`SizePreset.cnn_finetune_params` of each preset.
_CNN_FINETUNE_PARAMS = {
    "tiny": {"n_steps": 6, "learning_rate": 3e-4, "synthetic_fraction": 0.5},
    "demo": {"n_steps": 600, "learning_rate": 3e-4, "synthetic_fraction": 0.5},
    "thesis": {"n_steps": 2000, "learning_rate": 3e-4, "synthetic_fraction": 0.5},
}

#: :meth:`SizePreset.cnn_params` of each preset.
_CNN_PARAMS = {
    "tiny": {"widths": (8, 16, 32), "n_steps": 24, "batch_size": 4, "crop_size": 48, "stat_frames": 2,
             "eval_every": 0, "checkpoint_every": 0, "device": "cpu"},
    "demo": {"widths": (64, 128, 256), "n_steps": 2000, "batch_size": 8, "crop_size": 96, "stat_frames": 16,
             "eval_every": 0, "checkpoint_every": 0, "device": "auto"},
    "thesis": {"widths": (64, 128, 256), "n_steps": 12000, "batch_size": 8, "crop_size": 96, "stat_frames": 64,
               "eval_every": 0, "checkpoint_every": 0, "device": "auto"},
}

#: The presets, by name.
SIZE_PRESETS = {
    "tiny": SizePreset("tiny", "tiny", 60, None, None, 40, (120, 160)),
    "demo": SizePreset("demo", "demo", 300, None, None, 60),
    "thesis": SizePreset("thesis", "thesis", 300, None, None, 400),
}


def get_size_preset(preset) -> SizePreset:
    """A :class:`SizePreset` from its name (or itself); ConfigError for an unknown name."""
    if isinstance(preset, SizePreset):
        return preset
    try:
        return SIZE_PRESETS[preset]
    except (KeyError, TypeError):
        raise ConfigError(f"unknown preset {preset!r}; use one of {sorted(SIZE_PRESETS)}") from None


@dataclass(frozen=True)
class ExperimentConfig:
    """Settings x models of one experiment, and what its report shows.

    Parameters
    ----------
    name : str
        The experiment's name (its output folder under ``experiments/runs/``).
    settings : dict
        ``setting -> [split, ...]``: e.g. ``{"known": ["fold:1", ...]}``;
        a split is anything :meth:`shmp.io.UMDDataset.split` takes, or
        ``clutter`` (train on the tools, score the clutter scenes;
        :func:`shmp.experiments.plan.split_sides`).
    models : tuple of ModelSpec
        The columns of the tables, distinct names.
    description : str
    tables : tuple of str
        Kinds from :data:`TABLE_KINDS`.
    protocol : str
        Evaluation protocol (:data:`shmp.evaluation.PROTOCOLS`).
    dictionaries : str or dict
        A mode from :data:`DICTIONARY_MODES`, or ``{setting: mode}``
        (settings not named: ``per-split``); S-HMP only (the SRF and the
        CNN learn no dictionaries: they train on the split's training frames).
    overlays : int
        Example overlays per setting in the report.
    reference : str or None
        The thesis table the experiment reproduces (``table22``, ``table33``,
        ``table34``, ``table35``, ``table41``; :data:`shmp.experiments.thesis.REFERENCES`):
        the report prints its values beside ours.
    no_affordance : bool
        Also score the "no affordance" row of Table 4.1 (section 4.4):
        :class:`~shmp.evaluation.Evaluation`'s ``no_affordance``.

    Raises
    ------
    ConfigError
        On any invalid option, named in the message. Every option is checked
        here, once; :func:`load_config` adds the file's name.
    """

    name: str
    settings: dict
    models: tuple
    description: str = ""
    tables: tuple = ("accuracy",)
    protocol: str = "authors"
    dictionaries: object = "per-split"  # or {setting: mode}
    overlays: int = 4
    reference: str | None = None
    no_affordance: bool = False

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(f"option 'name' must be a non-empty string, got {self.name!r}")
        if not self.settings:
            raise ConfigError(f"experiment {self.name!r} has no settings")
        if not isinstance(self.settings, dict) or not all(isinstance(v, (list, tuple)) and v
                                                          for v in self.settings.values()):
            raise ConfigError(f"option 'settings' must map each setting to a non-empty list of splits, "
                              f"got {self.settings!r}")
        if not self.models:
            raise ConfigError(f"experiment {self.name!r} has no models")
        names = [m.name for m in self.models]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ConfigError(f"option 'models': names must be distinct, {dup} repeated")
        bad = [t for t in self.tables if t not in TABLE_KINDS]
        if bad:
            raise ConfigError(f"option 'tables': unknown table kind(s) {bad}; use {list(TABLE_KINDS)}")
        modes = self.dictionaries.values() if isinstance(self.dictionaries, dict) else [self.dictionaries]
        if any(m not in DICTIONARY_MODES for m in modes):
            raise ConfigError(f"option 'dictionaries' must be 'per-split' or 'two-groups' (or a dict of them per "
                              f"setting), got {self.dictionaries!r}")
        try:
            get_protocol(self.protocol)
        except ConfigError as e:
            raise ConfigError(f"option 'protocol': {e}") from None
        if isinstance(self.overlays, bool) or not isinstance(self.overlays, Integral) or self.overlays < 0:
            raise ConfigError(f"option 'overlays' must be a non-negative integer, got {self.overlays!r}")
        if self.reference is not None and self.reference not in REFERENCES:
            raise ConfigError(f"option 'reference' must be one of {sorted(REFERENCES)} (a thesis table), "
                              f"got {self.reference!r}")

    def coded_kinds(self) -> list[str]:
        """The raw kinds an experiment's encoder codes: those of chapter 2
        (:data:`shmp.core.features.CHAPTER2_KINDS`, shared by every chapter-2
        experiment's cache) and any other a model needs (e.g. ``sicv``)."""
        kinds = list(CHAPTER2_KINDS)
        for m in self.models:
            if m.method == "shmp":  # the SRF and the CNN read the frames, not the HMP codes
                kinds += [k for k in m.kinds() if k not in kinds]
        return [k for k in RAW_FEATURE_KINDS if k in kinds]

    def dictionaries_for(self, setting: str) -> str:
        """How the dictionaries of ``setting`` are learned (a mode of :data:`DICTIONARY_MODES`)."""
        if isinstance(self.dictionaries, dict):
            return self.dictionaries.get(setting, "per-split")
        return self.dictionaries

    @classmethod
    def from_dict(cls, d: dict) -> ExperimentConfig:
        """A config from its JSON form; ConfigError on an unknown, missing or mistyped option."""
        if not isinstance(d, dict):
            raise ConfigError(f"an experiment config is a JSON object, got {type(d).__name__}")
        unknown = sorted(set(d) - set(_CONFIG_KEYS))
        if unknown:
            raise ConfigError(f"unknown option(s) {unknown}; known: {list(_CONFIG_KEYS)}")
        try:
            models = []
            for m in d["models"]:
                extra = sorted(set(m) - set(_MODEL_KEYS))
                if extra:
                    raise ConfigError(f"option 'models': unknown key(s) {extra}; known: {list(_MODEL_KEYS)}")
                models.append(ModelSpec(m["name"], m.get("features", "all"), bool(m.get("crf", False)),
                                        m.get("method", "shmp")))
            return cls(name=d["name"], settings={k: list(v) for k, v in d["settings"].items()}, models=tuple(models),
                       description=d.get("description", ""), tables=tuple(d.get("tables", ("accuracy",))),
                       protocol=d.get("protocol", "authors"), dictionaries=d.get("dictionaries", "per-split"),
                       overlays=int(d.get("overlays", 4)), reference=d.get("reference"),
                       no_affordance=bool(d.get("no_affordance", False)))
        except (KeyError, TypeError, AttributeError) as e:
            raise ConfigError(f"experiment config is missing or mistypes {e}") from None


def load_config(path_or_name) -> ExperimentConfig:
    """An experiment config from a JSON path or the name of a shipped config (``shmp/resources/experiments/``).

    Raises
    ------
    DataError
        If the file is missing or not JSON.
    ConfigError
        If an option is invalid; the message starts with the file's path.
    """
    p = Path(path_or_name)
    if not p.suffix:
        p = EXPERIMENTS / f"{path_or_name}.json"
    try:
        d = json.loads(p.read_text())
    except FileNotFoundError:
        raise DataError(p, "experiment config not found") from None
    except ValueError as e:
        raise DataError(p, f"not valid JSON: {e}") from None
    try:
        return ExperimentConfig.from_dict(d)
    except ConfigError as e:
        raise ConfigError(f"{p}: {e}") from None
