"""Package data of shmp, found through :mod:`importlib.resources`.

- ``models/cnn.npz``: the shipped affordance CNN, the model ``shmp predict``
  uses without ``--model`` when PyTorch is installed (``shmp[cnn]``);
- ``models/shmp.npz``: the shipped S-HMP model, the default without PyTorch;
- ``umd_meta/``: the UMD dataset's split files and tool metadata;
- ``real_sample/``: 47 real labelled UMD frames (one per ``category_split``
  training tool, cropped around the tool), in the UMD layout;
- ``samples_rgb/``: whole real RGB frames, for the synthetic data's contact sheets;
- ``experiments/``: the experiment configs of the Make targets.
"""

from importlib import resources
from pathlib import Path

__all__ = ["resource_path", "CNN_MODEL", "CNN_CAPTURE_MODEL", "SHMP_MODEL", "UMD_META", "REAL_SAMPLE", "SAMPLES_RGB", "EXPERIMENTS"]


def resource_path(*parts: str) -> Path:
    """The path of a file or folder of shmp's package data (installed as plain files)."""
    return Path(str(resources.files(__name__).joinpath(*parts)))


CNN_MODEL = resource_path("models", "cnn.npz")
#: The shipped CNN's recipe with half its fine-tuning's synthetic frames under other capture conditions (cloth
#: supports, close-range and other-lab sensors; ``make default-cnn-capture``): for scenes unlike the UMD captures.
CNN_CAPTURE_MODEL = resource_path("models", "cnn-capture.npz")
SHMP_MODEL = resource_path("models", "shmp.npz")
UMD_META = resource_path("umd_meta")
REAL_SAMPLE = resource_path("real_sample")
SAMPLES_RGB = resource_path("samples_rgb")
EXPERIMENTS = resource_path("experiments")
