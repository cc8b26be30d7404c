"""Shared fixtures: the tiny synthetic dataset, generated once per session."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import pytest

from shmp import resources

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
REAL_SAMPLE = Path(os.environ.get("SHMP_REAL_SAMPLE", resources.REAL_SAMPLE))


@pytest.fixture(scope="session")
def real_sample_dir() -> Path:
    if not REAL_SAMPLE.exists():
        pytest.skip(f"real samples not found at {REAL_SAMPLE} (set SHMP_REAL_SAMPLE)")
    return REAL_SAMPLE


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory) -> Path:
    """Root of the ``tiny`` synthetic preset (seed 0), shared by all tests."""
    from shmp.synthetic import generate

    out = tmp_path_factory.mktemp("tiny") / "tiny"
    generate("tiny", out, seed=0, progress=False)
    return out


@pytest.fixture(scope="session")
def tiny_extended_dataset(tmp_path_factory) -> Path:
    """Root of the ``tiny`` preset with the chapter-4 data (``shmp generate --extended``: materials, non-tool
    objects, the material-aware sensor; seed 0), shared by all tests."""
    from shmp.synthetic import data_options, generate

    out = tmp_path_factory.mktemp("tinyx") / "tinyx"
    generate("tiny", out, seed=0, progress=False, options=data_options(extended=True))
    return out


@pytest.fixture(scope="session")
def model_file(tiny_dataset, tmp_path_factory) -> Path:
    """A small All + CRF model file trained by ``shmp train`` on the tiny preset (read only)."""
    from shmp.cli import main

    out = tmp_path_factory.mktemp("model") / "tiny.npz"
    rc = main(["train", "--data", str(tiny_dataset), "--split", "category_split", "--out", str(out),
               "--preset", "tiny", "--n-segments", "60", "--max-frames-per-tool", "1", "--crf-weight", "0.1",
               "--quiet"])
    assert rc == 0 and out.exists()
    return out


def _whole_synthetic_frame(tool: str, view: int):
    """A synthetic 640x480 frame of ``tool`` (view ``view`` of 300) and the scene part id of each pixel
    (:data:`shmp.synthetic.render.SCENE_PARTS` first, then the tool's parts; -1 nothing)."""
    from shmp.synthetic.generator import render_tool_frame

    return render_tool_frame(tool, view, 300, 0, (640, 480), return_parts=True)


@pytest.fixture(scope="session")
def whole_synthetic_frame():
    """:func:`_whole_synthetic_frame`: ``(frame, part ids)`` of a tool on its board, table and wall behind."""
    return _whole_synthetic_frame


def _tree_digest(root) -> str:
    """SHA-256 of every file's relative path and bytes under ``root``, in sorted order."""
    h = hashlib.sha256()
    for p in sorted(Path(root).rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()


@pytest.fixture
def tree_digest():
    """A function: the digest of a folder's files (paths and bytes), to compare generated datasets."""
    return _tree_digest
