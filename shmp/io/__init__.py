"""Reading and writing: RGB-D frames and datasets in the UMD layout, and the model-file format.

- :mod:`shmp.io.frame`: :class:`Frame` (RGB, depth in metres, labels,
  ranks), :class:`FrameId` (tool, :func:`category_of`, frame number) and
  :class:`Intrinsics` (0-based principal point);
- :mod:`shmp.io.umd`: one frame's files (JPEG, uint16 PNG, MAT v5), read
  and written, and atomic writes;
- :mod:`shmp.io.splits`: the official splits (``category_split``,
  ``novel_split``, ``fold:K``, ``all``) and tool metadata;
- :mod:`shmp.io.dataset`: :class:`UMDDataset`, a dataset folder listed
  lazily and read one frame at a time;
- :mod:`shmp.io.multi`: :class:`MultiDataset`, the frames of several
  datasets in one sequence (one split by tool name, a weight per dataset,
  augmented copies);
- :mod:`shmp.io.augment`: rotations, flips, scale and colour jitter of a
  frame with labels, depth and intrinsics kept consistent
  (:class:`Augmentation`);
- :mod:`shmp.io.inspect`: statistics of a dataset (``shmp inspect``);
- :mod:`shmp.io.discover`: RGB-D inputs of ``shmp predict`` in plain folders;
- :mod:`shmp.io.modelfile`: the no-pickle model file (arrays plus JSON, hash
  checked), whatever the method.

The label table (re-exported here) lives in :mod:`shmp.core.labels`; the
synthetic dataset (``shmp generate``) in :mod:`shmp.synthetic`, a layer above.
"""

from shmp.core.labels import AFFORDANCES, LABEL_NAMES, N_AFFORDANCES, N_CLASSES
from shmp.io.augment import Augmentation
from shmp.io.dataset import FrameRecord, UMDDataset, data_manifest
from shmp.io.frame import Frame, FrameId, Intrinsics, category_of
from shmp.io.multi import MultiDataset
from shmp.io.splits import SPLIT_NAMES, Split, categories, category_affordances, load_split, tool_names
from shmp.io.umd import read_frame, write_frame

__all__ = [
    "Frame",
    "FrameId",
    "Intrinsics",
    "category_of",
    "read_frame",
    "write_frame",
    "UMDDataset",
    "FrameRecord",
    "MultiDataset",
    "Augmentation",
    "Split",
    "SPLIT_NAMES",
    "load_split",
    "tool_names",
    "categories",
    "category_affordances",
    "LABEL_NAMES",
    "AFFORDANCES",
    "N_CLASSES",
    "N_AFFORDANCES",
]
