"""Coding a frame: each layer's patches by Batch-OMP, paths P1 and P2, pooling per superpixel.

Thesis sections 2.4 and 2.7.1. A layer's input is cut into patches at
"valid" positions (no padding), preprocessed (layer 1: channel means removed;
upper layers: contrast-normalised), coded on the layer's dictionary and the
absolute codes max-pooled into non-overlapping cells (the next layer's input)
and over the positions of each superpixel (the output features). Layers 1
and 2 form path P1; P2 adds layer 3 on the pooled layer-2 codes.

Each layer's positions have a receptive-field centre in pixel coordinates,
``origin + step * i`` (:func:`layer_geometry`); a superpixel label image is
mapped to a layer's grid by the label at the rounded centre
(:func:`segment_grid`), and a segment that covers no position of a coarse
layer takes the position nearest its centroid.
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.ndimage import find_objects

from shmp.core.runtime import numba_threads
from shmp.sparse import batch_omp_compact

from . import _kernels
from .config import HMPConfig

__all__ = [
    "PATCH_MODES",
    "layer_mode",
    "layer1_scale",
    "Coder",
    "make_coders",
    "preprocess_patches",
    "grid_shape",
    "windows",
    "code_layer",
    "segment_grid",
    "layer_geometry",
    "layer_grids",
    "block_key",
    "output_layout",
    "select_columns",
    "encode_frame",
    "needed_positions",
    "receptive_field",
    "roi_window",
    "roi_windows",
]


#: Patch preprocessing of each layer, by :attr:`HMPConfig.patch_norm`: the
#: integer mode the kernels take (0 is an upper layer's contrast
#: normalisation).
PATCH_MODES = {"upper": 0, "channel": 1, "bo": 2}


def layer_mode(cfg: HMPConfig, layer_index: int) -> int:
    """Preprocessing mode (:data:`PATCH_MODES`) of layer ``layer_index`` (0-based)."""
    return PATCH_MODES[cfg.patch_norm] if layer_index == 0 else PATCH_MODES["upper"]


def layer1_scale(cfg: HMPConfig, n_inputs: int) -> float:
    """Factor of layer 1's absolute codes: ``1 / sqrt(n)`` for a patch of
    ``n = C * s * s`` values with ``patch_norm="bo"`` (Bo et al.'s
    ``omp_coding_layer1``: ``abs(codes) / sqrt(size(dic, 1))``), else 1."""
    return float(1.0 / np.sqrt(n_inputs)) if cfg.patch_norm == "bo" else 1.0


def preprocess_patches(patches, mode, min_norm: float):
    """Flatten (m, C, s, s) patches to float32 rows, preprocessed by ``mode``.

    ``mode`` (:data:`PATCH_MODES`; ``True`` is 1, ``False`` 0):

    * 2, layer 1 after Bo et al. (``"bo"``): one mean over the whole
      ``C * s * s`` vector removed, so a patch keeps its colour, its normal's
      orientation and a constant curvature whose channels differ (a
      cylinder's ``k1 != k2``; a bowl's ``k1 = k2`` is kept by the ``sicv``
      map, not by ``curvature``), and loses only a common offset
      (thesis 2.7.1, "normalize the brightness of patches by subtracting
      their mean", with Bo's ``remove_dc`` of the whole patch column);
    * 1, layer 1 with each channel's mean removed (``"channel"``: a
      uniformly curved trough then codes like a plane);
    * 0, an upper layer: contrast normalisation ``x / max(||x||, min_norm)``
      (Bo et al. 2013).

    References
    ----------
    L. Bo, X. Ren and D. Fox, "Unsupervised feature learning for RGB-D based
    object recognition", ISER 2012; "Multipath sparse coding using
    hierarchical matching pursuit", CVPR 2013.
    """
    p = np.asarray(patches, dtype=np.float32)
    m = p.shape[0]
    mode = int(mode)
    if mode == 1:
        p = p - p.mean(axis=(2, 3), keepdims=True, dtype=np.float32)
        return np.ascontiguousarray(p.reshape(m, -1))
    X = np.ascontiguousarray(p.reshape(m, -1))
    if mode == 2:
        return np.ascontiguousarray(X - X.mean(axis=1, keepdims=True, dtype=np.float32))
    nrm = np.sqrt(np.einsum("ij,ij->i", X, X))
    X /= np.maximum(nrm, np.float32(min_norm))[:, None]
    return X


def grid_shape(h, w, s, st):
    """(rows, cols) of the valid positions of patches of side ``s`` at stride ``st``."""
    ph = (h - s) // st + 1 if h >= s else 0
    pw = (w - s) // st + 1 if w >= s else 0
    return ph, pw


def windows(inp, s, st):
    """View (ph, pw, C, s, s) of the patches of ``inp`` (h, w, C)."""
    return sliding_window_view(inp, (s, s), axis=(0, 1))[::st, ::st]


class Coder:
    """A dictionary ready for coding: atoms, Gram, sparsity, transpose."""

    __slots__ = ("D", "G", "T", "DT")

    def __init__(self, D, T):
        self.D = np.ascontiguousarray(D, dtype=np.float32)
        self.G = self.D @ self.D.T
        self.T = int(min(T, self.D.shape[0]))
        self.DT = np.ascontiguousarray(self.D.T)


def make_coders(dictionaries, cfg: HMPConfig):
    """``{(kind, layer): Coder}`` of fitted dictionaries, at each layer's sparsity."""
    layers = cfg.layers()
    return {key: Coder(D, layers[key[1] - 1].n_nonzero_coefs) for key, D in dictionaries.items()}


def code_layer(inp, s, st, dic: Coder, mode, min_norm, q, seg_grid, n_seg, extra, n_jobs, scale=1.0, mask=None):
    """Code every patch of ``inp`` and max-pool |codes| into cells and segments.

    ``mask`` (ph, pw) bool, optional: code only these positions
    (:func:`needed_positions`); the others count as codes of zero.

    ``mode`` is the patch preprocessing (:data:`PATCH_MODES`); the pooled
    absolute codes are multiplied by ``scale`` (:func:`layer1_scale`).

    One kernel pass over the whole position grid cuts, preprocesses and codes
    the patches block by block (:func:`shmp.hmp._kernels.code_patches`; only
    the compact codes of the grid are held), then one pass pools them into
    cells of ``q`` x ``q`` positions (``q`` None: no cells) and into the
    segments of ``seg_grid`` (None: no segments); the fallback positions
    ``extra`` (:func:`segment_grid`) are coded on their own.

    Returns (pooled (ph//q, pw//q, K) float32 or None, seg_out (n_seg, K) or None).
    """
    h, w = inp.shape[:2]
    K = dic.D.shape[0]
    ph, pw = grid_shape(h, w, s, st)
    pooled = np.zeros((ph // q, pw // q, K) if q else (0, 0, K), dtype=np.float32)
    seg_out = np.zeros((n_seg, K) if seg_grid is not None else (0, K), dtype=np.float32)
    if ph == 0 or pw == 0:
        return (pooled if q else None), (seg_out if seg_grid is not None else None)
    inp = np.ascontiguousarray(inp, dtype=np.float32)
    with numba_threads(n_jobs):
        if mask is None:
            idx, coef = _kernels.code_patches(inp, s, st, 0, ph, pw, mode, min_norm, dic.DT, dic.G, dic.T)
        else:
            pos = np.flatnonzero(mask)
            sub_idx, sub_coef = _kernels.code_positions(inp, s, st, pos, pw, mode, min_norm, dic.DT, dic.G, dic.T)
            idx = np.full((ph * pw, sub_idx.shape[1]), -1, dtype=np.int32)
            coef = np.zeros((ph * pw, sub_idx.shape[1]), dtype=np.float32)
            idx[pos], coef[pos] = sub_idx, sub_coef
        segb = (np.ascontiguousarray(seg_grid.ravel()) if seg_grid is not None
                else np.empty(0, dtype=np.int32))
        _kernels.pool_band(idx, coef, 0, pw, q or 0, pooled, segb, seg_out)
    if seg_grid is not None and extra is not None and len(extra[0]):
        pos, segs = extra
        X = preprocess_patches(windows(inp, s, st)[pos // pw, pos % pw], mode, min_norm)
        idx, coef = batch_omp_compact(X, dic.D, dic.T, gram=dic.G, n_jobs=n_jobs)
        dummy = np.zeros((0, 0, K), dtype=np.float32)
        _kernels.pool_band(idx, coef, 0, max(1, len(pos)), 0, dummy,
                           np.ascontiguousarray(segs, dtype=np.int32), seg_out)
    if scale != 1.0:
        pooled *= np.float32(scale)
        seg_out *= np.float32(scale)
    return (pooled if q else None), (seg_out if seg_grid is not None else None)


def segment_grid(labels, n_seg, origin, step, ph, pw, centroids):
    """Labels of a layer's positions (by receptive-field centre) and fallbacks.

    Returns (seg_grid (ph, pw) int32, (positions, segments) of the segments
    that hit no position: the position nearest each one's centroid).
    """
    H, W = labels.shape
    rows = np.clip(np.floor(origin + step * np.arange(ph) + 0.5).astype(np.int64), 0, H - 1)
    cols = np.clip(np.floor(origin + step * np.arange(pw) + 0.5).astype(np.int64), 0, W - 1)
    grid = np.ascontiguousarray(labels[np.ix_(rows, cols)], dtype=np.int32)
    hit = np.zeros(n_seg, dtype=bool)
    hit[grid.ravel()] = True
    cy, cx, present = centroids
    miss = np.flatnonzero(present & ~hit)
    if miss.size == 0 or ph == 0 or pw == 0:
        return grid, (np.empty(0, np.int64), np.empty(0, np.int32))
    i = np.clip(np.floor((cy[miss] - origin) / step + 0.5).astype(np.int64), 0, ph - 1)
    j = np.clip(np.floor((cx[miss] - origin) / step + 0.5).astype(np.int64), 0, pw - 1)
    return grid, (i * pw + j, miss.astype(np.int32))


def needed_positions(grids, keep, cfg: HMPConfig) -> list:
    """Per layer, the positions whose codes reach the segments ``keep``: a bool (ph, pw) mask each.

    A layer's position is needed when its receptive-field centre lies in a
    kept segment (its codes are pooled into that segment's features), or
    when it feeds a pooled cell that a needed position of the next layer
    (or a kept segment's fallback position, :func:`segment_grid`) reads.
    Coding only these (``code_layer(..., mask=)``) gives the kept segments
    the pooled codes of the whole frame, at the cost of the segments and
    their receptive fields alone rather than of their bounding box.

    Parameters
    ----------
    grids : list
        :func:`layer_grids` of the frame.
    keep : ndarray of bool, shape (n_segments,)
    cfg : HMPConfig

    Returns
    -------
    list of ndarray (ph, pw) bool, one per layer
    """
    keep = np.asarray(keep, dtype=bool)
    layers = cfg.layers()
    need = [None] * len(layers)
    above = None                                   # cells of layer li's pooled output read by layer li + 1
    for li in range(len(layers) - 1, -1, -1):
        grid, (xpos, xseg) = grids[li]
        ph, pw = grid.shape
        m = keep[grid]
        if above is not None:
            q = layers[li].pool_size
            cells = np.repeat(np.repeat(above, q, axis=0), q, axis=1)[:ph, :pw]
            m[:cells.shape[0], :cells.shape[1]] |= cells
        need[li] = m
        if li == 0:
            break
        # the cells of layer li - 1's pooled map that the patches of layer li's needed and fallback positions read
        L = layers[li]
        hc, wc = grids[li - 1][0].shape[0] // layers[li - 1].pool_size, grids[li - 1][0].shape[1] // layers[li - 1].pool_size
        i, j = np.nonzero(m)
        fb = xpos[keep[xseg]] if len(xseg) else xpos[:0]
        i, j = np.concatenate([i, fb // pw]), np.concatenate([j, fb % pw])
        above = np.zeros((hc, wc), dtype=bool)
        for dy in range(L.patch_size):
            for dx in range(L.patch_size):
                above[np.minimum(i * L.stride + dy, hc - 1), np.minimum(j * L.stride + dx, wc - 1)] = True
    return need


def layer_geometry(cfg: HMPConfig):
    """(origin, step) in pixels of each layer's positions and pooled cells.

    A grid of centres ``o + t*i``: patches of side s at stride st on it have
    centres ``o + t*(s-1)/2 + t*st*i``; pooling cells of q positions
    ``o + t*(q-1)/2 + t*q*i``.
    """
    out = []
    o, t = 0.0, 1.0
    for L in cfg.layers():
        o, t = o + t * (L.patch_size - 1) / 2.0, t * L.stride
        pos = (o, t)
        if L.pool_size:
            po, pt = o + t * (L.pool_size - 1) / 2.0, t * L.pool_size
        else:
            po, pt = None, None
        out.append((pos, (po, pt)))
        o, t = (po, pt) if po is not None else (o, t)
    return out


def layer_grids(seg, n_seg, cfg: HMPConfig):
    """:func:`segment_grid` of every layer for a frame of the size of ``seg``.

    Every kind's maps have the frame's size, so one set of grids serves all.
    """
    cents = _kernels.centroids(seg, n_seg)
    geo = layer_geometry(cfg)
    grids = []
    h, w = seg.shape
    for li, L in enumerate(cfg.layers()):
        ph, pw = grid_shape(h, w, L.patch_size, L.stride)
        (o, t), _ = geo[li]
        grids.append(segment_grid(seg, n_seg, o, t, ph, pw, cents))
        if L.pool_size:
            h, w = ph // L.pool_size, pw // L.pool_size
    return grids


def block_key(kind, layer):
    """Key ``(kind, path, layer)`` of a layer's output block: layers 1 and 2 are
    P1's (P2 shares them), layer 3 is P2's top."""
    return (kind, "P2" if layer == 3 else "P1", layer)


def output_layout(kinds, dictionaries, paths):
    """(feature_slices, feature_names, n_features) of the output columns.

    Per kind, in order: the layer-1, layer-2 and (with P2) layer-3 blocks,
    one column per atom, named ``"kind/path/L<layer>/<atom>"``.
    """
    slices, names = {}, []
    start = 0
    layers = (1, 2, 3) if "P2" in paths else (1, 2)
    for k in kinds:
        for layer in layers:
            key = block_key(k, layer)
            n = dictionaries[(k, layer)].shape[0]
            slices[key] = slice(start, start + n)
            names.extend(f"{k}/{key[1]}/L{layer}/{a}" for a in range(n))
            start += n
    return slices, names, start


def select_columns(slices, kinds=None, paths=None, layers=None):
    """Output columns (int64) of the blocks of ``slices`` with the chosen kinds,
    paths and layers (None: all)."""
    sel = []
    for (k, p, l), sl in slices.items():
        if ((kinds is None or k in kinds) and (paths is None or p in paths)
                and (layers is None or l in layers)):
            sel.append(np.arange(sl.start, sl.stop))
    return np.concatenate(sel) if sel else np.empty(0, dtype=np.int64)


def encode_frame(inputs, seg, n_seg, cfg: HMPConfig, coders, slices, n_features, run_per_kind, keep=None):
    """Pooled codes of every kind of one frame: an (n_seg, n_features) float32 array.

    ``keep`` (bool per segment), optional: code only the positions that reach
    these segments (:func:`needed_positions`); their rows are the whole
    frame's, the others are not meaningful.

    ``inputs``: kind -> (H, W, C) float32 map; ``seg``: (H, W) labels
    ``< n_seg``; ``coders``: :func:`make_coders`; ``slices``: the layout of
    :func:`output_layout`; ``run_per_kind(fn, kinds)`` runs ``fn(kind,
    n_jobs)`` for every kind (:func:`shmp.hmp.parallel.per_kind`). Each kind
    runs its layers in sequence, each layer coding the previous one's pooled
    codes.
    """
    layers = cfg.layers()
    grids = layer_grids(seg, n_seg, cfg)
    masks = [None] * len(layers) if keep is None else needed_positions(grids, keep, cfg)
    out = np.zeros((n_seg, n_features), dtype=np.float32)

    def encode_kind(k, n_jobs):
        inp = inputs[k]
        for li, L in enumerate(layers):
            grid, extra = grids[li]
            if keep is not None and len(extra[1]):  # fallbacks of the kept segments only
                extra = (extra[0][keep[extra[1]]], extra[1][keep[extra[1]]])
            q = None if li == len(layers) - 1 else L.pool_size
            pooled, seg_out = code_layer(inp, L.patch_size, L.stride, coders[(k, li + 1)], layer_mode(cfg, li),
                                         cfg.min_norm, q, grid, n_seg, extra, n_jobs,
                                         scale=layer1_scale(cfg, inp.shape[2] * L.patch_size ** 2) if li == 0 else 1.0,
                                         mask=masks[li])
            out[:, slices[block_key(k, li + 1)]] = seg_out
            if pooled is None:
                break
            inp = pooled

    run_per_kind(encode_kind, tuple(inputs))
    return out


def receptive_field(cfg: HMPConfig):
    """``(size, step)`` in pixels of the top layer: the side of the square of
    pixels one top-layer position sees, and the pixel step between
    neighbouring top-layer positions (the product of every stride and pool
    below it)."""
    size, step = 1, 1
    for L in cfg.layers():
        size += (L.patch_size - 1) * step
        step *= L.stride
        if L.pool_size and L is not cfg.layers()[-1]:
            size += (L.pool_size - 1) * step
            step *= L.pool_size
    return int(size), int(step)


def roi_window(seg, keep, cfg: HMPConfig):
    """The window ``(y0, y1, x0, x1)`` of a frame that codes the segments ``keep`` exactly.

    Every layer position whose receptive-field centre falls in a kept
    segment, and every pooled cell feeding one, lies inside the window, and
    its origin is a multiple of the top layer's pixel step, so each layer's
    grid in the window is a sub-grid of the full frame's: the kept
    segments' pooled codes are those of the whole frame (tested), at the
    cost of the window alone.

    Parameters
    ----------
    seg : ndarray (H, W) int
    keep : ndarray of bool, shape (n_segments,)
    cfg : HMPConfig

    Returns
    -------
    tuple of int, or None when no kept segment occurs in ``seg``.
    """
    H, W = seg.shape
    mask = np.asarray(keep, bool)[seg]
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    return _padded_box(int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1, (H, W), cfg)


def _padded_box(y0, y1, x0, x1, shape, cfg: HMPConfig) -> tuple:
    """The box ``[y0, y1) x [x0, x1)`` grown by the receptive field, its origin on the top layer's step."""
    size, step = receptive_field(cfg)
    # a position centred in the box sees up to size / 2 pixels around it; its pooled cell and the
    # fallbacks reach one more top-layer step
    margin = size // 2 + 2 * step
    return (max(0, (y0 - margin) // step * step), min(shape[0], y1 + margin),
            max(0, (x0 - margin) // step * step), min(shape[1], x1 + margin))


def roi_windows(seg, keep, cfg: HMPConfig) -> list:
    """Windows that code the segments ``keep`` exactly, one per cluster of nearby kept segments.

    Each kept segment needs the window :func:`roi_window` would give it
    alone; windows that overlap are merged (into their bounding box) until
    none do, so two tools far apart are coded as two small windows, not as
    the box around both. When the windows together cover at least the
    single window's area, that one window is returned.

    Parameters
    ----------
    seg : ndarray (H, W) int
    keep : ndarray of bool, shape (n_segments,)
    cfg : HMPConfig

    Returns
    -------
    list of ((y0, y1, x0, x1), ndarray of int)
        Each window with the kept segments it codes (every kept segment
        that occurs in ``seg`` in exactly one window); empty when none occurs.
    """

    keep = np.asarray(keep, bool)
    boxes = []
    for i, sl in enumerate(find_objects(np.asarray(seg) + 1, max_label=len(keep))):
        if sl is None or not keep[i]:
            continue
        ys, xs = sl
        boxes.append((list(_padded_box(ys.start, ys.stop, xs.start, xs.stop, seg.shape, cfg)), [i]))
    merged = True
    while merged:
        merged = False
        out = []
        for b, ids in boxes:
            for j, (c, cids) in enumerate(out):
                if b[0] < c[1] and c[0] < b[1] and b[2] < c[3] and c[2] < b[3]:
                    out[j] = ([min(b[0], c[0]), max(b[1], c[1]), min(b[2], c[2]), max(b[3], c[3])], cids + ids)
                    merged = True
                    break
            else:
                out.append((b, ids))
        boxes = out
    if not boxes:
        return []
    # the bounding box of the padded boxes is roi_window's single window
    one = (min(b[0] for b, _ in boxes), max(b[1] for b, _ in boxes),
           min(b[2] for b, _ in boxes), max(b[3] for b, _ in boxes))
    area = sum((b[1] - b[0]) * (b[3] - b[2]) for b, _ in boxes)
    if len(boxes) == 1 or area >= (one[1] - one[0]) * (one[3] - one[2]):
        return [(one, np.sort(np.concatenate([np.asarray(ids) for _, ids in boxes])))]
    return [(tuple(int(v) for v in b), np.sort(np.asarray(ids))) for b, ids in boxes]
