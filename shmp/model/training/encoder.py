"""Learning the HMP dictionaries of a model (:func:`fit_encoder`) and the encoder columns its SVM takes.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from tqdm.auto import tqdm

from shmp.core.errors import ConfigError
from shmp.geometry import raw_feature_maps
from shmp.hmp import HMPEncoder, get_architecture
from shmp.model.frame_features import frame_geometry

__all__ = ["fit_encoder", "FEATURE_LAYERS", "encoder_columns"]


def fit_encoder(frames, kinds, *, preset, n_patches, dict_frames, seed, progress=False, patch_norm="bo"):
    """Learn the HMP dictionaries from the raw feature maps of training frames.

    Parameters
    ----------
    frames : sequence of Frame
    kinds : tuple of str
        Raw feature kinds to code.
    preset, n_patches
        :class:`~shmp.hmp.HMPEncoder` ``preset`` and ``n_patches``.
    patch_norm : {"bo", "channel"}
        Layer-1 patch preprocessing (:attr:`shmp.hmp.HMPConfig.patch_norm`).
    dict_frames : int or None
        At most this many frames, evenly spaced, give their maps (None: all).
    seed : int
    progress : bool

    Returns
    -------
    HMPEncoder
        Fitted.
    """

    n = len(frames)
    k = n if dict_frames is None else min(n, int(dict_frames))
    idx = np.unique(np.linspace(0, n - 1, k).round().astype(int))
    maps_list = []
    for i in tqdm(idx, desc="raw feature maps (dictionaries)", unit="frame", disable=not progress):
        f = frames[int(i)]
        points, normals, _ = frame_geometry(f)
        maps_list.append(raw_feature_maps(f, kinds, points=points, normals=normals))
    cfg = dataclasses.replace(get_architecture(preset), patch_norm=patch_norm)
    enc = HMPEncoder(kinds=kinds, preset=preset, config=cfg, n_patches=n_patches, random_state=seed,
                     progress=progress)
    return enc.fit(maps_list)


#: Which HMP layers a model's features take (:func:`encoder_columns`).
FEATURE_LAYERS = ("tops", "all")


def encoder_columns(encoder, kinds, layers: str = "all") -> np.ndarray:
    """Columns of an HMP encoder's output that code ``kinds`` (in that order).

    ``layers="tops"``: the top layer of each path, P1's layer 2 and P2's
    layer 3, as M-HMP concatenates its paths (Bo et al. 2013; thesis
    section 2.7.1 gives "a 4600 dimensional feature", which the thesis
    architecture's 1000 + 150 top atoms of the four kinds of *All* make).
    ``layers="all"``: every layer's pooled codes, layer 1 included (5,050
    columns for *All* at the thesis architecture).

    Raises
    ------
    ConfigError
        If the encoder codes none of some kind, or ``layers`` is unknown.
    """
    if layers not in FEATURE_LAYERS:
        raise ConfigError(f"feature_layers must be one of {FEATURE_LAYERS}, got {layers!r}")
    enc_kinds = tuple(encoder.kinds_)
    missing = [k for k in kinds if k not in enc_kinds]
    if missing:
        raise ConfigError(f"encoder has no features of kind(s) {missing} (it codes {enc_kinds})")
    top = None if layers == "all" else [2, 3] if "P2" in encoder.config_.paths else [2]
    if layers == "all" and enc_kinds == tuple(kinds):
        return np.arange(int(encoder.n_features_out_), dtype=np.int64)
    cols = [np.asarray(encoder.columns(kinds=[k], layers=top), dtype=np.int64) for k in kinds]
    return np.concatenate(cols).astype(np.int64)
