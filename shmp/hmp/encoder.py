"""The M-HMP encoder: a scikit-learn estimator over the steps of :mod:`shmp.hmp`.

It holds the parameters and the fitted dictionaries; the work is done by
:mod:`shmp.hmp.learning` (``fit``), :mod:`shmp.hmp.coding` (``encode``) and
:mod:`shmp.hmp.state` (``get_state`` / ``from_state``).
"""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.utils import check_random_state
from tqdm.auto import tqdm

from shmp.core.errors import ConfigError

from .coding import encode_frame, make_coders, output_layout, roi_windows, select_columns
from .config import HMPConfig, get_architecture
from .learning import first_frame_kinds, fit_layer, frame_source
from .maps import as_maps, check_segments, frame_inputs
from .parallel import per_kind
from .state import encoder_state, read_state

__all__ = ["HMPEncoder"]


def _resolve_config(config, architecture, n_patches=None) -> HMPConfig:
    """The :class:`HMPConfig` an encoder runs: ``config`` if given, else the named
    ``architecture``; ``n_patches`` (if not None) replaces ``layer1.n_samples``.

    Raises
    ------
    ConfigError
        ``config`` not an HMPConfig, an unknown architecture, or a bad ``n_patches``.
    """
    if config is not None:
        if not isinstance(config, HMPConfig):
            raise ConfigError(f"config must be an HMPConfig, got {type(config).__name__}")
        cfg = config
    else:
        cfg = get_architecture(architecture)
    if n_patches is not None:
        if not isinstance(n_patches, (int, np.integer)) or n_patches < 1:
            raise ConfigError(f"n_patches must be a positive integer, got {n_patches!r}")
        cfg = cfg.with_n_patches(int(n_patches))
    return cfg


class HMPEncoder(TransformerMixin, BaseEstimator):
    """M-HMP features of raw RGB-D feature maps, max-pooled per superpixel.

    Parameters
    ----------
    architecture : {"thesis", "demo", "tiny"}, default="thesis"
        Named architecture (:data:`~shmp.hmp.ARCHITECTURES`); ignored when
        ``config`` is given.
    kinds : sequence of str, optional
        Raw feature kinds to code, in output order (default: every kind of the
        first fit frame, in :data:`shmp.core.features.RAW_FEATURE_KINDS` order).
    config : HMPConfig, optional
        Full architecture (overrides ``architecture``).
    n_patches : int, optional
        Layer-1 training patches per kind (overrides the architecture's
        ``layer1.n_samples``; the thesis samples ~1,000,000).
    random_state : int, RandomState or None
        One seed for patch sampling, crops and K-SVD.
    progress : bool, default=False
        Show tqdm bars over frames while fitting.
    n_jobs : int, optional
        Numba threads for the sparse coding (None: all).
    preset : str, optional
        Alias of ``architecture`` (the name shmp's ``--preset`` option,
        :class:`shmp.SHMP`'s ``hmp_preset`` and the model file's ``"preset"``
        key use); when given it wins, and an ``architecture`` other than the
        default must agree with it.

    Attributes
    ----------
    config_ : HMPConfig
    kinds_ : tuple of str
    channels_ : dict of str to int
    dictionaries_ : dict of (kind, layer) to ndarray (n_atoms, n_features) float32
    feature_slices_ : dict of (kind, path, layer) to slice
        Columns of each block of the output (see :mod:`shmp.hmp`).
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
    2400 values, so 1M of them would take 9.6 GB (the ``"thesis"``
    architecture uses 50,000 at layer 2 and 20,000 at layer 3; configurable).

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

    def __init__(self, architecture="thesis", kinds=None, config=None, n_patches=None,
                 random_state=None, progress=False, n_jobs=None, *, preset=None):
        self.architecture = architecture
        self.kinds = kinds
        self.config = config
        self.n_patches = n_patches
        self.random_state = random_state
        self.progress = progress
        self.n_jobs = n_jobs
        self.preset = preset

    # ----------------------------------------------------------- configuration
    def _architecture_name(self):
        """``architecture``, or its alias ``preset`` when that is given."""
        return self.architecture if self.preset is None else self.preset

    def _resolve_config(self) -> HMPConfig:
        if self.preset is not None and self.architecture not in ("thesis", self.preset):
            raise ConfigError(f"architecture={self.architecture!r} and its alias "
                              f"preset={self.preset!r} disagree")
        return _resolve_config(self.config, self._architecture_name(), self.n_patches)

    def _per_kind(self, fn, kinds):
        return per_kind(fn, kinds, self.n_jobs, self.channels_)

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
        source = frame_source(maps_list)
        rng = check_random_state(self.random_state)
        kinds, channels = first_frame_kinds(source, self.kinds)
        self.config_, self.kinds_, self.channels_ = cfg, kinds, channels
        self.dictionaries_ = {}
        for li in range(cfg.n_layers):
            learned = fit_layer(source, li, cfg, kinds, channels, self._coders(), rng, self._per_kind,
                                progress=self.progress)
            for k, D in learned.items():
                self.dictionaries_[(k, li + 1)] = D
        self._finish()
        return self

    def _coders(self):
        """Coders of the dictionaries learned so far (rebuilt when their number changes)."""
        if getattr(self, "_coders_cache", None) is None or self._coders_cache[0] != len(self.dictionaries_):
            self._coders_cache = (len(self.dictionaries_), make_coders(self.dictionaries_, self.config_))
        return self._coders_cache[1]

    def _finish(self):
        """Output layout from the fitted dictionaries."""
        slices, names, n = output_layout(self.kinds_, self.dictionaries_, self.config_.paths)
        self.feature_slices_ = slices
        self.feature_names_out_ = np.asarray(names, dtype=object)
        self.n_features_out_ = n
        self._coders_cache = None

    def _check_fitted(self):
        if not hasattr(self, "dictionaries_"):
            raise ConfigError("HMPEncoder is not fitted: call fit (or from_state) first")

    # ---------------------------------------------------------------- encoding
    def encode(self, maps, segments, keep=None):
        """Pooled M-HMP features of the superpixels of one frame.

        Parameters
        ----------
        maps : dict of str to ndarray (H, W, C) float32, or Frame
            Raw feature maps of every kind in ``kinds_``.
        segments : ndarray (H, W) of int
            Superpixel labels ``0 .. n_segments - 1``.
        keep : ndarray of bool, shape (n_segments,), optional
            Code only these segments (e.g. those touching a region of
            interest): in the windows of the frame that hold them and their
            receptive fields, one per cluster of nearby kept segments
            (:func:`~shmp.hmp.coding.roi_windows`), only the positions whose
            codes reach them are coded
            (:func:`~shmp.hmp.coding.needed_positions`); their rows are those
            of the whole frame, and the other rows are zero.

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
        maps = as_maps(maps, self.kinds_)
        seg = check_segments(segments)
        inputs = frame_inputs(maps, self.kinds_, self.channels_, seg.shape)
        n_seg = int(seg.max()) + 1
        if keep is None:
            return encode_frame(inputs, seg, n_seg, self.config_, self._coders(),
                                self.feature_slices_, self.n_features_out_, self._per_kind)
        keep = np.asarray(keep, dtype=bool)
        if keep.shape != (n_seg,):
            raise ConfigError(f"keep must be a boolean per segment, shape ({n_seg},), got {keep.shape}")
        out = np.zeros((n_seg, self.n_features_out_), dtype=np.float32)
        for (y0, y1, x0, x1), ids in roi_windows(seg, keep, self.config_):
            sub = {k: v[y0:y1, x0:x1] for k, v in inputs.items()}
            X = encode_frame(sub, seg[y0:y1, x0:x1], n_seg, self.config_, self._coders(),
                             self.feature_slices_, self.n_features_out_, self._per_kind, keep=keep)
            out[ids] = X[ids]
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
        return select_columns(self.feature_slices_, kinds, paths, layers)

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
            parameters (the architecture under the key ``"preset"``).
        """
        self._check_fitted()
        return encoder_state(self)

    @classmethod
    def from_state(cls, arrays, meta, prefix: str = "") -> "HMPEncoder":
        """Rebuild a fitted encoder from :meth:`get_state`'s output.

        ``prefix`` is how the arrays are named where they are stored
        (``"hmp/"`` in an SHMP model file), for the messages.

        Raises
        ------
        ModelFileError
            Another format or version, or dictionaries missing, of the wrong
            dtype or shape (:func:`~shmp.hmp.state.read_state`).
        """
        cfg, kinds, channels, params, dictionaries = read_state(arrays, meta, prefix)
        enc = cls(config=cfg, **params)
        enc.config_, enc.kinds_, enc.channels_, enc.dictionaries_ = cfg, kinds, channels, dictionaries
        enc._finish()
        return enc
