"""The SRF layout of the shmp model file (:mod:`shmp.io.modelfile`: arrays plus JSON, never pickle).

Arrays: ``srf/feature`` (int32), ``srf/threshold`` (float32), ``srf/child``
(int32) - the nodes of every tree, concatenated, child indices local to
their tree -, ``srf/leaves`` (float32, (n_leaves, Ct, n, n), concatenated),
``srf/n_nodes`` and ``srf/n_leaves`` (int64, per tree), ``srf/tree_channels``
(int32, (n_trees, Ct)) and ``srf/feature_table`` (int32, (d, 6)). Metadata:
``model`` (``"SRF"``), ``method`` (``"srf"``), ``params``, ``kinds``,
``n_channels``, ``n_patches`` and ``data``. The file is written and verified
by :func:`shmp.io.modelfile.save_model` / :func:`~shmp.io.modelfile.load_model`
(content hash, canonical bytes: an altered byte is refused).
"""

from __future__ import annotations

import numpy as np

from shmp.core.errors import ConfigError, ModelFileError
from shmp.core.labels import N_CLASSES
from shmp.io.modelfile import jsonable, load_model, save_model
from shmp.srf.features import SRF_CHANNELS, feature_table
from shmp.srf.tree import Tree

__all__ = ["read_srf", "srf_from_content", "write_srf"]

#: Leaf patches of at most this many cells a side, at most this many nodes in all.
_MAX_CELLS = 256
_MAX_NODES = 50_000_000


def _json_params(model) -> dict:
    p = model.get_params()
    f = p["features"]
    p["features"] = f if isinstance(f, str) else list(f)
    if not isinstance(p["random_state"], (int, type(None))):
        p["random_state"] = None
    return jsonable(p)


def write_srf(model, path) -> str:
    """Write a fitted :class:`~shmp.srf.SRFDetector`; its content hash."""
    trees = model.trees_
    arrays = {
        "srf/feature": np.concatenate([t.feature for t in trees]).astype(np.int32),
        "srf/threshold": np.concatenate([t.threshold for t in trees]).astype(np.float32),
        "srf/child": np.concatenate([t.child for t in trees]).astype(np.int32),
        "srf/leaves": np.concatenate([t.leaves for t in trees]).astype(np.float32),
        "srf/n_nodes": np.asarray([t.n_nodes for t in trees], dtype=np.int64),
        "srf/n_leaves": np.asarray([len(t.leaves) for t in trees], dtype=np.int64),
        "srf/tree_channels": np.asarray(model.tree_channels_, dtype=np.int32),
        "srf/feature_table": np.asarray(model.feature_table_, dtype=np.int32),
    }
    meta = {
        "model": "SRF",
        "method": "srf",
        "params": _json_params(model),
        "kinds": list(model.kinds_),
        "n_channels": int(model.n_channels_),
        "n_patches": int(model.n_patches_),
        "data": jsonable(model.data_manifest_),
    }
    return save_model(path, arrays, meta)


def read_srf(cls, path):
    """A fitted ``cls`` (:class:`~shmp.srf.SRFDetector`) from a file of :func:`write_srf`.

    Raises
    ------
    ModelFileError
        As :func:`shmp.io.modelfile.load_model`, or when the content does not
        make a working forest (:func:`srf_from_content`).
    """
    arrays, meta = load_model(path)
    return srf_from_content(cls, arrays, meta, path)


def srf_from_content(cls, arrays: dict, meta: dict, path):
    """A fitted ``cls`` from verified model-file content; :class:`ModelFileError` if inconsistent.

    Checks what the content hash cannot: parameters in range, a feature
    table that matches them, child pointers inside their tree (children
    after their parent, so every walk ends at a leaf), leaf rows inside the
    tree's leaves, output channels in 0..7 and finite thresholds and leaves.
    """

    def bad(problem):
        return ModelFileError(path, f"invalid SRF model: {problem}")

    if meta.get("model") != "SRF":
        raise ModelFileError(path, f"holds a {meta.get('model')!r}, not an SRF model")
    try:
        model = cls(**dict(meta["params"]))
        kinds = model._validate()
        if tuple(meta["kinds"]) != kinds:
            raise bad(f"features {model.features!r} are {kinds}, the file says {meta['kinds']}")
        n = model.patch_size // model.shrink
        if n > _MAX_CELLS:
            raise bad(f"patch of {n} cells a side")
        ch = sum(SRF_CHANNELS[k] for k in kinds)
        ftab = np.asarray(arrays["srf/feature_table"])
        if int(meta["n_channels"]) != ch or not np.array_equal(ftab, feature_table(ch, n, model.grid)):
            raise bad("the feature table does not match the parameters")
        feature = np.ascontiguousarray(arrays["srf/feature"], dtype=np.int32)
        threshold = np.ascontiguousarray(arrays["srf/threshold"], dtype=np.float32)
        child = np.ascontiguousarray(arrays["srf/child"], dtype=np.int32)
        leaves = np.ascontiguousarray(arrays["srf/leaves"], dtype=np.float32)
        nn = np.asarray(arrays["srf/n_nodes"], dtype=np.int64)
        nl = np.asarray(arrays["srf/n_leaves"], dtype=np.int64)
        tch = np.ascontiguousarray(arrays["srf/tree_channels"], dtype=np.int32)
        n_forests = 1 if model.mode == "multilabel" else N_CLASSES - 1
        ct = N_CLASSES if model.mode == "multilabel" else 1
        if nn.ndim != 1 or nn.shape != nl.shape or len(nn) != n_forests * model.n_trees:
            raise bad(f"{len(nn)} trees, expected {n_forests * model.n_trees}")
        if np.any(nn < 1) or np.any(nl < 1) or nn.sum() > _MAX_NODES:
            raise bad("a tree without nodes or leaves")
        if not (feature.shape == threshold.shape == child.shape == (int(nn.sum()),)):
            raise bad("node arrays of different lengths")
        if leaves.shape != (int(nl.sum()), ct, n, n) or tch.shape != (len(nn), ct):
            raise bad(f"leaves {leaves.shape} / tree channels {tch.shape} do not match the parameters")
        if tch.min() < 0 or tch.max() >= N_CLASSES:
            raise bad("output channels outside 0..7")
        if not (np.all(np.isfinite(threshold)) and np.all(np.isfinite(leaves))):
            raise bad("NaN or inf in thresholds or leaves")
        trees = []
        n0 = l0 = 0
        for t in range(len(nn)):
            f = feature[n0:n0 + nn[t]]
            c = child[n0:n0 + nn[t]]
            split = f >= 0
            ids = np.arange(nn[t])
            if (np.any(f >= len(ftab)) or np.any(f < -1) or np.any(c[split] <= ids[split])
                    or np.any(c[split] + 1 >= nn[t]) or np.any(c[~split] < 0) or np.any(c[~split] >= nl[t])):
                raise bad(f"tree {t} has pointers outside the tree")
            trees.append(Tree(f.copy(), threshold[n0:n0 + nn[t]].copy(), c.copy(), leaves[l0:l0 + nl[t]].copy()))
            n0 += int(nn[t])
            l0 += int(nl[t])
    except ModelFileError:
        raise
    except (KeyError, TypeError, ValueError, ConfigError) as e:
        raise ModelFileError(path, f"model content is inconsistent: {type(e).__name__}: {e}") from None
    model.kinds_ = kinds
    model.n_channels_ = ch
    model.feature_table_ = ftab.astype(np.int32)
    model.trees_ = trees
    model.tree_channels_ = tch
    model.n_patches_ = int(meta.get("n_patches", 0))
    model.data_manifest_ = meta.get("data", {})
    model.model_meta_ = meta
    return model
