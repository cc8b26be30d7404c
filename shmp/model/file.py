"""The SHMP layout of the model file (:mod:`shmp.io.modelfile`: arrays plus JSON, never pickle).

Arrays ``hmp/<name>`` (the encoder's :meth:`~shmp.hmp.HMPEncoder.get_state`),
``svm/<name>`` (the classifier's
:meth:`~shmp.classify.SuperpixelClassifier.get_state`), ``columns`` (the
encoder columns the classifier uses) and, when the CRF weight was chosen by
cross-validation, ``crf/scores`` and ``crf/grid``; metadata keys ``model``
(``"SHMP"``), ``params`` (the estimator's parameters), ``kinds``, ``hmp``,
``svm`` (the two states' metadata), ``crf_weight`` and ``data`` (what it was
trained on).
"""

from __future__ import annotations

import numpy as np

from shmp.classify import SuperpixelClassifier
from shmp.core.errors import ConfigError, ModelFileError
from shmp.core.features import RAW_FEATURE_CHANNELS
from shmp.core.labels import N_CLASSES
from shmp.hmp import HMPEncoder
from shmp.io.modelfile import jsonable, load_model, save_model
from shmp.model.training import encoder_columns

__all__ = ["write_shmp", "read_shmp", "MAX_SEGMENTS"]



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

    Raises
    ------
    ModelFileError
        As :func:`load_model`, or when the content does not make one working
        SHMP model: arrays that are not the layout's (an unexpected or
        missing name, another dtype, or a shape other than the encoder's
        config and the SVM's classes and features give it: the message names
        the array and the shape expected), parameters out of range
        (``n_segments`` above :data:`MAX_SEGMENTS`, ...), a feature set or
        columns that do not match the encoder, an SVM over another number of
        features or of classes outside 0..7, or non-finite weights.
    """
    return shmp_from_content(cls, *load_model(path), path)


def shmp_from_content(cls, arrays: dict, meta: dict, path):
    """A fitted ``cls`` from the arrays and metadata of an SHMP model file (:func:`read_shmp`)."""
    try:
        if meta.get("model") != "SHMP":
            raise ModelFileError(path, f"holds a {meta.get('model')!r} model, not an SHMP model; read it with "
                                       "shmp.model.load_estimator")
        params = dict(meta["params"])
        if isinstance(params.get("class_weight"), dict):  # JSON object keys are strings
            params["class_weight"] = {int(k): v for k, v in params["class_weight"].items()}
        if params["segment_reference"] is not None:
            params["segment_reference"] = tuple(params["segment_reference"])
        model = cls(**params)
        enc = {k[4:]: v for k, v in arrays.items() if k.startswith("hmp/")}
        svm = {k[4:]: v for k, v in arrays.items() if k.startswith("svm/")}
        model.encoder_ = HMPEncoder.from_state(enc, meta["hmp"], prefix="hmp/")
        _check_arrays(arrays, model.encoder_)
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


#: The SVM's arrays: name -> (dtype kinds, shape in K classes and F features).
_SVM_ARRAYS = {"classes": ("iu", ("K",)), "mean": ("f", ("F",)), "scale": ("f", ("F",)),
               "coef": ("f", ("K", "F")), "intercept": ("f", ("K",))}


def _check_arrays(arrays: dict, encoder) -> None:
    """Refuse arrays that are not the layout's: unexpected names, other dtypes, other shapes.

    ``columns`` must be a 1-D integer array; with K the length of
    ``svm/classes`` and F that of ``columns``, the SVM's arrays must be
    ``svm/classes`` (K,), ``svm/mean`` and ``svm/scale`` (F,), ``svm/coef``
    (K, F) and ``svm/intercept`` (K,), floating-point but for the integer
    classes; ``hmp/`` holds the encoder's dictionaries only (their shapes
    are :meth:`HMPEncoder.from_state`'s to check). Raises
    :class:`ModelFileError` (without a path) naming the array and the dtype
    or shape expected.
    """
    known = {"columns", "crf/scores", "crf/grid"} | {f"svm/{n}" for n in _SVM_ARRAYS} | {
        f"hmp/D/{k}/L{layer}" for k, layer in encoder.dictionaries_}
    unexpected = sorted(set(arrays) - known)
    if unexpected:
        raise ModelFileError(None, f"invalid model: arrays {unexpected} are not part of an SHMP model file")
    for name in ("columns", *(f"svm/{n}" for n in _SVM_ARRAYS)):
        if name not in arrays:
            raise ModelFileError(None, f"invalid model: array {name} is missing")
    for name in ("columns", "svm/classes"):
        a = np.asarray(arrays[name])
        if a.dtype.kind not in "iu" or a.ndim != 1:
            raise ModelFileError(None, f"invalid model: array {name} is {a.dtype} of shape {a.shape}, "
                                       "expected a 1-D integer array")
    sizes = {"K": len(arrays["svm/classes"]), "F": len(arrays["columns"])}
    for n, (kinds, dims) in _SVM_ARRAYS.items():
        a = np.asarray(arrays[f"svm/{n}"])
        expected = tuple(sizes[d] for d in dims)
        if a.shape != expected or a.dtype.kind not in kinds:
            what = "integer" if kinds == "iu" else "floating-point"
            shape = " x ".join(f"{sizes[d]} {'classes' if d == 'K' else 'features'}" for d in dims)
            raise ModelFileError(None, f"invalid model: array svm/{n} is {a.dtype} of shape {a.shape}, expected "
                                       f"{what} of shape {expected} ({shape})")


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
