"""The options of the real-data benchmark: modes, methods and one run's settings.

:class:`RealSettings` holds what :func:`shmp.experiments.real.run_real` was
asked, checked once, with what follows from it (the size preset, the model
parameters, the names of the scored models).
"""

from __future__ import annotations

import dataclasses

from shmp.cnn import CNNDetector, CNNMaterialDetector
from shmp.core.errors import ShmpError
from shmp.experiments.config import SizePreset, get_size_preset

__all__ = ["CNN_HEADLINE_MODES", "CNN_METHODS", "CNN_NAME", "CNN_ROI_NAME", "DEFAULT_MODES", "DEFAULT_VIEWS", "HEADLINE_MODE", "MATERIAL_NAME",
           "MATERIAL_ROI_NAME", "METHODS", "MODES", "NESTED_MODES",
           "RECAL_MODES", "SRF_NAME", "RealSettings"]

#: The training sets, in the order they run when asked for (the last one run is pictured).
MODES = ("synthetic", "real", "both", "recal-nll", "recal", "both-recal", "optimistic", "nested")
#: The training sets run by default, per method. S-HMP: ``recal`` on the run's synthetic data (catalogue part
#: ranges), ``optimistic`` (part ranges from every real frame, the scored ones included) and ``nested`` (part
#: ranges from the fold's training frames: the headline).
DEFAULT_MODES = {"shmp": ("recal", "optimistic", "nested"), "srf": MODES[:5], "both": MODES[:5],
                 "cnn": ("synthetic", "both", "recal", "both-recal", "nested"),
                 "cnn-material": ("synthetic", "both", "recal", "both-recal", "nested")}
#: The S-HMP modes whose synthetic data is generated per fold, with part ranges computed by
#: :func:`shmp.synthetic.qa.parts.part_ranges_from_frames` from the fold's training frames (``"train"``) or from
#: every real frame (``"all"``); both refit the temperature on the fold's real training frames for F^w
#: (:mod:`shmp.experiments.real.nested`).
NESTED_MODES = {"nested": "train", "optimistic": "all"}
#: The mode of the report's headline when it was run: every fitted thing inside the fold.
HEADLINE_MODE = "nested"
#: The modes that refit the temperature on the fold's real training frames, by criterion: ``recal`` and
#: ``recal-nll`` that of the synthetic model, ``both-recal`` that of the model trained on both.
RECAL_MODES = {"recal": "fw", "recal-nll": "nll", "both-recal": "fw"}
#: Turntable views per synthetic tool of the data ``make real`` generates, per size preset (the others: the
#: preset's own). Nine views instead of the demo data's three raised real F^w (measured in the README).
DEFAULT_VIEWS = {"demo": 9}
#: Which methods are scored: S-HMP ("All", "All + CRF"), the SRF, S-HMP and the SRF ("both"), the CNN, or the
#: two-stream CNN with the material stream of thesis chapter 4 (``cnn-material``).
METHODS = ("shmp", "srf", "both", "cnn", "cnn-material")
#: The methods that train a network (rendering their own synthetic frames: no synthetic dataset needed).
CNN_METHODS = ("cnn", "cnn-material")
#: The name of the SRF's rows.
SRF_NAME = "SRF"
#: The name of the CNN's rows.
CNN_NAME = "CNN"
#: The name of the rows of the same CNN labelling only its region of interest (``roi="auto"``,
#: :func:`shmp.geometry.region_of_interest`; the rest background).
CNN_ROI_NAME = "CNN, ROI auto"
#: The names of the two-stream network's rows (``method="cnn-material"``), whole frame and region of interest.
MATERIAL_NAME, MATERIAL_ROI_NAME = "CNN + material", "CNN + material, ROI auto"
#: The modes of the report's headline of a CNN run, the first one run: ``nested`` (the network fine-tuned on the
#: fold's real training frames and on synthetic frames with part ranges from them, its temperature fitted on the
#: real ones), else ``both-recal`` (the same with the catalogue's part ranges). The base network saw no real frame.
#: Fixed before either was scored, not chosen by score.
CNN_HEADLINE_MODES = ("nested", "both-recal")


@dataclasses.dataclass(frozen=True)
class RealSettings:
    """The settings of one run of the benchmark (the parameters of :func:`~shmp.experiments.real.run_real`).

    Raises
    ------
    ShmpError
        On construction, for an unknown mode or method, or fewer than two folds.
    """

    synthetic: object
    real: object
    out: object
    preset: str
    folds: int
    modes: tuple
    real_weight: object
    augment: int
    n_jobs: int
    seed: int
    cache_dir: object
    progress: bool
    model_params: dict | None
    method: str
    align_domains: bool
    adapt_domains: bool
    cnn_base: object = None
    cnn_params: dict | None = None

    def __post_init__(self):
        bad_modes = [m for m in self.modes if m not in MODES]
        if bad_modes:
            raise ShmpError(f"unknown mode(s) {bad_modes}; choose from {MODES}")
        if int(self.folds) < 2:
            raise ShmpError(f"--folds must be at least 2, got {self.folds}")
        if self.method not in METHODS:
            raise ShmpError(f"unknown method {self.method!r}; choose from {METHODS}")
        if self.synthetic is None and not self.use_cnn:
            raise ShmpError(f"method {self.method!r} needs a synthetic dataset")
        nested = [m for m in self.modes if m in NESTED_MODES]
        if nested and self.use_srf:
            raise ShmpError(f"mode(s) {nested} draw each fold's synthetic data with its own part ranges: "
                            "method 'shmp' or 'cnn' only")
        if self.cnn_params and not self.use_cnn:
            raise ShmpError("CNN fine-tuning parameters are only used with method 'cnn' or 'cnn-material'")
        bad = sorted(set(self.cnn_params or {}) & {"features", "widths", "warm_start", "random_state", "part_ranges"})
        if bad:
            raise ShmpError(f"CNN fine-tuning parameter(s) {bad} are set by the benchmark itself")
        if self.cnn_base is not None and not self.use_cnn:
            raise ShmpError("a CNN base network is only used with method 'cnn' or 'cnn-material'")

    @property
    def use_shmp(self) -> bool:
        """Whether S-HMP ("All", "All + CRF") is trained and scored."""
        return self.method in ("shmp", "both")

    @property
    def use_srf(self) -> bool:
        """Whether the SRF is trained and scored."""
        return self.method in ("srf", "both")

    @property
    def use_cnn(self) -> bool:
        """Whether the affordance CNN (or the two-stream CNN with material cues) is trained and scored."""
        return self.method in CNN_METHODS

    @property
    def cnn_class(self):
        """The network's estimator: :class:`~shmp.cnn.CNNDetector`, or :class:`~shmp.cnn.CNNMaterialDetector`
        for ``cnn-material``."""
        return CNNMaterialDetector if self.method == "cnn-material" else CNNDetector

    @property
    def names(self) -> tuple:
        """The scored models, in the order of the results: "All", "All + CRF", then "SRF"; or "CNN" and
        "CNN, ROI auto" (the network on the whole frame, then on its region of interest); or those of the
        two-stream network, "CNN + material" and "CNN + material, ROI auto"."""
        if self.method == "cnn-material":
            return (MATERIAL_NAME, MATERIAL_ROI_NAME)
        if self.use_cnn:
            return (CNN_NAME, CNN_ROI_NAME)
        return (("All", "All + CRF") if self.use_shmp else ()) + ((SRF_NAME,) if self.use_srf else ())

    @property
    def size(self) -> SizePreset:
        """The size preset of every stage."""
        return get_size_preset(self.preset)

    @property
    def params(self) -> dict:
        """The :class:`~shmp.model.SHMP` parameters: the preset's, updated by ``model_params``."""
        return {**self.size.model_params(), **(self.model_params or {})}
