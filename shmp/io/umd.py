"""Reading and writing one frame in the UMD on-disk format.

Files of a frame ``<stem>`` (``<tool>_<frame:08d>``):

* ``<stem>_rgb.jpg``: colour, 8-bit JPEG.
* ``<stem>_depth.png``: single-channel uint16 PNG, millimetres, 0 = missing.
* ``<stem>_label.mat``: MAT v5, variable ``gt_label``, uint8 HxW, ids 0..7.
* ``<stem>_label_rank.mat``: MAT v5, variable ``gt_label``, uint8 HxWx7.
* ``<stem>_material.png`` (optional; not in the UMD dataset): single-channel
  uint8 PNG of material ids 0..9 (:data:`shmp.core.labels.MATERIAL_NAMES`,
  0 = none), the per-pixel material labels of the extended dataset of thesis
  section 4.4.1. A PNG rather than a key in ``label.mat``, so that the UMD
  label files stay as they are and readers that know nothing of materials
  never see it; a frame without one has no material labels.

Reading refuses, with a :class:`~shmp.core.errors.FrameError` naming the file:
an empty, missing or unreadable file; a path that is not a regular file (a
FIFO, device or socket, refused by ``fstat`` without blocking); a file larger
than :func:`file_byte_limit` allows for the pixel limit (refused before it is
read); an image that is neither JPEG nor PNG;
an image whose header declares more than :func:`max_pixels` pixels (checked
from the header, before anything is decoded); a JPEG cut short (no
end-of-image marker, or a stream that the decoder reports as ending early
even when ``FF D9`` was appended); a depth PNG that is not 16-bit
single-channel, holds valid readings at under :data:`MIN_VALID_DEPTH` of its
pixels (none: all zero) or only the format's maximum (65535 mm); a material PNG that
is not 8-bit single-channel, of another size than the frame, or with ids above 9; label files of the
wrong shape, type or values, or whose ``gt_label`` is not a numeric array (a
cell or struct, whose nested arrays are never inflated). Writing goes through :func:`atomic_write_bytes`.
"""

from __future__ import annotations

import hashlib
import io
import os
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np
import scipy.io

from shmp.core.errors import ConfigError, DataError, FrameError
from shmp.core.files import PART_SUFFIX, check_write_target, part_prefix, read_limited
from shmp.core.labels import MATERIAL_NAMES, N_AFFORDANCES, N_CLASSES, N_MATERIAL_CLASSES
from shmp.core.options import MAX_PIXELS_ENV, max_pixels_from_env
from shmp.io.frame import Frame, FrameId, Intrinsics, category_of, split_stem  # category_of: re-exported

__all__ = [
    "read_rgb",
    "read_depth",
    "read_label_mat",
    "read_material_png",
    "read_frame",
    "write_frame",
    "frame_paths",
    "atomic_write_bytes",
    "PART_SUFFIX",
    "category_of",
    "image_size",
    "max_pixels",
    "DEFAULT_MAX_PIXELS",
    "MIN_VALID_DEPTH",
    "file_byte_limit",
    "MAX_PIXELS_ENV",
]

SUFFIXES = {
    "rgb": "_rgb.jpg",
    "depth": "_depth.png",
    "label": "_label.mat",
    "rank": "_label_rank.mat",
    "material": "_material.png",
}

#: The least share of a depth image's pixels that must hold a reading (1%); fewer is refused.
MIN_VALID_DEPTH = 0.01
#: Default limit on the pixels of one image (20 megapixels: a 4K RGB-D frame is 8.3).
DEFAULT_MAX_PIXELS = 20_000_000
#: Environment variable that overrides :data:`DEFAULT_MAX_PIXELS` (``shmp ... --max-pixels`` sets it).


def max_pixels() -> int:
    """The pixel limit per image: ``$SHMP_MAX_PIXELS`` when set, else :data:`DEFAULT_MAX_PIXELS`.

    Raises
    ------
    ConfigError
        When the variable is not a whole number of pixels in 1 .. 1e12
        (:func:`shmp.core.options.max_pixels_from_env`).
    """
    n = max_pixels_from_env()
    return DEFAULT_MAX_PIXELS if n is None else n


def _pixel_limit(given) -> int:
    """``given`` as a pixel limit, or :func:`max_pixels` when it is None."""
    return max_pixels() if given is None else int(given)


def file_byte_limit(values: int) -> int:
    """The most bytes read from a file holding ``values`` pixel values: 8 bytes a value and 1 MiB.

    An image or label file of up to ``values`` values takes less even stored
    uncompressed as float64; a larger file is refused before it is read.
    """
    return 8 * int(values) + (1 << 20)


def frame_paths(folder, stem: str) -> dict:
    """The file paths of frame ``stem`` inside ``folder`` by kind (:data:`SUFFIXES`: rgb, depth, label, rank, material)."""
    folder = Path(folder)
    return {k: folder / f"{stem}{s}" for k, s in SUFFIXES.items()}


def _read_bytes(path: Path, values: int) -> bytes:
    """The bytes of a frame's file, read as a regular file to :func:`file_byte_limit` of ``values``."""
    data = read_limited(path, file_byte_limit(values), error=FrameError)
    if not data:
        raise FrameError(path, "file is empty")
    return data


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# start-of-frame markers (baseline, extended, progressive, lossless; Huffman and arithmetic)
_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def image_size(data: bytes):
    """``(kind, width, height)`` of a PNG or JPEG from its header, without decoding it.

    Parameters
    ----------
    data : bytes
        The file's bytes (the header is enough).

    Returns
    -------
    tuple or None
        ``("png" | "jpeg", width, height)``, ``("png" | "jpeg", None, None)``
        when the header is cut short or malformed, or None for another format.
    """
    if data[:8] == _PNG_SIGNATURE:
        if len(data) < 24 or data[12:16] != b"IHDR":
            return "png", None, None
        return "png", int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if data[:2] != b"\xff\xd8":
        return None
    i, n = 2, len(data)
    while i + 4 <= n:
        if data[i] != 0xFF:
            return "jpeg", None, None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD7:  # markers without a length
            i += 2
            continue
        if marker in (0xD9, 0xDA):  # end of image or start of scan before any frame header
            return "jpeg", None, None
        length = int.from_bytes(data[i + 2:i + 4], "big")
        if marker in _JPEG_SOF:
            if i + 9 > n:
                return "jpeg", None, None
            h = int.from_bytes(data[i + 5:i + 7], "big")
            w = int.from_bytes(data[i + 7:i + 9], "big")
            return "jpeg", w, (h or None)
        i += 2 + length
    return "jpeg", None, None


def _check_header(path: Path, data: bytes, what: str, kinds=("png", "jpeg"), limit: int | None = None):
    """``(kind, width, height)`` of an image file, refusing other formats and images above the pixel limit."""
    info = image_size(data)
    if info is None or info[0] not in kinds:
        want = " or ".join(k.upper() for k in kinds)
        raise FrameError(path, f"corrupt or unsupported image file: not a {want} file")
    kind, w, h = info
    if w is None or h is None or w < 1:
        raise FrameError(path, f"corrupt or truncated {kind.upper()}: no valid image header")
    limit = max_pixels() if limit is None else int(limit)
    if w * h > limit:
        raise FrameError(path, f"{what} is {w}x{h} ({w * h / 1e6:.1f} megapixels), above the limit of "
                               f"{limit / 1e6:g} megapixels (--max-pixels or {MAX_PIXELS_ENV}); not decoded")
    return info


def _imdecode_jpeg(buf: np.ndarray, path: Path, flags: int):
    """``cv2.imdecode`` of a JPEG; FrameError when libjpeg reports that the stream ends early.

    libjpeg decodes a cut-short stream (also one with an end-of-image
    marker appended) as grey and only prints a warning on stderr, so the
    warning is caught from file descriptor 2 while decoding; other
    messages are passed on.
    """
    try:
        saved = os.dup(2)
    except OSError:  # no stderr to watch
        return cv2.imdecode(buf, flags)
    try:
        sys.stderr.flush()
    except (OSError, ValueError, AttributeError):
        pass
    with tempfile.TemporaryFile() as tf:
        os.dup2(tf.fileno(), 2)
        try:
            img = cv2.imdecode(buf, flags)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        tf.seek(0)
        said = tf.read()
    if said:
        text = said.decode("utf-8", "replace")
        if "premature end" in text.lower():
            raise FrameError(path, f"truncated JPEG (the decoder reports: {text.strip().splitlines()[0]})")
        try:
            os.write(2, said)
        except OSError:
            pass
    return img


def _digest(digests, kind: str, data: bytes) -> None:
    if digests is not None:
        digests[kind] = hashlib.sha256(data).hexdigest()


def read_rgb(path, *, max_pixels: int | None = None, digests: dict | None = None) -> np.ndarray:
    """Read an 8-bit colour image (JPEG or PNG) as uint8 HxWx3 RGB.

    Parameters
    ----------
    path : path-like
    max_pixels : int, optional
        Refuse images with more pixels (read from the header, before
        decoding); default :func:`max_pixels`.
    digests : dict, optional
        Receives ``"rgb"``: the SHA-256 (hex) of the bytes decoded.

    Raises
    ------
    FrameError
        Naming the file and the problem.
    """
    path = Path(path)
    data = _read_bytes(path, 3 * _pixel_limit(max_pixels))
    _digest(digests, "rgb", data)
    kind, _, _ = _check_header(path, data, "RGB image", limit=max_pixels)
    buf = np.frombuffer(data, np.uint8)
    if kind == "jpeg":
        if not (buf[-2:] == [0xFF, 0xD9]).all():
            # libjpeg fills a truncated stream with grey and only warns
            raise FrameError(path, "truncated JPEG (no end-of-image marker)")
        img = _imdecode_jpeg(buf, path, cv2.IMREAD_UNCHANGED)
    else:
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


def read_depth(path, *, max_pixels: int | None = None, digests: dict | None = None) -> np.ndarray:
    """Read a UMD depth PNG (uint16 mm, 0 missing) as float32 metres, NaN missing.

    Parameters
    ----------
    path : path-like
    max_pixels : int, optional
        As :func:`read_rgb`.
    digests : dict, optional
        Receives ``"depth"``: the SHA-256 (hex) of the bytes decoded.

    Raises
    ------
    FrameError
        Not a 16-bit single-channel PNG, above the pixel limit, readings at
        fewer than :data:`MIN_VALID_DEPTH` of the pixels (none at all: every
        pixel 0), or every reading at 65535 mm (saturated).
    """
    path = Path(path)
    data = _read_bytes(path, _pixel_limit(max_pixels))
    _digest(digests, "depth", data)
    _check_header(path, data, "depth image", kinds=("png",), limit=max_pixels)
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FrameError(path, "corrupt or truncated PNG")
    if img.ndim != 2:
        raise FrameError(path, f"depth PNG must be single-channel, got {img.shape[2]} channels")
    if img.dtype != np.uint16:
        raise FrameError(path, f"depth PNG must be 16-bit (millimetres), got {img.dtype}")
    if not img.any():
        raise FrameError(path, "depth has no valid reading: every pixel is 0 (missing)")
    valid = img != 0
    share = float(valid.mean())
    if share < MIN_VALID_DEPTH:
        raise FrameError(path, f"depth has valid readings at {int(valid.sum())} of {img.size} pixels "
                               f"({100 * share:.2g}%), under the {100 * MIN_VALID_DEPTH:g}% a frame needs")
    if np.all(img[valid] == np.iinfo(np.uint16).max):
        raise FrameError(path, "depth is saturated: every valid pixel is 65535 mm, the format's maximum "
                               "(a depth PNG of another scale or a blank image)")
    depth = img.astype(np.float32) * np.float32(0.001)
    depth[img == 0] = np.nan
    return depth


#: MATLAB classes of a numeric ``gt_label`` (what :func:`scipy.io.whosmat` reports).
_MAT_NUMERIC = frozenset({"double", "single", "logical", "int8", "uint8", "int16", "uint16", "int32", "uint32",
                          "int64", "uint64"})


def read_label_mat(path, shape=None, ranks: bool = False, *, digests: dict | None = None) -> np.ndarray:
    """Read ``gt_label`` from a label or rank ``.mat`` file.

    Parameters
    ----------
    path : path-like
    shape : (H, W) or None
        Expected image size; a mismatch raises :class:`FrameError`.
    ranks : bool
        True for ``*_label_rank.mat`` (HxWx7), False for ``*_label.mat`` (HxW).
    digests : dict, optional
        Receives ``"label"`` (or ``"rank"``): the SHA-256 (hex) of the file.

    Raises
    ------
    FrameError
        Naming the file: corrupt, no ``gt_label``, a declared size above the
        pixel limit (checked before decompressing), wrong shape or values.
    """
    path = Path(path)
    limit = max_pixels() * (N_AFFORDANCES if ranks else 1)
    data = _read_bytes(path, limit)  # a regular file of bounded size, read once
    if digests is not None:
        _digest(digests, "rank" if ranks else "label", data)
    try:  # the declared shape and class, before anything is decompressed
        declared = {name: (shape, cls) for name, shape, cls in scipy.io.whosmat(io.BytesIO(data))}
    except Exception as e:  # scipy raises a zoo of types on corrupt input
        raise FrameError(path, f"corrupt or unreadable .mat file ({type(e).__name__}: {e})") from None
    if "gt_label" not in declared:
        raise FrameError(path, ".mat file has no variable 'gt_label'")
    shape_declared, mat_class = declared["gt_label"]
    if mat_class not in _MAT_NUMERIC:
        # a cell or struct holds arrays whose shapes whosmat does not show: never inflated
        raise FrameError(path, f"gt_label must be a numeric array, got a MATLAB {mat_class}; not decoded")
    n_values = int(np.prod(shape_declared, dtype=np.float64))
    if n_values > limit:
        raise FrameError(path, f"gt_label declares shape {tuple(shape_declared)} ({n_values} values), above "
                               f"the pixel limit (--max-pixels or {MAX_PIXELS_ENV}); not decoded")
    try:
        mat = scipy.io.loadmat(io.BytesIO(data), variable_names=["gt_label"])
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


def read_material_png(path, shape=None, *, digests: dict | None = None) -> np.ndarray:
    """Read a ``<stem>_material.png``: uint8 HxW material ids (0 none, 1 ceramic .. 9 wood).

    Parameters
    ----------
    path : path-like
    shape : (H, W) or None
        Expected image size; a mismatch raises :class:`FrameError`.
    digests : dict, optional
        Receives ``"material"``: the SHA-256 (hex) of the file.

    Returns
    -------
    ndarray of uint8, shape (H, W)
        Ids of :data:`shmp.core.labels.MATERIAL_NAMES` (thesis section 4.4.1).

    Raises
    ------
    FrameError
        Naming the file: empty, unreadable, not a PNG, above the pixel
        limit, not 8-bit single-channel, of another size than the frame, or
        holding ids above ``N_MATERIAL_CLASSES - 1``.
    """
    path = Path(path)
    data = _read_bytes(path, max_pixels())
    _digest(digests, "material", data)
    _check_header(path, data, "material image", kinds=("png",))
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FrameError(path, "corrupt or truncated PNG")
    if img.ndim != 2 or img.dtype != np.uint8:
        chans = 1 if img.ndim == 2 else img.shape[2]
        raise FrameError(path, f"material PNG must be 8-bit single-channel ids, got {img.dtype} with {chans} "
                               "channel(s)")
    if shape is not None and img.shape != tuple(shape):
        raise FrameError(path, f"material map is {img.shape[1]}x{img.shape[0]} but the RGB-D frame is "
                               f"{shape[1]}x{shape[0]}")
    if img.size and img.max() >= N_MATERIAL_CLASSES:
        raise FrameError(path, f"material ids outside 0..{N_MATERIAL_CLASSES - 1} ({', '.join(MATERIAL_NAMES)}); "
                               f"max {int(img.max())}")
    return np.ascontiguousarray(img)


def read_frame(rgb_path, depth_path=None, label_path=None, rank_path=None, *,
               intrinsics: Intrinsics | None = None, tool=None, frame=None,
               load_labels: bool = True, max_pixels: int | None = None, digests: dict | None = None,
               material_path=None) -> Frame:
    """Read one frame from its files.

    Parameters
    ----------
    rgb_path : path-like
        ``<stem>_rgb.jpg``. The partner files default to the same stem.
    depth_path, label_path, rank_path : path-like or None
        Explicit partner paths. Missing label/rank files are allowed (no
        ground truth); a missing depth file is an error.
    intrinsics : Intrinsics or None
        Default: :meth:`Intrinsics.primesense` for the frame's size. Given
        intrinsics must be plausible for the frame's size
        (:meth:`Intrinsics.check`).
    tool, frame : str, int or None
        Identity; parsed from the file name when omitted.
    load_labels : bool
        Read ``label.mat`` / ``label_rank.mat`` and ``material.png`` when
        they exist (a frame without ``material.png`` gets ``materials=None``).
    max_pixels : int, optional
        Pixel limit per image, checked from the headers before decoding;
        default :func:`max_pixels`.
    digests : dict, optional
        Receives the SHA-256 (hex) of each file read, by kind (``"rgb"``,
        ``"depth"``, ``"label"``, ``"rank"``, ``"material"``): the hashes of
        the very bytes decoded.
    material_path : path-like or None
        Explicit ``<stem>_material.png`` (:func:`read_material_png`).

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
    material_path = Path(material_path) if material_path is not None else defaults["material"]
    if not depth_path.exists():
        raise FrameError(rgb_path, f"partner depth file missing: {depth_path.name}")
    if tool is None or frame is None:
        t, f = split_stem(stem)
        tool = t if tool is None else tool
        frame = f if frame is None else frame
    rgb = read_rgb(rgb_path, max_pixels=max_pixels, digests=digests)
    depth = read_depth(depth_path, max_pixels=max_pixels, digests=digests)
    if rgb.shape[:2] != depth.shape:
        raise FrameError(depth_path, f"depth is {depth.shape[1]}x{depth.shape[0]} but RGB {rgb_path.name} is {rgb.shape[1]}x{rgb.shape[0]}")
    labels = ranks = None
    if load_labels and label_path.exists():
        labels = read_label_mat(label_path, depth.shape, digests=digests)
    if load_labels and rank_path.exists():
        ranks = read_label_mat(rank_path, depth.shape, ranks=True, digests=digests)
    materials = None
    if load_labels and material_path.exists():
        materials = read_material_png(material_path, depth.shape, digests=digests)
    if intrinsics is None:
        intrinsics = Intrinsics.primesense(depth.shape[1], depth.shape[0])
    else:
        intrinsics.check(depth.shape[1], depth.shape[0], where=rgb_path)
    fid = FrameId(tool, int(frame), {"rgb": rgb_path, "depth": depth_path, "label": label_path, "rank": rank_path,
                                     "material": material_path})
    return Frame(rgb, depth, intrinsics, labels, ranks, fid, materials)


_UMASK = os.umask(0)
os.umask(_UMASK)


def atomic_write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename.

    A reader sees the old file or the new one, never a part. A ``path``
    that exists and is not a regular file (a device, FIFO, socket, folder
    or symbolic link) is refused, never replaced
    (:func:`shmp.core.files.check_write_target`). The temporary file is
    ``.<name>.<host>-<pid>.<random>.part`` beside ``path``
    (:func:`shmp.core.files.part_prefix`); it is removed on any error, and a
    process killed with SIGKILL leaves it behind for a later run of the
    command that owns the folder to remove once its writer is gone
    (:func:`shmp.core.files.stale_part`; ``shmp predict``, ``evaluate`` and
    ``train`` do, under their lock).

    Raises
    ------
    DataError
        Naming the file when it cannot be written (no such folder, no
        permission, disk full, ...) or is not a regular file.
    """
    path = Path(path)
    tmp = None
    check_write_target(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=part_prefix(path.name), suffix=PART_SUFFIX, dir=path.parent)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the usual permissions
        os.replace(tmp, path)
    except BaseException as e:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass
        if isinstance(e, OSError):
            raise DataError(path, f"cannot write: {e.strerror or e}") from None
        raise


#: The 116-byte descriptive text of our MAT v5 headers. scipy writes the
#: current time there; a fixed text makes the same labels give the same bytes.
_MAT_HEADER = b"MATLAB 5.0 MAT-file, written by shmp".ljust(116, b" ")


def _mat_bytes(array: np.ndarray) -> bytes:
    """MAT v5 bytes of ``{"gt_label": array}`` with a fixed header text."""

    bio = io.BytesIO()
    scipy.io.savemat(bio, {"gt_label": array}, format="5", do_compression=True)
    data = bio.getvalue()
    return _MAT_HEADER + data[116:]


def write_frame(frame: Frame, folder, stem: str | None = None, jpeg_quality: int = 90) -> dict:
    """Write a frame's files in the UMD format into ``folder``.

    Depth is rounded to whole millimetres (NaN -> 0); labels, ranks and
    material ids (``<stem>_material.png``, uint8 single-channel PNG) are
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
    if frame.materials is not None:
        ok, mpng = cv2.imencode(".png", frame.materials)
        if not ok:
            raise FrameError(paths["material"], "PNG encoding failed")
        atomic_write_bytes(paths["material"], mpng.tobytes())
        out["material"] = paths["material"]
    return out
