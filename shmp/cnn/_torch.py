"""PyTorch, the optional dependency of :mod:`shmp.cnn` (the ``shmp[cnn]`` extra)."""

from __future__ import annotations

from shmp.core.errors import ConfigError, MissingDependencyError

try:
    import torch
except ImportError:  # shmp[cnn] not installed: require_torch() says what to install
    torch = None

__all__ = ["require_torch", "resolve_device", "DEVICES"]

#: Values of the ``device`` parameter.
DEVICES = ("auto", "cpu", "cuda")


def require_torch():
    """The ``torch`` module; :class:`MissingDependencyError` naming the extra when it is absent."""
    if torch is None:
        raise MissingDependencyError("the affordance CNN needs PyTorch, which is not installed: "
                                     "pip install 'shmp[cnn]'")
    return torch


def resolve_device(device: str):
    """A :class:`torch.device` for ``"auto"`` (CUDA when present, else the CPU), ``"cpu"`` or ``"cuda"``.

    Raises
    ------
    ConfigError
        An unknown name, or ``"cuda"`` without a CUDA device.
    """
    t = require_torch()
    if device not in DEVICES:
        raise ConfigError(f"device must be one of {DEVICES}, got {device!r}")
    if device == "auto":
        return t.device("cuda" if t.cuda.is_available() else "cpu")
    if device == "cuda" and not t.cuda.is_available():
        raise ConfigError("device 'cuda' asked for, but this PyTorch sees no CUDA device; use 'cpu' or 'auto'")
    return t.device(device)
