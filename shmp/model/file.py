"""The shmp model file: arrays in one ``.npz`` plus JSON metadata, never pickle.

A model file is a zip archive in the ``.npz`` layout that :func:`numpy.load`
reads with ``allow_pickle=False``:

* one ``<name>.npy`` member per array (numeric or bool dtypes only);
* ``__meta__.npy``: the metadata as UTF-8 JSON stored in a uint8 array.

The metadata holds ``format`` (:data:`FORMAT_NAME`), ``format_version``
(:data:`FORMAT_VERSION`), the ``shmp_version`` that wrote the file, whatever
the caller adds (training configuration, data manifest, ...) and
``content_sha256``: a SHA-256 over every array (name, dtype, shape, bytes, in
name order) and over the canonical JSON of the metadata without that field.
:func:`load_model` recomputes the hash and refuses a file whose hash, format
or version differ, so loading a model file can never run code and an altered
byte never goes unnoticed.

The bytes are deterministic: members are stored uncompressed, in name order,
with a fixed zip date (1980-01-01 00:00:00) and fixed permissions, so the
same arrays and metadata always give the same file. Because nothing depends
on a compressor, :func:`load_model` also rebuilds the canonical bytes from
what it read and compares them with the file: a byte altered anywhere, even
in a zip header that the content hash does not cover, is refused.

The SHMP layout (:func:`write_shmp`, :func:`read_shmp`): arrays
``hmp/<name>`` (the encoder's :meth:`~shmp.hmp.HMPEncoder.get_state`),
``svm/<name>`` (the classifier's
:meth:`~shmp.classify.SuperpixelClassifier.get_state`), ``columns`` (the
encoder columns the classifier uses) and, when the CRF weight was chosen by
cross-validation, ``crf/scores`` and ``crf/grid``; metadata keys ``model``
(``"SHMP"``), ``params`` (the estimator's parameters), ``kinds``, ``hmp``,
``svm`` (the two states' metadata), ``crf_weight`` and ``data`` (what it was
trained on).

The SRF layout (``"model": "SRF"``, ``"method": "srf"``) is described in
:mod:`shmp.srf.file`. :func:`load_estimator` returns the estimator a file
holds, whichever the method; :meth:`SHMP.load <shmp.model.SHMP.load>`
(:func:`read_shmp`) does the same for an SRF file, so every reader of
model files (``shmp predict``, ``shmp evaluate``) takes either. A file
without a ``method`` field is an S-HMP model (every file written before
SRF existed).
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from pathlib import Path

import numpy as np

from shmp.io.umd import atomic_write_bytes
from shmp.core.errors import ConfigError, ModelFileError
from shmp.resources import DEFAULT_MODEL

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "save_model", "load_model", "content_hash", "write_shmp", "read_shmp",
           "load_estimator", "DEFAULT_MODEL", "default_model_path", "MAX_SEGMENTS"]

#: Value of the ``format`` metadata field of every shmp model file.
FORMAT_NAME = "shmp-model"
#: Bumped whenever the layout or meaning of the stored arrays changes.
FORMAT_VERSION = 1

_META = "__meta__"
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_ALLOWED_KINDS = "biufc"  # bool, signed, unsigned, float, complex; never object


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
        Numeric or boolean arrays. Names may contain ``/`` but not ``__meta__``.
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
        If an array is not numeric or the metadata is not valid JSON.
    """
    from shmp import __version__

    path = Path(path)
    clean = {}
    for name, a in arrays.items():
        a = np.asarray(a)
        if not isinstance(name, str) or not name or name == _META or name.endswith(".npy"):
            raise ModelFileError(path, f"invalid array name {name!r}")
        if a.dtype.kind not in _ALLOWED_KINDS:
            raise ModelFileError(path, f"array {name!r} has dtype {a.dtype}; only numeric arrays are stored")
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
        Naming the file and the problem: missing, not an npz/zip file,
        corrupt member, no metadata, another format or version, or a content
        hash that does not match (an altered byte).
    """
    path = Path(path)
    if not path.exists():
        raise ModelFileError(path, "model file not found")
    if not path.is_file():
        raise ModelFileError(path, "not a file")
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ModelFileError(path, f"cannot read: {e.strerror}") from None
    if not zipfile.is_zipfile(io.BytesIO(data)):
        raise ModelFileError(path, "not an shmp model file (not an .npz/zip archive)")
    arrays = {}
    meta_arr = None
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            for info in zf.infolist():
                if not info.filename.endswith(".npy"):
                    raise ModelFileError(path, f"unexpected member {info.filename!r} (not an shmp model file)")
                raw = zf.read(info)  # checks the CRC
                a = np.lib.format.read_array(io.BytesIO(raw), allow_pickle=False)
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
    try:
        meta = json.loads(meta_arr.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as e:
        raise ModelFileError(path, f"metadata is not valid JSON ({e})") from None
    if not isinstance(meta, dict):
        raise ModelFileError(path, "metadata is not a JSON object")
    if meta.get("format") != FORMAT_NAME:
        raise ModelFileError(path, f"format is {meta.get('format')!r}, expected {FORMAT_NAME!r}")
    version = meta.get("format_version")
    if version != FORMAT_VERSION:
        raise ModelFileError(
            path,
            f"model file format version {version!r} is not supported by this shmp "
            f"(which reads version {FORMAT_VERSION}); retrain or use the shmp that wrote it "
            f"({meta.get('shmp_version', 'unknown')})",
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


# ---------------------------------------------------------------------------
# the SHMP layout
# ---------------------------------------------------------------------------
#: The model shipped with shmp (``make default-model``): All + CRF, demo
#: HMP preset, trained on the training tools of ``category_split`` of the
#: synthetic demo dataset (seed 0).


def default_model_path() -> Path:
    """Path of the shipped default model; :class:`ModelFileError` if it is absent."""
    if not DEFAULT_MODEL.is_file():
        raise ModelFileError(DEFAULT_MODEL, "the default model is not installed; build it with "
                                            "`make default-model` or pass --model")
    return DEFAULT_MODEL


def jsonable(x):
    """Numpy scalars and arrays, tuples and paths in metadata made JSON-friendly."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    return x


def _json_params(model) -> dict:
    """The estimator's parameters as JSON (class-weight keys as strings)."""
    p = model.get_params()
    p.pop("memory", None)  # a resource of training, not of the model (files keep their bytes)
    f = p["features"]
    p["features"] = f if isinstance(f, str) else list(f)
    if p["crf_grid"] is not None:
        p["crf_grid"] = [float(g) for g in p["crf_grid"]]
    cw = p["class_weight"]
    if isinstance(cw, dict):
        p["class_weight"] = {str(int(k)): float(v) for k, v in cw.items()}
    if not isinstance(p["random_state"], (int, type(None))):
        p["random_state"] = None
    if p.get("segment_reference") is not None:
        p["segment_reference"] = [int(v) for v in p["segment_reference"]]
    return p


def write_shmp(model, path) -> str:
    """Write a fitted :class:`~shmp.model.SHMP` in the SHMP layout; its content hash."""
    enc_arrays, enc_meta = model.encoder_.get_state()
    clf_arrays, clf_meta = model.classifier_.get_state()
    arrays = {f"hmp/{k}": v for k, v in enc_arrays.items()}
    arrays.update({f"svm/{k}": v for k, v in clf_arrays.items()})
    arrays["columns"] = np.asarray(model.columns_, dtype=np.int64)
    if model.crf_scores_ is not None:
        arrays["crf/scores"] = np.asarray(model.crf_scores_, dtype=np.float64)
        arrays["crf/grid"] = np.asarray(model.crf_grid_, dtype=np.float64)
    meta = {
        "model": "SHMP",
        "params": _json_params(model),
        "kinds": list(model.kinds_),
        "hmp": jsonable(enc_meta),
        "svm": clf_meta,
        "crf_weight": float(model.crf_weight_),
        "data": jsonable(model.data_manifest_),
    }
    return save_model(path, arrays, meta)


def read_shmp(cls, path):
    """A fitted ``cls`` (:class:`~shmp.model.SHMP`) from a file written by :func:`write_shmp`.

    A file of the SRF method gives a fitted :class:`shmp.srf.SRFDetector`
    instead (as :func:`load_estimator`).

    Raises
    ------
    ModelFileError
        As :func:`load_model`, or when the content does not make one working
        SHMP model: parameters out of range (``n_segments`` above
        :data:`MAX_SEGMENTS`, ...), a feature set or columns that do not
        match the encoder, an SVM over another number of features or of
        classes outside 0..7, or non-finite weights.
    """
    from shmp.classify import SuperpixelClassifier
    from shmp.hmp import HMPEncoder

    arrays, meta = load_model(path)
    if meta.get("model") == "SRF":
        from shmp.srf import SRFDetector
        from shmp.srf.file import srf_from_content

        return srf_from_content(SRFDetector, arrays, meta, path)
    try:
        if meta.get("model") != "SHMP":
            raise ModelFileError(path, f"holds a {meta.get('model')!r}, not an SHMP model")
        params = dict(meta["params"])
        if isinstance(params.get("class_weight"), dict):  # JSON object keys are strings
            params["class_weight"] = {int(k): v for k, v in params["class_weight"].items()}
        # files written before these parameters existed: what those models did
        params.setdefault("segment_reference", None)
        params.setdefault("crf_proba", False)
        params.setdefault("feature_layers", "all")
        params.setdefault("patch_norm", "channel")
        params.setdefault("slic_sigma", 0.0)
        if params["segment_reference"] is not None:
            params["segment_reference"] = tuple(params["segment_reference"])
        model = cls(**params)
        enc = {k[4:]: v for k, v in arrays.items() if k.startswith("hmp/")}
        svm = {k[4:]: v for k, v in arrays.items() if k.startswith("svm/")}
        model.encoder_ = HMPEncoder.from_state(enc, meta["hmp"])
        model.classifier_ = SuperpixelClassifier.from_state(svm, meta["svm"])
        model.columns_ = np.asarray(arrays["columns"], dtype=np.int64)
        model.kinds_ = tuple(meta["kinds"])
        model.crf_weight_ = float(meta["crf_weight"])
        model.crf_scores_ = arrays.get("crf/scores")
        model.crf_grid_ = arrays.get("crf/grid")
        model.data_manifest_ = meta.get("data", {})
        model.model_meta_ = meta
    except ModelFileError as e:
        raise ModelFileError(path, e.problem) from None
    except (KeyError, TypeError, ValueError, ConfigError) as e:
        raise ModelFileError(path, f"model content is inconsistent: {type(e).__name__}: {e}") from None
    if model.columns_.size and model.columns_.max() >= int(model.encoder_.n_features_out_):
        raise ModelFileError(path, "feature columns exceed the encoder's output")
    _check_loaded(model, path)
    return model


def load_estimator(path):
    """The fitted estimator of a model file, whichever the method.

    Returns
    -------
    shmp.model.SHMP or shmp.srf.SRFDetector
        By the file's ``model`` field (``"SHMP"``, ``"SRF"``).

    Raises
    ------
    ModelFileError
        As :func:`load_model`, for a model of another kind, or as
        :func:`read_shmp` / :func:`shmp.srf.file.read_srf` for inconsistent content.
    """
    from shmp.model.estimator import SHMP

    return read_shmp(SHMP, path)


#: The most superpixels per frame a model may ask for (``n_segments``).
MAX_SEGMENTS = 100_000
_MAX_FRAME_SIDE = 100_000


def _check_loaded(model, path) -> None:
    """Refuse a model whose parameters, encoder and SVM do not make one working model.

    The content hash only proves that the file is what its writer wrote; a
    file written by hand (or by another program) with a valid hash can
    still hold ``n_segments=1e9`` or an SVM over features the encoder does
    not make. Raises :class:`ModelFileError` naming the file and the field.
    """
    from shmp.core.labels import N_CLASSES
    from shmp.core.features import RAW_FEATURE_CHANNELS
    from shmp.model.training import encoder_columns

    def bad(problem):
        return ModelFileError(path, f"invalid model: {problem}")

    try:
        kinds = model._validate()
    except ConfigError as e:
        raise bad(f"parameter {e}") from None
    if model.n_segments > MAX_SEGMENTS:
        raise bad(f"n_segments must be at most {MAX_SEGMENTS}, got {model.n_segments!r}")
    ref = model.segment_reference
    if ref is not None and max(ref) > _MAX_FRAME_SIDE:
        raise bad(f"segment_reference {tuple(ref)} is not a frame size")
    for name in ("slic_alpha", "slic_beta", "slic_gamma", "slic_sigma", "C"):
        v = getattr(model, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0 or (
                name == "C" and v == 0):
            raise bad(f"parameter {name} must be a finite number {'> 0' if name == 'C' else '>= 0'}, got {v!r}")
    if tuple(model.kinds_) != tuple(kinds):
        raise bad(f"features {model.features!r} are the kinds {kinds}, but the file says kinds {model.kinds_}")
    enc = model.encoder_
    if enc.config_.patch_norm != model.patch_norm:
        raise bad(f"patch_norm {model.patch_norm!r} but the encoder was learned with {enc.config_.patch_norm!r}")
    for k in enc.kinds_:
        if RAW_FEATURE_CHANNELS.get(k) != int(enc.channels_.get(k, -1)):
            raise bad(f"the encoder codes {k!r} with {enc.channels_.get(k)} channel(s); "
                      f"{k!r} has {RAW_FEATURE_CHANNELS.get(k)}")
    try:
        cols = encoder_columns(enc, kinds, model.feature_layers)
    except ConfigError as e:
        raise bad(f"the feature set does not match the encoder: {e}") from None
    if not np.array_equal(cols, model.columns_):
        raise bad(f"the stored feature columns are not the encoder's columns of {kinds}")
    clf = model.classifier_
    classes = np.asarray(clf.classes_)
    if (classes.ndim != 1 or len(classes) < 1 or np.any(np.diff(classes) <= 0) or classes.min() < 0
            or classes.max() >= N_CLASSES):
        raise bad(f"the SVM's classes {classes.tolist()} are not distinct labels in 0..{N_CLASSES - 1}")
    if int(clf.n_features_in_) != len(model.columns_):
        raise bad(f"the SVM takes {clf.n_features_in_} features, the encoder gives it {len(model.columns_)}")
    for name in ("coef_", "intercept_", "mean_", "scale_"):
        if not np.all(np.isfinite(getattr(clf, name))):
            raise bad(f"the SVM's {name.rstrip('_')} has NaN or inf values")
    if np.any(clf.scale_ <= 0):
        raise bad("the SVM's feature scales must be positive")
    t = clf.temperature_
    if not (np.isfinite(t) and t > 0):
        raise bad(f"the SVM's temperature must be a positive number, got {t!r}")
    w = model.crf_weight_
    if not (np.isfinite(w) and w >= 0):
        raise bad(f"crf_weight must be a finite number >= 0, got {w!r}")
    if (model.crf_scores_ is None) != (model.crf_grid_ is None):
        raise bad("crf/scores and crf/grid come together")
    if model.crf_grid_ is not None:
        g, sc = np.asarray(model.crf_grid_), np.asarray(model.crf_scores_)
        if g.ndim != 1 or sc.ndim != 2 or sc.shape[0] != len(g) or not np.all(np.isfinite(g)):
            raise bad(f"crf/scores {sc.shape} and crf/grid {g.shape} do not match")
