"""Multipath hierarchical matching pursuit (M-HMP) features pooled per superpixel.

Thesis sections 2.4 and 2.7.1 (eq. 2.2), after Bo, Ren and Fox, "Unsupervised
feature learning for RGB-D based object recognition" (ISER 2012) and
"Multipath sparse coding using hierarchical matching pursuit" (CVPR 2013).

For every raw feature map (rgb, gray, depth, normal, curvature; see
:func:`shmp.geometry.raw_feature_maps`) two paths of sparse-coding layers run:

* layer 1: dense 5x5 patches, the mean of each channel removed, coded by
  Batch-OMP (sparsity 4) on a K-SVD dictionary of 75 atoms (1-channel maps)
  or 150 atoms (multi-channel maps); absolute codes; 4x4 max-pooling
  (non-overlapping).
* path P1, layer 2: 4x4 neighbourhoods of the pooled layer-1 codes,
  contrast-normalised ``x / max(||x||, 0.1)``, coded on 1000 atoms with
  sparsity 10 (receptive field 16x16 pixels in the thesis's words).
* path P2: P1's two layers, then 3x3 max-pooling of the layer-2 codes and 3x3
  neighbourhoods of them (contrast-normalised) coded by a layer 3
  (1000 atoms, sparsity 10 by default; receptive field 36x36 pixels).

Per superpixel, the absolute codes of each pooled layer are max-pooled over
the segment's positions at that layer's resolution (eq. 2.2's codes "max-pooled
within each superpixel", section 2.4).

Output layout
-------------
For each kind, in the encoder's kind order, three blocks (columns listed by
``feature_slices_[(kind, path, layer)]``):

=========================  =========================  =========================
key                        what                       width (``"thesis"``)
=========================  =========================  =========================
``(kind, "P1", 1)``        layer-1 codes (both paths  75 (1 channel) or 150
                           share layer 1)
``(kind, "P1", 2)``        layer-2 codes: P1's top    1000
                           layer (and P2's second)
``(kind, "P2", 3)``        layer-3 codes: P2's top    1000
=========================  =========================  =========================

With the thesis's *All* kinds (gray, depth, normal, curvature) that is
75 + 75 + 150 + 150 + 4 x 2000 = 8450 columns; the thesis reports "a 4600
dimensional feature" without its layout. Its number matches 4 x (1000 + 150):
one 1000-atom top layer per kind plus the layer-1 codes. We keep both paths'
top layers (P2 is what the thesis adds over single-path HMP, section 2.4: "we
use features from two-layer and three-layer architectures") and the layer-1
codes (cheap, and the finest scale a superpixel smaller than a 16x16 field
has); selecting the ``(kind, "P1", 1)`` and ``(kind, "P1", 2)`` columns gives
a 4450-column P1 feature close to the thesis's size. Feature ablations pick
columns with :meth:`HMPEncoder.columns`.

Grids and superpixels
---------------------
Patches and neighbourhoods are taken at "valid" positions (no padding). Each
layer's positions have a receptive-field centre in pixel coordinates,
``origin + step * i``; a superpixel label image is mapped to a layer's grid by
the label at the rounded centre. A segment that covers no position of a coarse
layer takes the position nearest its centroid.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numba
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.utils import check_random_state
from tqdm.auto import tqdm

from . import _hmp_kernels
from .errors import ConfigError, ModelFileError
from .sparse import _kernels as _sparse_kernels
from .sparse.ksvd import Reservoir, ksvd
from .sparse.omp import _batch_omp_compact_checked, _numba_threads

__all__ = ["LayerConfig", "HMPConfig", "PRESETS", "get_preset", "HMPEncoder"]

_STATE_FORMAT = "shmp.hmp.HMPEncoder"
_STATE_VERSION = 1


# --------------------------------------------------------------------------- config
@dataclass(frozen=True)
class LayerConfig:
    """One sparse-coding layer.

    Parameters
    ----------
    patch_size : int
        Side of the square patch (layer 1, pixels) or neighbourhood (upper
        layers, cells of the pooled grid below).
    n_atoms : int
        Dictionary size (for multi-channel raw maps at layer 1, see
        ``n_atoms_multi``).
    n_nonzero_coefs : int
        Batch-OMP sparsity.
    pool_size : int or None
        Non-overlapping max-pooling cell after this layer (None: top layer).
    stride : int
        Step between patches on the input grid.
    n_atoms_multi : int or None
        Dictionary size when the raw map has several channels (layer 1 only;
        None: ``n_atoms``).
    n_samples : int
        Patches sampled (reservoir) from the fit frames for K-SVD.
    n_iter : int
        K-SVD iterations.
    """

    patch_size: int
    n_atoms: int
    n_nonzero_coefs: int
    pool_size: int | None = None
    stride: int = 1
    n_atoms_multi: int | None = None
    n_samples: int = 100_000
    n_iter: int = 10

    def __post_init__(self):
        for name in ("patch_size", "n_atoms", "n_nonzero_coefs", "stride", "n_samples"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                raise ConfigError(f"LayerConfig.{name} must be a positive integer, got {v!r}")
        if not isinstance(self.n_iter, (int, np.integer)) or self.n_iter < 0:
            raise ConfigError(f"LayerConfig.n_iter must be >= 0, got {self.n_iter!r}")
        for name in ("pool_size", "n_atoms_multi"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, (int, np.integer)) or v < 1):
                raise ConfigError(f"LayerConfig.{name} must be None or a positive integer, got {v!r}")

    def atoms_for(self, n_channels: int) -> int:
        """Dictionary size for an input of ``n_channels`` channels."""
        if n_channels > 1 and self.n_atoms_multi is not None:
            return int(self.n_atoms_multi)
        return int(self.n_atoms)


@dataclass(frozen=True)
class HMPConfig:
    """Architecture of the two HMP paths (thesis section 2.7.1).

    Parameters
    ----------
    layer1, layer2, layer3 : LayerConfig
        Layer 1 (raw patches), layer 2 (P1's top) and layer 3 (P2's top).
        ``layer1.pool_size`` and ``layer2.pool_size`` (used by P2 only) must be
        set.
    paths : tuple of str
        ``("P1", "P2")`` or ``("P1",)`` (two layers only).
    min_norm : float
        Contrast normalisation ``x / max(||x||, min_norm)`` of upper-layer
        inputs.
    upper_crop : int or None
        Side (pixels) of the random crops on which the lower layers are run
        to sample upper-layer training inputs in ``fit`` (None: whole frames).
    crops_per_frame : int
        Crops per fit frame when ``upper_crop`` is set.
    """

    layer1: LayerConfig
    layer2: LayerConfig
    layer3: LayerConfig
    paths: tuple = ("P1", "P2")
    min_norm: float = 0.1
    upper_crop: int | None = None
    crops_per_frame: int = 4

    def __post_init__(self):
        object.__setattr__(self, "paths", tuple(self.paths))
        if self.paths not in (("P1", "P2"), ("P1",)):
            raise ConfigError(f"paths must be ('P1', 'P2') or ('P1',), got {self.paths!r}")
        if self.layer1.pool_size is None:
            raise ConfigError("layer1.pool_size must be set (HMP pools layer-1 codes)")
        if "P2" in self.paths and self.layer2.pool_size is None:
            raise ConfigError("layer2.pool_size must be set for path P2")
        if not self.min_norm > 0:
            raise ConfigError(f"min_norm must be > 0, got {self.min_norm!r}")
        if self.upper_crop is not None and (not isinstance(self.upper_crop, int) or self.upper_crop < 8):
            raise ConfigError(f"upper_crop must be None or an integer >= 8, got {self.upper_crop!r}")
        if not isinstance(self.crops_per_frame, int) or self.crops_per_frame < 1:
            raise ConfigError(f"crops_per_frame must be a positive integer, got {self.crops_per_frame!r}")

    @property
    def n_layers(self) -> int:
        return 3 if "P2" in self.paths else 2

    def layers(self) -> tuple[LayerConfig, ...]:
        return (self.layer1, self.layer2, self.layer3)[: self.n_layers]

    def to_dict(self) -> dict:
        """JSON-serialisable form (inverse of :meth:`from_dict`)."""
        d = dataclasses.asdict(self)
        d["paths"] = list(self.paths)
        return d

    @classmethod
    def from_dict(cls, d: Mapping) -> "HMPConfig":
        try:
            d = dict(d)
            for k in ("layer1", "layer2", "layer3"):
                d[k] = LayerConfig(**d[k])
            d["paths"] = tuple(d.get("paths", ("P1", "P2")))
            return cls(**d)
        except (TypeError, KeyError) as e:
            raise ConfigError(f"not an HMPConfig: {e}") from None

    def with_n_patches(self, n_patches: int) -> "HMPConfig":
        """The same architecture with ``n_patches`` layer-1 training patches."""
        return dataclasses.replace(self, layer1=dataclasses.replace(self.layer1, n_samples=int(n_patches)))


#: Named architectures. ``"thesis"``: section 2.7.1 / Bo et al.'s defaults
#: (about 1M layer-1 patches; upper layers sample fewer, see Notes of
#: :class:`HMPEncoder`). ``"demo"``: small dictionaries and strided patches so
#: a 640x480 frame with 4 kinds encodes well under a second on 2 cores.
#: ``"tiny"``: tests on 160x120 maps (seconds).
PRESETS: dict[str, HMPConfig] = {
    "thesis": HMPConfig(
        layer1=LayerConfig(5, 75, 4, pool_size=4, n_atoms_multi=150, n_samples=1_000_000, n_iter=10),
        layer2=LayerConfig(4, 1000, 10, pool_size=3, n_samples=50_000, n_iter=10),
        layer3=LayerConfig(3, 1000, 10, pool_size=None, n_samples=20_000, n_iter=10),
        upper_crop=128, crops_per_frame=4,
    ),
    "demo": HMPConfig(
        layer1=LayerConfig(5, 24, 3, pool_size=2, stride=2, n_atoms_multi=48, n_samples=200_000, n_iter=5),
        layer2=LayerConfig(4, 128, 4, pool_size=2, stride=2, n_samples=20_000, n_iter=5),
        layer3=LayerConfig(3, 128, 4, pool_size=None, n_samples=10_000, n_iter=5),
        upper_crop=128, crops_per_frame=3,
    ),
    "tiny": HMPConfig(
        layer1=LayerConfig(5, 8, 2, pool_size=4, n_atoms_multi=12, n_samples=4000, n_iter=3),
        layer2=LayerConfig(4, 16, 3, pool_size=3, n_samples=1500, n_iter=3),
        layer3=LayerConfig(3, 16, 3, pool_size=None, n_samples=400, n_iter=3),
    ),
}


def get_preset(name: str) -> HMPConfig:
    """The :class:`HMPConfig` of a named preset (``"thesis"``, ``"demo"``, ``"tiny"``)."""
    try:
        return PRESETS[name]
    except (KeyError, TypeError):
        raise ConfigError(f"unknown HMP preset {name!r}; choose one of {sorted(PRESETS)}") from None


# --------------------------------------------------------------------------- layers
def _preprocess(patches, first: bool, min_norm: float):
    """Flatten (m, C, s, s) patches to float32 rows.

    Layer 1: remove each channel's patch mean (thesis 2.7.1, "normalize the
    brightness of patches by subtracting their mean"). Upper layers: contrast
    normalisation ``x / max(||x||, min_norm)`` (Bo et al. 2013).
    """
    p = np.asarray(patches, dtype=np.float32)
    m = p.shape[0]
    if first:
        p = p - p.mean(axis=(2, 3), keepdims=True, dtype=np.float32)
        return np.ascontiguousarray(p.reshape(m, -1))
    X = np.ascontiguousarray(p.reshape(m, -1))
    nrm = np.sqrt(np.einsum("ij,ij->i", X, X))
    X /= np.maximum(nrm, np.float32(min_norm))[:, None]
    return X


def _positions(h, w, s, st):
    ph = (h - s) // st + 1 if h >= s else 0
    pw = (w - s) // st + 1 if w >= s else 0
    return ph, pw


def _windows(inp, s, st):
    """View (ph, pw, C, s, s) of the patches of ``inp`` (h, w, C)."""
    return sliding_window_view(inp, (s, s), axis=(0, 1))[::st, ::st]


class _Dict:
    """A dictionary ready for coding: atoms, Gram, sparsity, padded transpose."""

    __slots__ = ("D", "G", "T", "DT")

    def __init__(self, D, T):
        self.D = np.ascontiguousarray(D, dtype=np.float32)
        self.G = self.D @ self.D.T
        self.T = int(min(T, self.D.shape[0]))
        self.DT = np.ascontiguousarray(self.D.T)


def _code_layer(inp, s, st, dic: _Dict, first, min_norm, q, seg_grid, n_seg, extra, n_jobs):
    """Code every patch of ``inp`` and max-pool |codes| into cells and segments.

    One kernel pass over the whole position grid cuts, preprocesses and codes
    the patches block by block (:func:`shmp._hmp_kernels.code_patches`; only
    the compact codes of the grid are held), then one pass pools them.

    Returns (pooled (ph//q, pw//q, K) float32 or None, seg_out (n_seg, K) or None).
    """
    h, w = inp.shape[:2]
    K = dic.D.shape[0]
    ph, pw = _positions(h, w, s, st)
    pooled = np.zeros((ph // q, pw // q, K) if q else (0, 0, K), dtype=np.float32)
    seg_out = np.zeros((n_seg, K) if seg_grid is not None else (0, K), dtype=np.float32)
    if ph == 0 or pw == 0:
        return (pooled if q else None), (seg_out if seg_grid is not None else None)
    inp = np.ascontiguousarray(inp, dtype=np.float32)
    with _numba_threads(n_jobs):
        idx, coef = _hmp_kernels.code_patches(inp, s, st, 0, ph, pw, first, min_norm,
                                              dic.DT, dic.G, dic.T)
        segb = (np.ascontiguousarray(seg_grid.ravel()) if seg_grid is not None
                else np.empty(0, dtype=np.int32))
        _hmp_kernels.pool_band(idx, coef, 0, pw, q or 0, pooled, segb, seg_out)
    if seg_grid is not None and extra is not None and len(extra[0]):
        pos, segs = extra
        X = _preprocess(_windows(inp, s, st)[pos // pw, pos % pw], first, min_norm)
        idx, coef = _batch_omp_compact_checked(X, dic.D, dic.G, dic.T, n_jobs=n_jobs)
        dummy = np.zeros((0, 0, K), dtype=np.float32)
        _hmp_kernels.pool_band(idx, coef, 0, max(1, len(pos)), 0, dummy,
                               np.ascontiguousarray(segs, dtype=np.int32), seg_out)
    return (pooled if q else None), (seg_out if seg_grid is not None else None)


def _segment_grid(labels, n_seg, origin, step, ph, pw, centroids):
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


def _geometry(cfg: HMPConfig):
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


# --------------------------------------------------------------------------- encoder
def _as_maps(item, kinds):
    """A frame's dict of maps (computing them from a Frame if needed)."""
    if isinstance(item, Mapping):
        return item
    from .data.frame import Frame

    if isinstance(item, Frame):
        from .geometry import raw_feature_maps

        return raw_feature_maps(item, kinds)
    raise ConfigError(f"expected a dict of raw feature maps (or a Frame), got {type(item).__name__}")


def _get_map(maps, kind, channels=None):
    if kind not in maps:
        raise ConfigError(f"raw feature map {kind!r} missing (maps given: {sorted(maps)})")
    a = np.asarray(maps[kind])
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3 or not np.issubdtype(a.dtype, np.number):
        raise ConfigError(f"raw feature map {kind!r} must be a numeric HxW or HxWxC array, got shape {a.shape}")
    if channels is not None and a.shape[2] != channels:
        raise ConfigError(f"raw feature map {kind!r} has {a.shape[2]} channels, the encoder was fit on {channels}")
    a = np.ascontiguousarray(a, dtype=np.float32)
    if not np.isfinite(a).all():
        a = np.nan_to_num(a, nan=0.0, posinf=0.0, neginf=0.0)
    return a


class HMPEncoder(TransformerMixin, BaseEstimator):
    """M-HMP features of raw RGB-D feature maps, max-pooled per superpixel.

    Parameters
    ----------
    preset : {"thesis", "demo", "tiny"}, default="thesis"
        Named architecture (:data:`PRESETS`); ignored when ``config`` is given.
    kinds : sequence of str, optional
        Raw feature kinds to code, in output order (default: every kind of the
        first fit frame, in :data:`shmp.geometry.RAW_FEATURE_KINDS` order).
    config : HMPConfig, optional
        Full architecture (overrides ``preset``).
    n_patches : int, optional
        Layer-1 training patches per kind (overrides the preset's
        ``layer1.n_samples``; the thesis samples ~1,000,000).
    random_state : int, RandomState or None
        One seed for patch sampling, crops and K-SVD.
    progress : bool, default=False
        Show tqdm bars over frames while fitting.
    n_jobs : int, optional
        Numba threads for the sparse coding (None: all).

    Attributes
    ----------
    config_ : HMPConfig
    kinds_ : tuple of str
    channels_ : dict of str to int
    dictionaries_ : dict of (kind, layer) to ndarray (n_atoms, n_features) float32
    feature_slices_ : dict of (kind, path, layer) to slice
        Columns of each block of the output (see the module docstring).
    feature_names_out_ : ndarray of str
        ``"kind/path/L<layer>/<atom>"`` for every output column.
    n_features_out_ : int

    Notes
    -----
    ``fit`` passes over the frames once per layer (so ``maps_list`` must be a
    sequence, a re-iterable object, or a callable returning a fresh
    iterator): layer-1 patches are reservoir-sampled from whole frames; the
    inputs of layer 2 (and 3) are sampled from the lower layers' codes of
    ``crops_per_frame`` random crops of ``upper_crop`` pixels per frame (whole
    frames when None). Only the kept samples are ever built; the dense codes
    of a frame are never all held. Upper layers sample fewer inputs than the
    thesis's "approximately 1,000,000 patches": a 4x4x150 neighbourhood has
    2400 values, so 1M of them would take 9.6 GB (the ``"thesis"`` preset uses
    50,000 at layer 2 and 20,000 at layer 3; configurable).

    Dictionaries are learned only from the maps given to ``fit``, so a
    protocol that fits on training frames never sees test data.

    References
    ----------
    .. [1] L. Bo, X. Ren, D. Fox, "Unsupervised feature learning for RGB-D
       based object recognition", ISER 2012.
    .. [2] L. Bo, X. Ren, D. Fox, "Multipath sparse coding using hierarchical
       matching pursuit", CVPR 2013.
    .. [3] A. Myers, "From form to function", thesis, sections 2.4 and 2.7.1.
    """

    def __init__(self, preset="thesis", kinds=None, config=None, n_patches=None,
                 random_state=None, progress=False, n_jobs=None):
        self.preset = preset
        self.kinds = kinds
        self.config = config
        self.n_patches = n_patches
        self.random_state = random_state
        self.progress = progress
        self.n_jobs = n_jobs

    # ----------------------------------------------------------- configuration
    def _resolve_config(self) -> HMPConfig:
        if self.config is not None:
            if not isinstance(self.config, HMPConfig):
                raise ConfigError(f"config must be an HMPConfig, got {type(self.config).__name__}")
            cfg = self.config
        else:
            cfg = get_preset(self.preset)
        if self.n_patches is not None:
            if not isinstance(self.n_patches, (int, np.integer)) or self.n_patches < 1:
                raise ConfigError(f"n_patches must be a positive integer, got {self.n_patches!r}")
            cfg = cfg.with_n_patches(int(self.n_patches))
        return cfg

    @staticmethod
    def _frame_source(maps_list) -> Callable[[], Iterable]:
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

    def _resolve_kinds(self, first_maps):
        if self.kinds is not None:
            kinds = [self.kinds] if isinstance(self.kinds, str) else list(self.kinds)
            if not kinds or len(set(kinds)) != len(kinds):
                raise ConfigError(f"kinds must be distinct raw feature kinds, got {self.kinds!r}")
            return tuple(str(k) for k in kinds)
        try:
            from .geometry import RAW_FEATURE_KINDS
        except ImportError:  # pragma: no cover - geometry is part of shmp
            RAW_FEATURE_KINDS = ()
        known = [k for k in RAW_FEATURE_KINDS if k in first_maps]
        return tuple(known + sorted(k for k in first_maps if k not in known))

    # ------------------------------------------------------------------ fitting
    def fit(self, maps_list, y=None):
        """Learn every kind's dictionaries (K-SVD, layer by layer) from ``maps_list``.

        Parameters
        ----------
        maps_list : sequence of dict, re-iterable, or callable returning an iterator
            One dict per frame, kind -> float32 array (H, W, C) (or Frames,
            whose maps :func:`shmp.geometry.raw_feature_maps` computes).
        y : ignored

        Returns
        -------
        self

        Raises
        ------
        ConfigError
            Bad parameters, a one-shot iterator, missing kinds, or too few
            patches (frames smaller than a layer's receptive field).
        """
        cfg = self._resolve_config()
        source = self._frame_source(maps_list)
        rng = check_random_state(self.random_state)
        first = next(iter(source()), None)
        if first is None:
            raise ConfigError("fit needs at least one frame of raw feature maps")
        kinds_arg = list(self.kinds) if isinstance(self.kinds, (list, tuple)) else self.kinds
        first = _as_maps(first, kinds_arg or ("rgb", "gray", "depth", "normal", "curvature"))
        kinds = self._resolve_kinds(first)
        channels = {k: _get_map(first, k).shape[2] for k in kinds}
        self.config_, self.kinds_, self.channels_ = cfg, kinds, channels
        self.dictionaries_ = {}
        layers = cfg.layers()
        for li, L in enumerate(layers):
            seed_res, seed_crop, seed_ksvd = rng.randint(0, 2**31 - 1, size=3)
            reservoirs = {k: Reservoir(L.n_samples, int(seed_res) + i) for i, k in enumerate(kinds)}
            crop_rng = np.random.RandomState(seed_crop)
            desc = f"HMP layer {li + 1}: sampling"
            for item in tqdm(source(), desc=desc, unit="frame", disable=not self.progress, leave=False):
                maps = _as_maps(item, kinds)
                arrays = {k: _get_map(maps, k, channels[k]) for k in kinds}
                self._offer_frame(arrays, li, reservoirs, crop_rng)
            samples = {}
            for k in kinds:
                res = reservoirs[k]
                if res.seen == 0:
                    raise ConfigError(
                        f"no layer-{li + 1} patches for {k!r}: the fit frames are smaller than the "
                        f"layer's receptive field")
                S = res.sample()
                S = S[np.einsum("ij,ij->i", S, S) > 0]
                samples[k] = S if S.shape[0] else res.sample()  # all flat: learn from zeros

            def learn(k, n_jobs, li=li, L=L, seed=int(seed_ksvd), samples=samples):
                n_atoms = L.atoms_for(channels[k]) if li == 0 else L.n_atoms
                D, _ = ksvd(samples[k], n_atoms, L.n_nonzero_coefs, n_iter=L.n_iter,
                            random_state=seed + kinds.index(k), n_jobs=n_jobs)
                return np.ascontiguousarray(D, dtype=np.float32)

            for k, D in zip(kinds, self._per_kind(learn, kinds)):
                self.dictionaries_[(k, li + 1)] = D
        self._finish()
        return self

    def _offer_frame(self, arrays, li, reservoirs, crop_rng):
        """Offer the layer-``li`` candidate inputs of one frame to the reservoirs."""
        cfg = self.config_
        layers = cfg.layers()
        L = layers[li]
        H, W = next(iter(arrays.values())).shape[:2]
        if li == 0 or cfg.upper_crop is None or (H <= cfg.upper_crop and W <= cfg.upper_crop):
            boxes = [(0, 0, H, W)]
        else:
            c = cfg.upper_crop
            ch, cw = min(c, H), min(c, W)
            boxes = [(int(crop_rng.randint(0, H - ch + 1)), int(crop_rng.randint(0, W - cw + 1)), ch, cw)
                     for _ in range(cfg.crops_per_frame)]
        dicts = self._coders() if li else None
        for (y0, x0, h, w) in boxes:
            def offer(k, n_jobs, y0=y0, x0=x0, h=h, w=w):
                inp = arrays[k][y0:y0 + h, x0:x0 + w]
                for lj in range(li):  # lower layers, pooled
                    Lj = layers[lj]
                    inp, _ = _code_layer(inp, Lj.patch_size, Lj.stride, dicts[(k, lj + 1)], lj == 0,
                                         cfg.min_norm, Lj.pool_size, None, 0, None, n_jobs)
                ph, pw = _positions(inp.shape[0], inp.shape[1], L.patch_size, L.stride)
                if ph == 0 or pw == 0:
                    return
                win = _windows(inp, L.patch_size, L.stride)
                reservoirs[k].offer_lazy(
                    ph * pw, lambda ii: _preprocess(win[ii // pw, ii % pw], li == 0, cfg.min_norm))

            self._per_kind(offer, self.kinds_)

    def _per_kind(self, fn, kinds):
        """``[fn(k, n_jobs) for k in kinds]``, the kinds spread over threads.

        Each kind's work is independent and seeded on its own, so the result
        does not depend on the schedule. With several numba threads and kinds,
        one kind per thread on one core each (``n_jobs=1``, BLAS held to one
        thread): a frame's layers are too small to share the cores well.
        """
        with _numba_threads(self.n_jobs):
            n_workers = min(numba.get_num_threads(), len(kinds))
        try:  # numba's workqueue layer must not be entered from two threads at once
            if numba.threading_layer() == "workqueue":
                n_workers = 1
        except ValueError:  # no parallel kernel has run yet: the layer is not chosen
            pass
        if n_workers <= 1:
            return [fn(k, self.n_jobs) for k in kinds]

        def run(k):
            with _numba_threads(1):
                return fn(k, 1)

        cost = {k: self.channels_.get(k, 1) + 1 for k in kinds}
        order = sorted(range(len(kinds)), key=lambda i: -cost[kinds[i]])
        with _sparse_kernels.blas_single_thread(), ThreadPoolExecutor(n_workers) as ex:
            futures = {i: ex.submit(run, kinds[i]) for i in order}
            return [futures[i].result() for i in range(len(kinds))]

    def _coders(self):
        cfg = self.config_
        layers = cfg.layers()
        if getattr(self, "_coders_cache", None) is None or self._coders_cache[0] != len(self.dictionaries_):
            c = {key: _Dict(D, layers[key[1] - 1].n_nonzero_coefs) for key, D in self.dictionaries_.items()}
            self._coders_cache = (len(self.dictionaries_), c)
        return self._coders_cache[1]

    def _finish(self):
        """Output layout from the fitted dictionaries."""
        cfg = self.config_
        slices, names = {}, []
        start = 0
        blocks = [("P1", 1), ("P1", 2)] + ([("P2", 3)] if "P2" in cfg.paths else [])
        for k in self.kinds_:
            for path, layer in blocks:
                n = self.dictionaries_[(k, layer)].shape[0]
                slices[(k, path, layer)] = slice(start, start + n)
                names.extend(f"{k}/{path}/L{layer}/{a}" for a in range(n))
                start += n
        self.feature_slices_ = slices
        self.feature_names_out_ = np.asarray(names, dtype=object)
        self.n_features_out_ = start
        self._coders_cache = None

    def _check_fitted(self):
        if not hasattr(self, "dictionaries_"):
            raise ConfigError("HMPEncoder is not fitted: call fit (or from_state) first")

    # ---------------------------------------------------------------- encoding
    def encode(self, maps, segments):
        """Pooled M-HMP features of the superpixels of one frame.

        Parameters
        ----------
        maps : dict of str to ndarray (H, W, C) float32, or Frame
            Raw feature maps of every kind in ``kinds_``.
        segments : ndarray (H, W) of int
            Superpixel labels ``0 .. n_segments - 1``.

        Returns
        -------
        X : ndarray of shape (n_segments, n_features_out_), float32
            Row i: max of the absolute codes over segment i's positions, per
            layer block (see ``feature_slices_``). A label that does not occur
            gets a zero row.

        Raises
        ------
        ConfigError
            Unfitted encoder, missing kinds, or maps and segments of
            different sizes or bad labels.
        """
        self._check_fitted()
        cfg = self.config_
        maps = _as_maps(maps, self.kinds_)
        seg = np.asarray(segments)
        if seg.ndim != 2 or not np.issubdtype(seg.dtype, np.integer):
            raise ConfigError(f"segments must be a 2-D integer label image, got {seg.dtype} {seg.shape}")
        if seg.size == 0 or seg.min() < 0:
            raise ConfigError("segments must be non-empty with labels >= 0")
        seg = seg.astype(np.int64, copy=False)
        n_seg = int(seg.max()) + 1
        cents = _hmp_kernels.centroids(seg, n_seg)
        geo = _geometry(cfg)
        layers = cfg.layers()
        dicts = self._coders()
        inputs = {}
        for k in self.kinds_:
            inp = _get_map(maps, k, self.channels_[k])
            if inp.shape[:2] != seg.shape:
                raise ConfigError(f"map {k!r} is {inp.shape[:2]} but segments are {seg.shape}")
            inputs[k] = inp
        # every kind's maps have the frame's size: one set of layer grids for all
        grids = []
        h, w = seg.shape
        for li, L in enumerate(layers):
            ph, pw = _positions(h, w, L.patch_size, L.stride)
            (o, t), _ = geo[li]
            grids.append(_segment_grid(seg, n_seg, o, t, ph, pw, cents))
            if L.pool_size:
                h, w = ph // L.pool_size, pw // L.pool_size
        out = np.zeros((n_seg, self.n_features_out_), dtype=np.float32)

        def encode_kind(k, n_jobs):
            inp = inputs[k]
            for li, L in enumerate(layers):
                grid, extra = grids[li]
                q = None if li == len(layers) - 1 else L.pool_size
                pooled, seg_out = _code_layer(inp, L.patch_size, L.stride, dicts[(k, li + 1)],
                                              li == 0, cfg.min_norm, q, grid, n_seg, extra,
                                              n_jobs)
                out[:, self.feature_slices_[(k, "P2" if li == 2 else "P1", li + 1)]] = seg_out
                if pooled is None:
                    break
                inp = pooled

        self._per_kind(encode_kind, self.kinds_)
        return out

    def transform(self, maps_list, segments_list=None):
        """Encode many frames: a list of (n_segments_i, n_features_out_) float32 arrays.

        Parameters
        ----------
        maps_list : iterable of dict (or Frames)
        segments_list : iterable of ndarray (H, W) int
            One label image per frame (required).
        """
        if segments_list is None:
            raise ConfigError("transform needs segments_list: one superpixel label image per frame")
        self._check_fitted()
        maps_list = list(maps_list) if not isinstance(maps_list, (list, tuple)) else maps_list
        segments_list = list(segments_list)
        if len(maps_list) != len(segments_list):
            raise ConfigError(f"{len(maps_list)} frames of maps but {len(segments_list)} segment images")
        it = tqdm(zip(maps_list, segments_list), total=len(maps_list), desc="HMP encode",
                  unit="frame", disable=not self.progress, leave=False)
        return [self.encode(m, s) for m, s in it]

    def fit_transform(self, maps_list, segments_list=None, **fit_params):
        """Fit on ``maps_list`` then encode it with ``segments_list``."""
        maps_list = list(maps_list) if not callable(maps_list) else list(maps_list())
        return self.fit(maps_list).transform(maps_list, segments_list)

    def columns(self, kinds=None, paths=None, layers=None) -> np.ndarray:
        """Output columns of the chosen kinds, paths and layers (None: all).

        ``columns(kinds=["depth"], layers=[1, 2])`` selects depth's layer-1 and
        P1 top-layer codes, for feature ablations.
        """
        self._check_fitted()
        sel = []
        for (k, p, l), sl in self.feature_slices_.items():
            if ((kinds is None or k in kinds) and (paths is None or p in paths)
                    and (layers is None or l in layers)):
                sel.append(np.arange(sl.start, sl.stop))
        return np.concatenate(sel) if sel else np.empty(0, dtype=np.int64)

    def get_feature_names_out(self, input_features=None):
        self._check_fitted()
        return self.feature_names_out_.copy()

    # ------------------------------------------------------------------ saving
    def get_state(self):
        """Fitted state as (arrays, meta), without pickle.

        Returns
        -------
        arrays : dict of str to ndarray
            ``"D/<kind>/L<layer>"``: float32 dictionaries.
        meta : dict
            JSON-serialisable: format, version, config, kinds, channels,
            parameters.
        """
        self._check_fitted()
        arrays = {f"D/{k}/L{l}": np.array(D, dtype=np.float32) for (k, l), D in self.dictionaries_.items()}
        rs = self.random_state if isinstance(self.random_state, (int, type(None))) else None
        meta = {
            "format": _STATE_FORMAT,
            "version": _STATE_VERSION,
            "config": self.config_.to_dict(),
            "kinds": list(self.kinds_),
            "channels": {k: int(c) for k, c in self.channels_.items()},
            "params": {"preset": self.preset, "n_patches": self.n_patches, "random_state": rs,
                       "kinds": None if self.kinds is None else list(self.kinds)},
        }
        json.dumps(meta)  # guarantee serialisable
        return arrays, meta

    @classmethod
    def from_state(cls, arrays, meta) -> "HMPEncoder":
        """Rebuild a fitted encoder from :meth:`get_state`'s output.

        Raises
        ------
        ModelFileError
            Another format or version, or dictionaries missing or of the wrong
            shape.
        """
        try:
            if meta.get("format") != _STATE_FORMAT or meta.get("version") != _STATE_VERSION:
                raise ModelFileError(None, f"not an HMP encoder state of version {_STATE_VERSION}: "
                                           f"format {meta.get('format')!r} version {meta.get('version')!r}")
            cfg = HMPConfig.from_dict(meta["config"])
            p = meta.get("params", {})
            enc = cls(preset=p.get("preset", "thesis"), kinds=p.get("kinds"), config=cfg,
                      n_patches=p.get("n_patches"), random_state=p.get("random_state"))
            enc.config_ = cfg
            enc.kinds_ = tuple(meta["kinds"])
            enc.channels_ = {k: int(meta["channels"][k]) for k in enc.kinds_}
        except (KeyError, TypeError, AttributeError, ConfigError) as e:
            raise ModelFileError(None, f"bad HMP encoder metadata: {e}") from None
        enc.dictionaries_ = {}
        layers = cfg.layers()
        for k in enc.kinds_:
            n_in = enc.channels_[k] * layers[0].patch_size ** 2
            for li, L in enumerate(layers):
                key = f"D/{k}/L{li + 1}"
                if key not in arrays:
                    raise ModelFileError(None, f"HMP encoder state lacks array {key!r}")
                D = np.asarray(arrays[key], dtype=np.float32)
                if D.ndim != 2 or D.shape[1] != n_in or not np.isfinite(D).all():
                    raise ModelFileError(None, f"array {key!r} has shape {D.shape}, expected (*, {n_in})")
                enc.dictionaries_[(k, li + 1)] = np.ascontiguousarray(D)
                n_in = D.shape[0] * (layers[li + 1].patch_size ** 2 if li + 1 < len(layers) else 0)
        enc._finish()
        return enc
