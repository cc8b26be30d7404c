"""On-disk caches that let an experiment resume without recomputing.

Two kinds of entries, both plain ``.npz`` (never pickle), written atomically:

* **encoders**: HMP dictionaries, keyed by the content of the training frames
  they were learned from and the encoder configuration;
* **features**: a frame's superpixels, region graph and pooled HMP features,
  keyed by the frame's file contents, the encoder and the segmentation
  configuration.

A key is a SHA-1 over what determines the result, so a changed frame, a
different seed or another preset can never pick up a stale entry. Each entry
records its own key (``"cache_key"`` in its metadata), checked whenever it is
looked up (:meth:`ArrayStore.has`, :meth:`ArrayStore.load`): an entry found
under another key's name (copied, renamed, or of an older shmp that did not
record it) is not served, and is recomputed, with a warning naming it when it
records another key. Every key
also holds the shmp version and :data:`CACHE_VERSION`, which is raised
whenever a change to the code alters cached dictionaries or features.

Entries are compressed (``np.savez_compressed``), and a frame's pooled
features are kept as float16 (:func:`pack_features`): HMP's pooled codes
are non-negative maxima of absolute codes, mostly zero, and float16 keeps
each within a relative ``2**-11`` (:data:`FEATURE_RTOL`). At the demo preset
a frame's entry shrinks from about 5 MB to 0.25 MB; the thesis preset's
(about 230 x 6,350 features) to about 1.1 MB (estimated). An entry whose
``X`` is float32 (uncompressed) reads too, rounded to float16 as it is read
(:func:`unpack_features`), so both layouts give the same features.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import warnings
import zipfile
from pathlib import Path

import numpy as np

from shmp import __version__
from shmp.core.errors import DataError
from shmp.core.files import parse_json
from shmp.io.umd import atomic_write_bytes

__all__ = ["CACHE_VERSION", "FEATURE_DTYPE", "FEATURE_RTOL", "ArrayStore", "config_key", "default_cache_dir",
           "file_digest", "frame_key", "pack_features", "unpack_features"]

#: Raised whenever the code's dictionaries or features change for the same inputs.
CACHE_VERSION = 2

#: The dtype of a cached frame's pooled features (the ``"X16"`` array of an entry).
FEATURE_DTYPE = np.float16

#: ``|unpack(pack(x)) - x| <= FEATURE_RTOL * |x|`` for features of magnitude at
#: least ``2**-14`` (float16's normal range); smaller ones within ``2**-25``.
FEATURE_RTOL = 2.0 ** -11


def _representable(X) -> bool:
    """Whether float16 holds ``X`` (finite and at most 65504 in magnitude; empty is)."""
    return X.size == 0 or bool(np.all(np.isfinite(X)) and np.abs(X).max() <= np.finfo(FEATURE_DTYPE).max)


def pack_features(arrays: dict) -> dict:
    """A frame's cache arrays with ``X`` stored compactly: ``"X16"``, float16, when it holds ``X``.

    Features float16 cannot hold (non-finite, or above 65504) stay float32
    under ``"X"``.
    """
    out = dict(arrays)
    X = np.asarray(out.get("X"))
    if "X" in out and _representable(X):
        out["X16"] = X.astype(FEATURE_DTYPE)
        del out["X"]
    return out


def unpack_features(arrays: dict) -> dict:
    """The inverse of :func:`pack_features`: ``X`` as float32, rounded through float16.

    An entry with a float32 ``"X"`` instead of the compact form is
    rounded to float16 as :func:`pack_features` would have stored it, so
    the same frame gives the same features whichever layout its entry has.
    """
    out = dict(arrays)
    if "X16" in out:
        out["X"] = np.asarray(out.pop("X16")).astype(np.float32)
    elif "X" in out:
        X = np.asarray(out["X"], dtype=np.float32)
        out["X"] = X.astype(FEATURE_DTYPE).astype(np.float32) if _representable(X) else X
    return out


def default_cache_dir() -> Path:
    """``$SHMP_CACHE`` or ``<cwd>/.cache/shmp``."""
    return Path(os.environ.get("SHMP_CACHE", Path.cwd() / ".cache" / "shmp"))


def file_digest(path, _memo: dict = {}) -> str:  # noqa: B006 - memo keyed by stamp
    """SHA-1 of a file's bytes (memoised by path, size and mtime)."""
    p = Path(path)
    st = p.stat()
    key = (str(p.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _memo:
        _memo[key] = hashlib.sha1(p.read_bytes()).hexdigest()
    return _memo[key]


def frame_key(record) -> str:
    """Content key of a dataset record: its files' digests (labels included)."""
    h = hashlib.sha1()
    for kind in ("rgb", "depth", "label", "rank"):
        p = record.path(kind)
        h.update(kind.encode())
        h.update(file_digest(p).encode() if p.is_file() else b"-")
    return h.hexdigest()


def config_key(*parts) -> str:
    """SHA-1 of JSON-serialisable parts (sorted keys), the shmp and cache versions included."""

    stamp = {"shmp": __version__, "cache": CACHE_VERSION}
    return hashlib.sha1(json.dumps([stamp, *parts], sort_keys=True, default=str).encode()).hexdigest()


class ArrayStore:
    """A folder of ``.npz`` entries: arrays plus a JSON metadata blob.

    Parameters
    ----------
    root : path-like
    """

    def __init__(self, root):
        self.root = Path(root)

    def path(self, namespace: str, key: str) -> Path:
        return self.root / namespace / key[:2] / f"{key}.npz"

    def has(self, namespace: str, key: str) -> bool:
        """Whether the entry exists and records ``key`` as its own (only its metadata is read)."""
        p = self.path(namespace, key)
        if not p.is_file():
            return False
        try:
            with zipfile.ZipFile(p) as z:
                meta = _meta_of(z, p)
        except (OSError, KeyError, ValueError, zipfile.BadZipFile, DataError):
            return False
        return _own_key(meta, key, p)

    def save(self, namespace: str, key: str, arrays: dict, meta: dict | None = None) -> Path:
        """Write the entry ``key``: the arrays, and ``meta`` with ``"cache_key": key`` added."""
        bio = io.BytesIO()
        payload = {k: np.asarray(v) for k, v in arrays.items()}
        payload["__meta__"] = np.frombuffer(json.dumps({**(meta or {}), "cache_key": key}, sort_keys=True).encode(),
                                            np.uint8)
        np.savez_compressed(bio, **payload)
        p = self.path(namespace, key)
        atomic_write_bytes(p, bio.getvalue())
        return p

    def load(self, namespace: str, key: str):
        """``(arrays, meta)``, or ``None`` if absent, unreadable or recording another key (then recomputed)."""
        p = self.path(namespace, key)
        if not p.is_file():
            return None
        try:
            with np.load(p, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
            meta = parse_json(bytes(arrays.pop("__meta__")), p)
        except Exception:  # noqa: BLE001 - a damaged cache entry is recomputed, never trusted
            return None
        if not _own_key(meta, key, p):
            return None
        meta = dict(meta)
        meta.pop("cache_key")
        return arrays, meta


def _meta_of(z: zipfile.ZipFile, path) -> dict:
    """The metadata of an open entry archive, read from its ``__meta__`` member alone."""
    with z.open("__meta__.npy") as f:
        a = np.lib.format.read_array(f, allow_pickle=False)
    return parse_json(a.tobytes(), path)


def _own_key(meta, key: str, path) -> bool:
    """Whether ``meta`` records ``key``; a warning names the entry when it records another."""
    recorded = meta.get("cache_key") if isinstance(meta, dict) else None
    if recorded == key:
        return True
    if recorded is not None:
        warnings.warn(f"{path}: cache entry records the key {str(recorded)[:12]}..., not its own "
                      f"{key[:12]}... (another frame's or configuration's entry); not used, recomputed",
                      stacklevel=3)
    return False
