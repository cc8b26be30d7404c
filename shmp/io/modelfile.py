"""The shmp model file: arrays in one ``.npz`` plus JSON metadata, never pickle.

A model file is a zip archive in the ``.npz`` layout that :func:`numpy.load`
reads with ``allow_pickle=False``:

* one ``<name>.npy`` member per array (bool, integer or real floating-point
  dtypes only: never complex, strings, structured records or objects);
* ``__meta__.npy``: the metadata as UTF-8 JSON stored in a uint8 array.

The metadata holds ``format`` (:data:`FORMAT_NAME`), ``format_version``
(:data:`FORMAT_VERSION`), the ``shmp_version`` that wrote the file, ``model``
(the method's name, by which :func:`shmp.model.load_estimator` finds its
reader), whatever the method adds (parameters, training configuration, data
manifest, ...) and ``content_sha256``: a SHA-256 over every array (name,
dtype, shape, bytes, in name order) and over the canonical JSON of the
metadata without that field. :func:`load_model` recomputes the hash and
refuses a file whose hash, format or version differ, so loading a model file
can never run code and an altered byte never goes unnoticed.

The bytes are deterministic: members are stored uncompressed, in name order,
with a fixed zip date (1980-01-01 00:00:00) and fixed permissions, so the
same arrays and metadata always give the same file. Because nothing depends
on a compressor, :func:`load_model` also rebuilds the canonical bytes from
what it read and compares them with the file: a byte altered anywhere, even
in a zip header that the content hash does not cover, is refused.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
from pathlib import Path

import numpy as np

from shmp.core.errors import ModelFileError
from shmp.core.files import parse_json, read_limited
from shmp.core.version import __version__
from shmp.io.umd import atomic_write_bytes

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "save_model", "load_model", "content_hash", "jsonable"]

#: Value of the ``format`` metadata field of every shmp model file.
FORMAT_NAME = "shmp-model"
#: Bumped whenever the layout or meaning of the stored arrays changes.
FORMAT_VERSION = 2

_META = "__meta__"
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_ALLOWED_KINDS = "biuf"  # bool, signed, unsigned, float; never complex, strings, records or objects
_DTYPES_STORED = "shmp model files hold bool, integer and real floating-point arrays only"
#: The largest model file :func:`load_model` reads (4 GiB).
MAX_MODEL_BYTES = 4 << 30


def _canonical_json(meta: dict) -> bytes:
    return json.dumps(meta, sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                      allow_nan=False).encode("ascii")


def content_hash(arrays: dict, meta: dict) -> str:
    """SHA-256 (hex) over the arrays and the metadata (without its hash field).

    Each array contributes its name, dtype string (``'<f4'``), shape and
    C-order bytes, in name order; then comes the canonical JSON (sorted keys,
    no spaces) of ``meta`` minus ``content_sha256``.
    """
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(b"array\0" + name.encode("utf-8") + b"\0")
        h.update(a.dtype.str.encode("ascii") + b"\0")
        h.update(json.dumps(list(a.shape)).encode("ascii") + b"\0")
        h.update(a.tobytes())
    m = {k: v for k, v in meta.items() if k != "content_sha256"}
    h.update(b"meta\0" + _canonical_json(m))
    return h.hexdigest()


def _archive_bytes(arrays: dict, meta: dict) -> bytes:
    """The canonical zip bytes of verified ``arrays`` and final ``meta``."""
    meta_arr = np.frombuffer(_canonical_json(meta), dtype=np.uint8)
    bio = io.BytesIO()
    with zipfile.ZipFile(bio, "w", compression=zipfile.ZIP_STORED) as zf:
        members = [(_META, meta_arr)] + [(n, arrays[n]) for n in sorted(arrays)]
        for name, a in members:
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_STORED
            info.external_attr = 0o644 << 16
            info.create_system = 3
            zf.writestr(info, _npy_bytes(a))
    return bio.getvalue()


def _npy_bytes(a: np.ndarray) -> bytes:
    bio = io.BytesIO()
    np.lib.format.write_array(bio, np.ascontiguousarray(a), allow_pickle=False)
    return bio.getvalue()


def save_model(path, arrays: dict, meta: dict) -> str:
    """Write a model file atomically; return its content hash.

    Parameters
    ----------
    path : path-like
        Destination, conventionally ``*.npz``.
    arrays : dict of str -> ndarray
        Boolean, integer or real floating-point arrays. Names may contain
        ``/`` but not ``__meta__``.
    meta : dict
        JSON-serialisable metadata (no NaN or inf). ``format``,
        ``format_version`` and ``content_sha256`` are set here.

    Returns
    -------
    str
        The SHA-256 content hash stored in the file.

    Raises
    ------
    ModelFileError
        If an array is of another dtype (complex, strings, records,
        objects) or the metadata is not valid JSON.
    """
    path = Path(path)
    clean = {}
    for name, a in arrays.items():
        a = np.asarray(a)
        if not isinstance(name, str) or not name or name == _META or name.endswith(".npy"):
            raise ModelFileError(path, f"invalid array name {name!r}")
        if a.dtype.kind not in _ALLOWED_KINDS:
            raise ModelFileError(path, f"array {name!r} has dtype {a.dtype}; {_DTYPES_STORED}")
        clean[name] = np.ascontiguousarray(a)
    meta = dict(meta)
    meta["format"] = FORMAT_NAME
    meta["format_version"] = FORMAT_VERSION
    meta.setdefault("shmp_version", __version__)
    meta.pop("content_sha256", None)
    try:
        _canonical_json(meta)
    except (TypeError, ValueError) as e:
        raise ModelFileError(path, f"metadata is not JSON-serialisable: {e}") from None
    digest = content_hash(clean, meta)
    meta["content_sha256"] = digest
    atomic_write_bytes(path, _archive_bytes(clean, meta))
    return digest


def load_model(path) -> tuple[dict, dict]:
    """Read and verify a model file written by :func:`save_model`.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    arrays : dict of str -> ndarray
    meta : dict

    Raises
    ------
    ModelFileError
        Naming the file and the problem: missing, not a regular file, larger
        than :data:`MAX_MODEL_BYTES`, not an npz/zip file, a compressed member
        (never inflated), one whose declared shape disagrees with its bytes or
        whose dtype is not bool, integer or real floating-point (complex,
        strings, records, objects), corrupt member, no metadata, metadata nested too deep or holding NaN
        (:func:`shmp.core.files.parse_json`), another format or version, or a
        content hash that does not match (an altered byte).
    """
    path = Path(path)
    if not path.exists():
        raise ModelFileError(path, "model file not found")
    if not path.is_file():
        raise ModelFileError(path, "not a file")
    data = read_limited(path, MAX_MODEL_BYTES, error=ModelFileError, what="model file")
    if not zipfile.is_zipfile(io.BytesIO(data)):
        raise ModelFileError(path, "not an shmp model file (not an .npz/zip archive)")
    arrays = {}
    meta_arr = None
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            for info in zf.infolist():
                if not info.filename.endswith(".npy"):
                    raise ModelFileError(path, f"unexpected member {info.filename!r} (not an shmp model file)")
                if info.compress_type != zipfile.ZIP_STORED or info.file_size != info.compress_size:
                    # save_model stores members uncompressed: nothing is ever inflated
                    raise ModelFileError(path, f"member {info.filename!r} is compressed; shmp model files store "
                                               "their members uncompressed (not inflated)")
                if info.header_offset + info.file_size > len(data):
                    raise ModelFileError(path, f"member {info.filename!r} declares {info.file_size} bytes, beyond "
                                               "the end of the file")
                raw = zf.read(info)  # checks the CRC
                a = _read_npy(raw, path, info.filename)
                name = info.filename[:-4]
                if name == _META:
                    meta_arr = a
                else:
                    arrays[name] = a
    except ModelFileError:
        raise
    except (zipfile.BadZipFile, zipfile.LargeZipFile, ValueError, OSError, EOFError, KeyError) as e:
        raise ModelFileError(path, f"corrupt model file ({type(e).__name__}: {e})") from None
    except Exception as e:  # zlib.error and friends on altered compressed data
        raise ModelFileError(path, f"corrupt model file ({type(e).__name__}: {e})") from None
    if meta_arr is None:
        raise ModelFileError(path, "no __meta__ entry: not an shmp model file")
    if meta_arr.dtype != np.uint8 or meta_arr.ndim != 1:
        raise ModelFileError(path, "__meta__ entry is not a uint8 byte array")
    meta = parse_json(meta_arr.tobytes(), path, error=ModelFileError, what="metadata")
    if not isinstance(meta, dict):
        raise ModelFileError(path, "metadata is not a JSON object")
    if meta.get("format") != FORMAT_NAME:
        raise ModelFileError(path, f"format is {meta.get('format')!r}, expected {FORMAT_NAME!r}")
    version = meta.get("format_version")
    if version != FORMAT_VERSION:
        raise ModelFileError(
            path,
            f"model file format version {version!r} is not supported by this shmp "
            f"(which reads version {FORMAT_VERSION}); retrain it with `shmp train`, or read it with the shmp "
            f"that wrote it ({meta.get('shmp_version', 'unknown')})",
        )
    stored = meta.get("content_sha256")
    actual = content_hash(arrays, meta)
    if stored != actual:
        raise ModelFileError(path, f"content hash mismatch (stored {str(stored)[:12]}..., computed "
                                   f"{actual[:12]}...): the file was altered or damaged")
    if _archive_bytes(arrays, meta) != data:
        raise ModelFileError(path, "file bytes differ from the canonical layout of its content: "
                                   "a zip header was altered or the file was rewritten by another tool")
    return arrays, meta


def _read_npy(raw: bytes, path, member: str) -> np.ndarray:
    """The array of one ``.npy`` member, its declared shape checked against its bytes before anything is allocated."""
    bio = io.BytesIO(raw)
    version = np.lib.format.read_magic(bio)
    if version == (1, 0):
        shape, _, dtype = np.lib.format.read_array_header_1_0(bio)
    elif version in ((2, 0), (3, 0)):
        shape, _, dtype = np.lib.format.read_array_header_2_0(bio)
    else:
        raise ModelFileError(path, f"member {member!r} has .npy format version {version}")
    if dtype.hasobject:
        raise ModelFileError(path, f"member {member!r} holds Python objects; {_DTYPES_STORED}")
    if dtype.kind not in _ALLOWED_KINDS:
        raise ModelFileError(path, f"member {member!r} has dtype {dtype} ({dtype.name}); {_DTYPES_STORED}")
    need = int(np.prod(shape, dtype=np.float64)) * dtype.itemsize
    if need != len(raw) - bio.tell():
        raise ModelFileError(path, f"member {member!r} declares shape {tuple(shape)} of {dtype} ({need} bytes) "
                                   f"but holds {len(raw) - bio.tell()} bytes")
    bio.seek(0)
    return np.lib.format.read_array(bio, allow_pickle=False)


def jsonable(x):
    """Numpy scalars and arrays, tuples and paths (any :class:`os.PathLike`) in metadata made JSON-friendly."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, os.PathLike):
        return os.fspath(x)
    return x


