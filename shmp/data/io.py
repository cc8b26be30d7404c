"""Reading and writing one frame in the UMD on-disk format.

Files of a frame ``<stem>`` (``<tool>_<frame:08d>``):

* ``<stem>_rgb.jpg``: colour, 8-bit JPEG.
* ``<stem>_depth.png``: single-channel uint16 PNG, millimetres, 0 = missing.
* ``<stem>_label.mat``: MAT v5, variable ``gt_label``, uint8 HxW, ids 0..7.
* ``<stem>_label_rank.mat``: MAT v5, variable ``gt_label``, uint8 HxWx7.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import cv2
import numpy as np
import scipy.io

from shmp.data.frame import Frame, FrameId, Intrinsics, category_of, split_stem  # category_of: re-exported
from shmp.data.labels import N_AFFORDANCES, N_CLASSES
from shmp.errors import ConfigError, FrameError

__all__ = [
    "read_rgb",
    "read_depth",
    "read_label_mat",
    "read_frame",
    "write_frame",
    "frame_paths",
    "atomic_write_bytes",
    "category_of",
]

SUFFIXES = {
    "rgb": "_rgb.jpg",
    "depth": "_depth.png",
    "label": "_label.mat",
    "rank": "_label_rank.mat",
}


def frame_paths(folder, stem: str) -> dict:
    """The four file paths of frame ``stem`` inside ``folder``."""
    folder = Path(folder)
    return {k: folder / f"{stem}{s}" for k, s in SUFFIXES.items()}


def _read_bytes(path: Path) -> np.ndarray:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise FrameError(path, "file not found") from None
    except OSError as e:
        raise FrameError(path, f"cannot read: {e.strerror}") from None
    if not data:
        raise FrameError(path, "file is empty")
    return np.frombuffer(data, np.uint8)


def read_rgb(path) -> np.ndarray:
    """Read an 8-bit colour image as uint8 HxWx3 RGB."""
    path = Path(path)
    buf = _read_bytes(path)
    if path.suffix.lower() in (".jpg", ".jpeg") and not (buf[-2:] == [0xFF, 0xD9]).all():
        # libjpeg fills a truncated stream with grey and only warns
        raise FrameError(path, "truncated JPEG (no end-of-image marker)")
    img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FrameError(path, "corrupt or unsupported image file")
    if img.dtype != np.uint8:
        raise FrameError(path, f"RGB image must be 8-bit, got {img.dtype}")
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    elif img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    elif img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    else:
        raise FrameError(path, f"RGB image has {img.shape[2]} channels")
    return np.ascontiguousarray(img)


def read_depth(path) -> np.ndarray:
    """Read a UMD depth PNG (uint16 mm, 0 missing) as float32 metres, NaN missing."""
    path = Path(path)
    buf = _read_bytes(path)
    img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FrameError(path, "corrupt or truncated PNG")
    if img.ndim != 2:
        raise FrameError(path, f"depth PNG must be single-channel, got {img.shape[2]} channels")
    if img.dtype != np.uint16:
        raise FrameError(path, f"depth PNG must be 16-bit (millimetres), got {img.dtype}")
    depth = img.astype(np.float32) * np.float32(0.001)
    depth[img == 0] = np.nan
    return depth


def read_label_mat(path, shape=None, ranks: bool = False) -> np.ndarray:
    """Read ``gt_label`` from a label or rank ``.mat`` file.

    Parameters
    ----------
    path : path-like
    shape : (H, W) or None
        Expected image size; a mismatch raises :class:`FrameError`.
    ranks : bool
        True for ``*_label_rank.mat`` (HxWx7), False for ``*_label.mat`` (HxW).
    """
    path = Path(path)
    _read_bytes(path)  # existence / emptiness with a clear message
    try:
        mat = scipy.io.loadmat(str(path), variable_names=["gt_label"])
    except Exception as e:  # scipy raises a zoo of types on corrupt input
        raise FrameError(path, f"corrupt or unreadable .mat file ({type(e).__name__}: {e})") from None
    if "gt_label" not in mat:
        raise FrameError(path, ".mat file has no variable 'gt_label'")
    a = np.asarray(mat["gt_label"])
    if not np.issubdtype(a.dtype, np.number) or a.dtype.kind == "c":
        raise FrameError(path, f"gt_label must be numeric, got {a.dtype}")
    want_nd = 3 if ranks else 2
    if a.ndim != want_nd or (ranks and a.shape[2] != N_AFFORDANCES):
        want = "HxWx7" if ranks else "HxW"
        raise FrameError(path, f"gt_label must be {want}, got shape {a.shape}")
    if shape is not None and a.shape[:2] != tuple(shape):
        raise FrameError(path, f"gt_label is {a.shape[1]}x{a.shape[0]} but the RGB-D frame is {shape[1]}x{shape[0]}")
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise FrameError(path, "gt_label has NaN or inf values")
    if a.size and (a.min() < 0 or (not ranks and a.max() >= N_CLASSES) or (ranks and a.max() > 255)):
        hi = 255 if ranks else N_CLASSES - 1
        raise FrameError(path, f"gt_label values outside 0..{hi} (min {a.min()}, max {a.max()})")
    if a.dtype.kind == "f" and np.any(a != np.round(a)):
        raise FrameError(path, "gt_label has non-integer values")
    return np.ascontiguousarray(a.astype(np.uint8))


def read_frame(rgb_path, depth_path=None, label_path=None, rank_path=None, *,
               intrinsics: Intrinsics | None = None, tool=None, frame=None,
               load_labels: bool = True) -> Frame:
    """Read one frame from its files.

    Parameters
    ----------
    rgb_path : path-like
        ``<stem>_rgb.jpg``. The partner files default to the same stem.
    depth_path, label_path, rank_path : path-like or None
        Explicit partner paths. Missing label/rank files are allowed (no
        ground truth); a missing depth file is an error.
    intrinsics : Intrinsics or None
        Default: :meth:`Intrinsics.primesense` for the frame's size.
    tool, frame : str, int or None
        Identity; parsed from the file name when omitted.
    load_labels : bool
        Read ``label.mat`` / ``label_rank.mat`` when they exist.

    Raises
    ------
    FrameError
        Naming the file and the problem.
    """
    rgb_path = Path(rgb_path)
    name = rgb_path.name
    stem = name[: -len("_rgb.jpg")] if name.endswith("_rgb.jpg") else rgb_path.stem
    defaults = frame_paths(rgb_path.parent, stem)
    depth_path = Path(depth_path) if depth_path is not None else defaults["depth"]
    label_path = Path(label_path) if label_path is not None else defaults["label"]
    rank_path = Path(rank_path) if rank_path is not None else defaults["rank"]
    if not depth_path.exists():
        raise FrameError(rgb_path, f"partner depth file missing: {depth_path.name}")
    if tool is None or frame is None:
        t, f = split_stem(stem)
        tool = t if tool is None else tool
        frame = f if frame is None else frame
    rgb = read_rgb(rgb_path)
    depth = read_depth(depth_path)
    if rgb.shape[:2] != depth.shape:
        raise FrameError(depth_path, f"depth is {depth.shape[1]}x{depth.shape[0]} but RGB {rgb_path.name} is {rgb.shape[1]}x{rgb.shape[0]}")
    labels = ranks = None
    if load_labels and label_path.exists():
        labels = read_label_mat(label_path, depth.shape)
    if load_labels and rank_path.exists():
        ranks = read_label_mat(rank_path, depth.shape, ranks=True)
    if intrinsics is None:
        intrinsics = Intrinsics.primesense(depth.shape[1], depth.shape[0])
    fid = FrameId(tool, int(frame), {"rgb": rgb_path, "depth": depth_path, "label": label_path, "rank": rank_path})
    return Frame(rgb, depth, intrinsics, labels, ranks, fid)


_UMASK = os.umask(0)
os.umask(_UMASK)


def atomic_write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


#: The 116-byte descriptive text of our MAT v5 headers. scipy writes the
#: current time there; a fixed text makes the same labels give the same bytes.
_MAT_HEADER = b"MATLAB 5.0 MAT-file, written by shmp".ljust(116, b" ")


def _mat_bytes(array: np.ndarray) -> bytes:
    """MAT v5 bytes of ``{"gt_label": array}`` with a fixed header text."""
    import io

    bio = io.BytesIO()
    scipy.io.savemat(bio, {"gt_label": array}, format="5", do_compression=True)
    data = bio.getvalue()
    return _MAT_HEADER + data[116:]


def write_frame(frame: Frame, folder, stem: str | None = None, jpeg_quality: int = 90) -> dict:
    """Write a frame's files in the UMD format into ``folder``.

    Depth is rounded to whole millimetres (NaN -> 0); labels and ranks are
    written only when present. Each file is written atomically.

    Returns
    -------
    dict
        The written paths by kind.
    """
    frame.validate()
    if stem is None:
        if frame.id is None:
            raise ConfigError("write_frame needs a stem or a frame with an id")
        stem = frame.id.stem
    paths = frame_paths(folder, stem)
    ok, jpg = cv2.imencode(".jpg", cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    if not ok:
        raise FrameError(paths["rgb"], "JPEG encoding failed")
    mm = np.where(np.isfinite(frame.depth), np.rint(frame.depth * 1000.0), 0)
    if mm.max(initial=0) > 65535:
        raise FrameError(paths["depth"], "depth beyond 65.535 m cannot be stored as uint16 mm")
    ok, png = cv2.imencode(".png", mm.astype(np.uint16))
    if not ok:
        raise FrameError(paths["depth"], "PNG encoding failed")
    atomic_write_bytes(paths["rgb"], jpg.tobytes())
    atomic_write_bytes(paths["depth"], png.tobytes())
    out = {"rgb": paths["rgb"], "depth": paths["depth"]}
    if frame.labels is not None:
        atomic_write_bytes(paths["label"], _mat_bytes(frame.labels))
        out["label"] = paths["label"]
    if frame.ranks is not None:
        atomic_write_bytes(paths["rank"], _mat_bytes(frame.ranks))
        out["rank"] = paths["rank"]
    return out
