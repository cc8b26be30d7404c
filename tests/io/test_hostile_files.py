"""Frames and metadata that are read but make no sense (issue 28): refused per frame with a reason."""

from __future__ import annotations

import os

import cv2
import numpy as np
import pytest

from shmp.core.errors import DataError, FrameError
from shmp.io.splits import load_split
from shmp.io.umd import MIN_VALID_DEPTH, read_depth


def _png(path, mm):
    ok, buf = cv2.imencode(".png", mm.astype(np.uint16))
    assert ok
    path.write_bytes(buf.tobytes())
    return path


def test_depth_with_too_few_readings_or_saturated_is_refused(tmp_path):
    one = np.zeros((120, 160), np.uint16)
    one[60, 80] = 900  # one valid pixel in 19,200
    with pytest.raises(FrameError, match=r"one_depth\.png: depth has valid readings at 1 of 19200 pixels"):
        read_depth(_png(tmp_path / "one_depth.png", one))
    with pytest.raises(FrameError, match=r"sat_depth\.png: depth is saturated: every valid pixel is 65535"):
        read_depth(_png(tmp_path / "sat_depth.png", np.full((120, 160), 65535)))
    enough = np.zeros((120, 160), np.uint16)
    enough.flat[: int(np.ceil(MIN_VALID_DEPTH * enough.size))] = 700  # exactly the share a frame needs
    d = read_depth(_png(tmp_path / "ok_depth.png", enough))
    assert np.isfinite(d).sum() == int(np.ceil(MIN_VALID_DEPTH * enough.size))


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_a_split_file_that_is_a_fifo_is_refused(tmp_path):
    os.mkfifo(tmp_path / "category_split.txt")
    with pytest.raises(DataError, match=r"category_split\.txt: is a FIFO \(named pipe\), not a regular file"):
        load_split("category_split", root=tmp_path)
