"""Learning the dictionaries of HMP: input sampling and K-SVD, layer by layer.

Thesis sections 2.4 and 2.7.1 (eq. 2.2). Layer 1's training inputs are
preprocessed patches of the fit frames, reservoir-sampled
(:class:`shmp.sparse.Reservoir`) so that only the kept ones are built; an
upper layer's are neighbourhoods of the pooled codes of the layers below,
computed with the dictionaries already learned, on random crops of the frames
(:attr:`HMPConfig.upper_crop`). Each kind's dictionary is then learned by
K-SVD (:func:`shmp.sparse.ksvd`). Every kind has its own seeds, so the
dictionaries do not depend on how the kinds are spread over threads.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping

import numpy as np
from tqdm.auto import tqdm

from shmp.core.errors import ConfigError
from shmp.core.features import RAW_FEATURE_KINDS
from shmp.sparse import Reservoir, ksvd

from .coding import (
    code_layer,
    grid_shape,
    layer1_scale,
    layer_mode,
    preprocess_patches,
    windows,
)
from .config import HMPConfig
from .maps import as_maps, get_map, resolve_kinds

__all__ = [
    "batch_size",
    "crop_boxes",
    "first_frame_kinds",
    "fit_layer",
    "frame_source",
    "layer_samples",
    "learn_layer",
    "offer_frame",
]


def frame_source(maps_list) -> Callable[[], Iterable]:
    """A callable returning a fresh iterator over the fit frames (one pass per layer).

    Raises
    ------
    ConfigError
        One dict instead of a list of them, something not iterable, or a
        one-shot iterator / generator.
    """
    if callable(maps_list) and not isinstance(maps_list, Mapping):
        return lambda: iter(maps_list())
    if isinstance(maps_list, Mapping):
        raise ConfigError("fit expects a list of dicts of maps (one per frame), got one dict")
    try:
        it = iter(maps_list)
    except TypeError:
        raise ConfigError(f"maps_list must be a sequence, an iterable or a callable, "
                          f"got {type(maps_list).__name__}") from None
    if it is maps_list:
        raise ConfigError("fit passes over the frames once per layer: give a list, a "
                          "re-iterable object, or a callable returning a fresh iterator, "
                          "not a one-shot iterator/generator")
    return lambda: iter(maps_list)


def first_frame_kinds(source, kinds):
    """(kinds, channels) of an encoder fit on ``source()``: the kinds to code
    (:func:`~shmp.hmp.maps.resolve_kinds` of the ``kinds`` parameter and the
    first frame) and each one's channel count in that frame.

    Raises
    ------
    ConfigError
        No frame, or a kind missing from the first one.
    """
    first = next(iter(source()), None)
    if first is None:
        raise ConfigError("fit needs at least one frame of raw feature maps")
    kinds_arg = list(kinds) if isinstance(kinds, (list, tuple)) else kinds
    first = as_maps(first, kinds_arg or RAW_FEATURE_KINDS)
    names = resolve_kinds(kinds, first)
    return names, {k: get_map(first, k).shape[2] for k in names}


def crop_boxes(cfg: HMPConfig, li, H, W, crop_rng):
    """(y0, x0, h, w) of the regions of an H x W frame that layer ``li`` samples from.

    The whole frame for layer 1 (``li == 0``) or without ``upper_crop``;
    otherwise ``crops_per_frame`` random crops of ``upper_crop`` pixels.
    """
    if li == 0 or cfg.upper_crop is None or (H <= cfg.upper_crop and W <= cfg.upper_crop):
        return [(0, 0, H, W)]
    c = cfg.upper_crop
    ch, cw = min(c, H), min(c, W)
    return [(int(crop_rng.randint(0, H - ch + 1)), int(crop_rng.randint(0, W - cw + 1)), ch, cw)
            for _ in range(cfg.crops_per_frame)]


def offer_frame(arrays, li, cfg: HMPConfig, coders, reservoirs, crop_rng, run_per_kind):
    """Offer the layer-``li`` candidate inputs of one frame to the reservoirs.

    ``arrays``: kind -> (H, W, C) float32 map; ``coders``: the
    :class:`~shmp.hmp.coding.Coder` of every layer below ``li``;
    ``reservoirs``: kind -> :class:`~shmp.sparse.Reservoir`.
    """
    layers = cfg.layers()
    L = layers[li]
    H, W = next(iter(arrays.values())).shape[:2]
    for (y0, x0, h, w) in crop_boxes(cfg, li, H, W, crop_rng):
        def offer(k, n_jobs, y0=y0, x0=x0, h=h, w=w):
            inp = arrays[k][y0:y0 + h, x0:x0 + w]
            for lj in range(li):  # lower layers, pooled
                Lj = layers[lj]
                scale = layer1_scale(cfg, inp.shape[2] * Lj.patch_size ** 2) if lj == 0 else 1.0
                inp, _ = code_layer(inp, Lj.patch_size, Lj.stride, coders[(k, lj + 1)], layer_mode(cfg, lj),
                                    cfg.min_norm, Lj.pool_size, None, 0, None, n_jobs, scale=scale)
            ph, pw = grid_shape(inp.shape[0], inp.shape[1], L.patch_size, L.stride)
            if ph == 0 or pw == 0:
                return
            win = windows(inp, L.patch_size, L.stride)
            reservoirs[k].offer_lazy(
                ph * pw, lambda ii: preprocess_patches(win[ii // pw, ii % pw], layer_mode(cfg, li), cfg.min_norm))

        run_per_kind(offer, tuple(arrays))


def layer_samples(reservoirs, li):
    """Training inputs of layer ``li`` per kind: the sampled rows, all-zero rows dropped.

    Raises
    ------
    ConfigError
        A kind offered no input (frames smaller than the layer's receptive field).
    """
    samples = {}
    for k, res in reservoirs.items():
        if res.seen == 0:
            raise ConfigError(
                f"no layer-{li + 1} patches for {k!r}: the fit frames are smaller than the "
                f"layer's receptive field")
        S = res.sample()
        S = S[np.einsum("ij,ij->i", S, S) > 0]
        samples[k] = S if S.shape[0] else res.sample()  # all flat: learn from zeros
    return samples


def batch_size(L, n, n_atoms):
    """Mini-batch K-SVD batch of layer ``L`` for ``n`` training inputs (None: classic K-SVD).

    ``L.subsample`` when the layer got its ``n_samples`` inputs; for fewer
    (few fit frames, a smaller ``hmp_patches``) the batch shrinks in
    proportion, so the ``n_iter`` iterations make the same number of passes
    over the inputs, but not below ``10 * n_atoms`` inputs (ten uses of each
    atom at sparsity 1); a batch of all the inputs is classic K-SVD.
    """
    if L.subsample is None:
        return None
    b = int(L.subsample) if n >= L.n_samples else max(round(L.subsample * n / L.n_samples), 10 * int(n_atoms))
    return b if b < n else None


def learn_layer(samples, li, cfg: HMPConfig, channels, seed, run_per_kind):
    """K-SVD dictionaries of layer ``li``, kind -> (n_atoms, n_features) float32.

    Kind number i (in ``samples`` order) is seeded ``seed + i``; layer 1 has
    ``n_atoms_multi`` atoms for a multi-channel map. The layer's
    ``subsample`` and ``tol`` (:class:`~shmp.hmp.LayerConfig`) select
    mini-batch K-SVD (batches of :func:`batch_size`) and early stopping;
    both None: K-SVD as published.
    """
    L = cfg.layers()[li]
    kinds = tuple(samples)

    def learn(k, n_jobs):
        n_atoms = L.atoms_for(channels[k]) if li == 0 else L.n_atoms
        D, _ = ksvd(samples[k], n_atoms, L.n_nonzero_coefs, n_iter=L.n_iter,
                    subsample=batch_size(L, len(samples[k]), n_atoms), tol=L.tol,
                    random_state=seed + kinds.index(k), n_jobs=n_jobs)
        return np.ascontiguousarray(D, dtype=np.float32)

    return dict(zip(kinds, run_per_kind(learn, kinds)))


def fit_layer(source, li, cfg: HMPConfig, kinds, channels, coders, rng, run_per_kind, progress=False):
    """Sample layer ``li``'s inputs from every frame of ``source()`` and learn its dictionaries.

    Draws three seeds from ``rng`` (reservoirs, crops, K-SVD); returns
    kind -> dictionary (float32) in ``kinds`` order.
    """
    L = cfg.layers()[li]
    seed_res, seed_crop, seed_ksvd = rng.randint(0, 2**31 - 1, size=3)
    reservoirs = {k: Reservoir(L.n_samples, int(seed_res) + i) for i, k in enumerate(kinds)}
    crop_rng = np.random.RandomState(seed_crop)
    desc = f"HMP layer {li + 1}: sampling"
    for item in tqdm(source(), desc=desc, unit="frame", disable=not progress, leave=False):
        maps = as_maps(item, kinds)
        arrays = {k: get_map(maps, k, channels[k]) for k in kinds}
        offer_frame(arrays, li, cfg, coders, reservoirs, crop_rng, run_per_kind)
    return learn_layer(layer_samples(reservoirs, li), li, cfg, channels, int(seed_ksvd), run_per_kind)
