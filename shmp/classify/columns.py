"""The model's feature columns of each frame's superpixels, read frame by frame."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["FrameColumns", "frame_columns"]


class FrameColumns(Sequence):
    """Every superpixel's features of frame ``i`` (the model's columns, float32), read when indexed."""

    def __init__(self, features, columns):
        self.features, self.columns = features, columns

    def __len__(self):
        return len(self.features)

    def __getitem__(self, i):
        return frame_columns(self.features[i], self.columns)


def frame_columns(f, columns) -> np.ndarray:
    """The features ``f.X`` of every superpixel of one frame at ``columns``, as float32 (float64 kept)."""
    X = np.asarray(f.X)
    return np.take(X if X.dtype in (np.float32, np.float64) else X.astype(np.float32), columns, axis=1)
