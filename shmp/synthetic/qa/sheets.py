"""Contact sheets: judge the synthetic data at a glance.

:func:`contact_sheet` tiles RGB, depth and labels of one frame per category
of a dataset; :func:`comparison_sheet` puts generated frames beside the real
ones (full frames from ``samples_rgb/`` and labelled crops from
``real_sample/``); :func:`write_sheets` writes both into a dataset root
(``shmp generate`` does, after :func:`~shmp.synthetic.generate`).
The sheets read a written dataset: they consume the generator, never the
other way round.
"""

from __future__ import annotations

import glob
from pathlib import Path

import cv2
import numpy as np

from shmp.core.errors import DataError, FrameError
from shmp.core.labels import LABEL_NAMES, N_CLASSES
from shmp.io.frame import category_of, split_stem
from shmp.io.umd import atomic_write_bytes, read_frame
from shmp.resources import resource_path
from shmp.synthetic.qa.calibration import object_crop

__all__ = ["contact_sheet", "comparison_sheet", "write_sheets", "default_real_roots", "depth_image", "label_image"]

#: One BGR colour per label id (background black).
_PALETTE = np.array([(0, 0, 0), (0, 200, 255), (60, 220, 60), (200, 230, 40), (255, 160, 30), (200, 40, 90),
                     (230, 40, 230), (40, 40, 240)], np.uint8)[:N_CLASSES]


def depth_image(depth, lo: float = 0.5, hi: float = 1.5) -> np.ndarray:
    """Depth (m, NaN missing) as a BGR colour map; missing depth is black."""
    d = np.nan_to_num((np.asarray(depth) - lo) / (hi - lo), nan=0.0)
    img = cv2.applyColorMap((np.clip(d, 0, 1) * 255).astype(np.uint8), cv2.COLORMAP_JET)
    img[~np.isfinite(depth)] = 0
    return img


def label_image(labels) -> np.ndarray:
    """Label ids as BGR colours."""
    return _PALETTE[np.asarray(labels)]


def _triple(frame, h: int) -> np.ndarray:
    rgb = cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR)
    dep = depth_image(frame.depth)
    lab = label_image(frame.labels) if frame.labels is not None else np.zeros_like(rgb)
    w = int(round(h * frame.shape[1] / frame.shape[0]))
    cells = [cv2.resize(x, (w, h), interpolation=cv2.INTER_AREA if i == 0 else cv2.INTER_NEAREST)
             for i, x in enumerate((rgb, dep, lab))]
    return np.concatenate(cells, 1)


def _caption(img, text):
    cv2.putText(img, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def _legend(width):
    bar = np.full((22, width, 3), 255, np.uint8)
    x = 4
    for i, name in enumerate(LABEL_NAMES[1:], start=1):
        cv2.rectangle(bar, (x, 5), (x + 12, 17), tuple(int(c) for c in _PALETTE[i]), -1)
        cv2.putText(bar, name, (x + 15, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        x += 20 + 8 * len(name)
    cv2.putText(bar, "depth 0.5-1.5 m (black: missing)", (x + 10, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1,
                cv2.LINE_AA)
    return bar


def _write_png(img, out_png) -> Path:
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise DataError(out_png, "PNG encoding failed")
    atomic_write_bytes(out_png, buf.tobytes())
    return Path(out_png)


def _first_per_category(root: Path) -> dict:
    found = {}
    for p in sorted(glob.glob(str(root / "tools" / "*" / "*_rgb.jpg"))):
        cat = category_of(Path(p).parent.name)
        found.setdefault(cat, p)
    return found


def contact_sheet(root, out_png, height: int = 120, columns: int = 2) -> Path:
    """RGB, depth and labels of one frame per category of a UMD-layout dataset.

    Parameters
    ----------
    root : path-like
        Dataset root holding ``tools/<tool>/...``.
    out_png : path-like
    height : int
        Height of each tile (px).
    columns : int

    Returns
    -------
    pathlib.Path
        ``out_png``.

    Raises
    ------
    DataError
        When ``root`` has no frames.
    """
    root = Path(root)
    firsts = _first_per_category(root)
    if not firsts:
        raise DataError(root, "no frames under tools/ to put on a contact sheet")
    tiles = []
    for cat, p in sorted(firsts.items()):
        f = read_frame(p)
        tiles.append(_caption(_triple(f, height), Path(p).name[: -len("_rgb.jpg")]))
    w = max(t.shape[1] for t in tiles)
    tiles = [np.pad(t, ((0, 0), (0, w - t.shape[1]), (0, 0))) for t in tiles]
    while len(tiles) % columns:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.concatenate(tiles[i:i + columns], 1) for i in range(0, len(tiles), columns)]
    sheet = np.concatenate(rows, 0)
    return _write_png(np.concatenate([_legend(sheet.shape[1]), sheet], 0), out_png)


def default_real_roots() -> Path:
    """The folder of the bundled real data (``shmp/resources``: ``real_sample/`` and ``samples_rgb/``)."""
    return resource_path()


def comparison_sheet(root, real_root, out_png, size: int = 150) -> Path:
    """Generated frames beside real ones.

    Top: real full frames (``samples_rgb/``) and generated full frames of the
    same tools' categories. Below: for each real labelled crop
    (``real_sample/tools``), RGB/depth/labels of the real crop and of a
    generated frame of the same category cropped the same way.

    Parameters
    ----------
    root : path-like
        Generated dataset root.
    real_root : path-like
        A folder holding ``real_sample/`` and/or ``samples_rgb/`` (for
        example :func:`default_real_roots`), or a ``real_sample`` folder itself.
    out_png : path-like
    size : int
        Tile height (px).
    """
    root, real_root = Path(root), Path(real_root)
    crops_root = real_root if (real_root / "tools").is_dir() else real_root / "real_sample"
    full_root = real_root / "samples_rgb"
    firsts = _first_per_category(root)
    if not firsts:
        raise DataError(root, "no generated frames under tools/")
    blocks = []
    # full frames
    fulls = sorted(glob.glob(str(full_root / "*_rgb.jpg")))[:6] if full_root.is_dir() else []
    pairs = []
    for p in fulls:
        cat = category_of(split_stem(Path(p).name[: -len("_rgb.jpg")])[0])
        if cat in firsts:
            real = cv2.resize(cv2.imread(p), (240, 180), interpolation=cv2.INTER_AREA)
            gen = cv2.resize(cv2.cvtColor(read_frame(firsts[cat]).rgb, cv2.COLOR_RGB2BGR), (240, 180),
                             interpolation=cv2.INTER_AREA)
            pairs.append(np.concatenate([_caption(real, f"real {cat}"), _caption(gen, f"generated {cat}")], 1))
    if pairs:
        while len(pairs) % 2:
            pairs.append(np.zeros_like(pairs[0]))
        blocks += [np.concatenate(pairs[i:i + 2], 1) for i in range(0, len(pairs), 2)]
    # labelled crops
    crops = sorted(glob.glob(str(crops_root / "tools" / "*" / "*_rgb.jpg"))) if crops_root.is_dir() else []
    for p in crops:
        rf = read_frame(p)
        cat = rf.id.category
        if cat not in firsts:
            continue
        gf = read_frame(firsts[cat])
        try:
            gf = object_crop(gf)
        except FrameError:  # no labelled pixel to crop around
            continue
        row = np.concatenate([_caption(_triple(rf, size), f"real {rf.id.tool}"), np.full((size, 6, 3), 255, np.uint8),
                              _caption(_triple(gf, size), f"generated {gf.id.tool}")], 1)
        blocks.append(row)
    if not blocks:
        raise DataError(real_root, "no real frames found (expected real_sample/tools or samples_rgb)")
    w = max(b.shape[1] for b in blocks)
    blocks = [np.pad(b, ((0, 2), (0, w - b.shape[1]), (0, 0)), constant_values=255) for b in blocks]
    sheet = np.concatenate(blocks, 0)
    return _write_png(np.concatenate([_legend(sheet.shape[1]), sheet], 0), out_png)


def write_sheets(root, real_root=None) -> list[Path]:
    """Write ``contact_sheet.png`` and ``comparison.png`` into a dataset root.

    Parameters
    ----------
    root : path-like
        A written dataset (:func:`shmp.synthetic.generate`).
    real_root : path-like, optional
        The real frames to compare with; default :func:`default_real_roots`.

    Returns
    -------
    list of pathlib.Path
        The two sheets.
    """
    root = Path(root)
    real_root = default_real_roots() if real_root is None else real_root
    return [contact_sheet(root, root / "contact_sheet.png"),
            comparison_sheet(root, real_root, root / "comparison.png")]
