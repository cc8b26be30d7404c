"""Architecture of the HMP encoder: layers, paths and the named architectures.

Thesis section 2.7.1: a layer-1 dictionary on raw patches, then path P1 (one
upper layer) and path P2 (two upper layers) per raw feature kind. A
:class:`LayerConfig` holds one layer's patch, dictionary and pooling sizes;
an :class:`HMPConfig` the three layers and the paths; :data:`ARCHITECTURES`
names the ones shmp ships (``"thesis"``, ``"demo"``, ``"tiny"``).

The command line's ``--preset``, :class:`shmp.SHMP`'s ``hmp_preset`` and the
``"preset"`` key of a model file name one of these architectures.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from shmp.core.errors import ConfigError

__all__ = ["ARCHITECTURES", "HMPConfig", "LayerConfig", "get_architecture"]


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
        K-SVD iterations (at most, with ``tol``).
    subsample : int or None
        Mini-batch K-SVD: the signals each iteration codes and updates the
        atoms on (:func:`shmp.sparse.ksvd`'s ``subsample``; ``n_iter *
        subsample / n_samples`` passes over the samples; with fewer samples
        the batch shrinks in proportion, see
        :func:`shmp.hmp.learning.batch_size`). None (default): K-SVD as
        published, every sample in every iteration.
    tol : float or None
        K-SVD early stopping (:func:`shmp.sparse.ksvd`'s ``tol``). None
        (default): run ``n_iter`` iterations.

    Notes
    -----
    ``subsample`` and ``tol`` are written to :meth:`HMPConfig.to_dict` only
    when set; a configuration without them (the ``thesis``, ``demo`` and
    ``tiny`` architectures) learns by classic K-SVD.
    """

    patch_size: int
    n_atoms: int
    n_nonzero_coefs: int
    pool_size: int | None = None
    stride: int = 1
    n_atoms_multi: int | None = None
    n_samples: int = 100_000
    n_iter: int = 10
    subsample: int | None = None
    tol: float | None = None

    def __post_init__(self):
        for name in ("patch_size", "n_atoms", "n_nonzero_coefs", "stride", "n_samples"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                raise ConfigError(f"LayerConfig.{name} must be a positive integer, got {v!r}")
        if not isinstance(self.n_iter, (int, np.integer)) or self.n_iter < 0:
            raise ConfigError(f"LayerConfig.n_iter must be >= 0, got {self.n_iter!r}")
        if self.subsample is not None and (not isinstance(self.subsample, (int, np.integer))
                                           or isinstance(self.subsample, bool) or self.subsample < 1):
            raise ConfigError(f"LayerConfig.subsample must be None or a positive integer, got {self.subsample!r}")
        if self.tol is not None and (isinstance(self.tol, bool) or not isinstance(self.tol, (int, float))
                                     or not self.tol >= 0):
            raise ConfigError(f"LayerConfig.tol must be None or a number >= 0, got {self.tol!r}")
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
    patch_norm : {"bo", "channel"}
        Layer-1 patch preprocessing. ``"bo"`` (default): one mean removed
        over the whole ``5 x 5 x C`` patch vector and the absolute codes
        scaled by ``1 / sqrt(5 * 5 * C)``, as Bo et al.'s HMP code that the
        thesis builds on (section 2.7.1) does, so colour, a normal's
        orientation and a constant curvature survive; ``"channel"``: each
        channel's mean removed and no scaling.
    """

    layer1: LayerConfig
    layer2: LayerConfig
    layer3: LayerConfig
    paths: tuple = ("P1", "P2")
    min_norm: float = 0.1
    upper_crop: int | None = None
    crops_per_frame: int = 4
    patch_norm: str = "bo"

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
        if self.patch_norm not in ("bo", "channel"):
            raise ConfigError(f"patch_norm must be 'bo' or 'channel', got {self.patch_norm!r}")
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
        for k in ("layer1", "layer2", "layer3"):  # K-SVD options stored only when set (see LayerConfig)
            for opt in ("subsample", "tol"):
                if d[k][opt] is None:
                    del d[k][opt]
        return d

    @classmethod
    def from_dict(cls, d: Mapping) -> HMPConfig:
        try:
            d = dict(d)
            for k in ("layer1", "layer2", "layer3"):
                d[k] = LayerConfig(**d[k])
            d["paths"] = tuple(d.get("paths", ("P1", "P2")))
            return cls(**d)
        except (TypeError, KeyError) as e:
            raise ConfigError(f"not an HMPConfig: {e}") from None

    def with_n_patches(self, n_patches: int) -> HMPConfig:
        """The same architecture with ``n_patches`` layer-1 training patches."""
        return dataclasses.replace(self, layer1=dataclasses.replace(self.layer1, n_samples=int(n_patches)))


#: Named architectures. ``"thesis"``: section 2.7.1 / Bo et al.'s defaults
#: (about 1M layer-1 patches; upper layers sample fewer, see Notes of
#: :class:`~shmp.hmp.HMPEncoder`). The thesis gives no dictionary sizes;
#: layer 1 has Bo et al.'s 75 atoms (150 for multi-channel maps) and layer 2
#: Bo et al.'s 1,000; layer 3 has 150, the size at which the top layers of
#: both paths of the four kinds of *All* make the "4600 dimensional feature"
#: of section 2.7.1 (4 x (1000 + 150)). ``"demo"``: small dictionaries and strided
#: patches so a 640x480 frame with 4 kinds encodes well under a second on 2
#: cores. ``"tiny"``: tests on 160x120 maps (seconds).
#:
#: Every architecture learns by classic K-SVD (10 full iterations at the
#: thesis's sizes). Mini-batch K-SVD (``LayerConfig.subsample``) learns the
#: thesis's layers 1 and 2 1.5x faster at a lower held-out reconstruction
#: error, but its dictionaries gave a lower class accuracy in
#: ``bench/bench_accuracy.py`` (two seeds: 0.382 against 0.501 and 0.320
#: against 0.377 over the seven affordances), so the thesis architecture does
#: not use it.
ARCHITECTURES: dict[str, HMPConfig] = {
    "thesis": HMPConfig(
        layer1=LayerConfig(5, 75, 4, pool_size=4, n_atoms_multi=150, n_samples=1_000_000, n_iter=10),
        layer2=LayerConfig(4, 1000, 10, pool_size=3, n_samples=50_000, n_iter=10),
        layer3=LayerConfig(3, 150, 10, pool_size=None, n_samples=20_000, n_iter=10),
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


def get_architecture(name: str) -> HMPConfig:
    """The :class:`HMPConfig` of a named architecture (``"thesis"``, ``"demo"``, ``"tiny"``).

    Raises
    ------
    ConfigError
        For a name not in :data:`ARCHITECTURES`.
    """
    try:
        return ARCHITECTURES[name]
    except (KeyError, TypeError):
        raise ConfigError(f"unknown HMP architecture (preset) {name!r}; choose one of "
                          f"{sorted(ARCHITECTURES)}") from None

