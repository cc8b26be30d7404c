"""Data stage: the frame type, the UMD reader/writer, splits and the synthetic generator."""

from shmp.data.frame import Frame, FrameId, Intrinsics
from shmp.data.io import read_frame, write_frame
from shmp.data.labels import AFFORDANCES, LABEL_NAMES, N_AFFORDANCES, N_CLASSES

__all__ = [
    "Frame",
    "FrameId",
    "Intrinsics",
    "read_frame",
    "write_frame",
    "LABEL_NAMES",
    "AFFORDANCES",
    "N_CLASSES",
    "N_AFFORDANCES",
]
