"""The fitted state of an :class:`~shmp.hmp.HMPEncoder` as arrays and JSON, without pickle.

Model files (:mod:`shmp.model`) store it: arrays ``"D/<kind>/L<layer>"``
(float32 dictionaries) and a JSON-serialisable ``meta`` dict (format,
version, config, kinds, channels, parameters). Its keys, ``"preset"``
included, are part of the model-file format and stay as they are.
"""

from __future__ import annotations

import json

import numpy as np

from shmp.core.errors import ConfigError, ModelFileError

from .config import HMPConfig

__all__ = ["STATE_FORMAT", "STATE_VERSION", "encoder_state", "read_state"]

STATE_FORMAT = "shmp.hmp.HMPEncoder"
STATE_VERSION = 1


def encoder_state(enc):
    """(arrays, meta) of a fitted encoder (see :meth:`HMPEncoder.get_state`)."""
    arrays = {f"D/{k}/L{l}": np.array(D, dtype=np.float32) for (k, l), D in enc.dictionaries_.items()}
    rs = enc.random_state if isinstance(enc.random_state, (int, type(None))) else None
    meta = {
        "format": STATE_FORMAT,
        "version": STATE_VERSION,
        "config": enc.config_.to_dict(),
        "kinds": list(enc.kinds_),
        "channels": {k: int(c) for k, c in enc.channels_.items()},
        "params": {"preset": enc._architecture_name(), "n_patches": enc.n_patches, "random_state": rs,
                   "kinds": None if enc.kinds is None else list(enc.kinds)},
    }
    json.dumps(meta)  # guarantee serialisable
    return arrays, meta


def read_state(arrays, meta, prefix: str = ""):
    """Check a state and unpack it.

    Parameters
    ----------
    arrays : dict of str to ndarray
    meta : dict
    prefix : str
        How the arrays are named where they are stored (``"hmp/"`` in an
        SHMP model file), for the messages.

    Returns
    -------
    config : HMPConfig
    kinds : tuple of str
    channels : dict of str to int
    params : dict
        Constructor parameters of the encoder (``architecture``, ``kinds``,
        ``n_patches``, ``random_state``).
    dictionaries : dict of (kind, layer) to ndarray float32

    Raises
    ------
    ModelFileError
        Another format or version, or a dictionary missing, not of a real
        floating-point dtype, with non-finite values or of another shape than
        the config gives it (``(n_atoms, channels * patch_size**2)`` on
        layer 1, ``(n_atoms, atoms below * patch_size**2)`` above), naming
        the array and the shape expected.
    """
    try:
        if meta.get("format") != STATE_FORMAT or meta.get("version") != STATE_VERSION:
            raise ModelFileError(None, f"not an HMP encoder state of version {STATE_VERSION}: "
                                       f"format {meta.get('format')!r} version {meta.get('version')!r}")
        cfg = HMPConfig.from_dict(meta["config"])
        p = meta.get("params", {})
        params = {"architecture": p.get("preset", "thesis"), "kinds": p.get("kinds"),
                  "n_patches": p.get("n_patches"), "random_state": p.get("random_state")}
        kinds = tuple(meta["kinds"])
        channels = {k: int(meta["channels"][k]) for k in kinds}
    except (KeyError, TypeError, AttributeError, ConfigError) as e:
        raise ModelFileError(None, f"bad HMP encoder metadata: {e}") from None
    dictionaries = {}
    layers = cfg.layers()
    for k in kinds:
        n_in = channels[k] * layers[0].patch_size ** 2
        for li, L in enumerate(layers):
            key = f"D/{k}/L{li + 1}"
            if key not in arrays:
                raise ModelFileError(None, f"HMP encoder state lacks array {prefix}{key}")
            raw = np.asarray(arrays[key])
            expected = (L.atoms_for(channels[k]) if li == 0 else L.n_atoms, n_in)
            if raw.dtype.kind != "f":
                raise ModelFileError(None, f"array {prefix}{key} is {raw.dtype}, expected floating-point")
            if raw.shape != expected:
                raise ModelFileError(None, f"array {prefix}{key} has shape {raw.shape}, expected {expected}")
            D = raw.astype(np.float32)
            if not np.isfinite(D).all():
                raise ModelFileError(None, f"array {prefix}{key} has NaN or inf values")
            dictionaries[(k, li + 1)] = np.ascontiguousarray(D)
            n_in = D.shape[0] * (layers[li + 1].patch_size ** 2 if li + 1 < len(layers) else 0)
    return cfg, kinds, channels, params, dictionaries
