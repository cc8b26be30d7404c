"""Options that the ``shmp`` commands and the experiments share, spelled and checked one way.

``--jobs N`` (worker processes), ``--quiet`` (no progress bar; also spelled
``--no-progress``), ``--max-pixels N`` (the per-image pixel limit) and
``--wait`` (queue behind another run writing the same output),
``--scheduler ADDRESS`` (run the parallel work on a Dask cluster) and
``--memory SIZE`` (the training budget) mean the
same on every command. Values are checked when the options are parsed, so a bad
one ends the command with exit status 2 and a usage message, before any
work.
"""

from __future__ import annotations

import argparse
import os
import re
import sys

import numpy as np

from shmp.core.cluster import SCHEDULER_ENV, cluster_client, cluster_slots
from shmp.core.errors import ConfigError
from shmp.core.lifetime import available_cores

__all__ = [
    "add_jobs",
    "add_max_pixels",
    "add_memory",
    "add_quiet",
    "add_scheduler",
    "add_wait",
    "apply_max_pixels",
    "jobs_value",
    "memory_bytes",
    "memory_value",
    "MAX_PIXELS_ENV",
    "MAX_PIXELS_LIMIT",
    "MEMORY_ENV",
    "max_pixels_from_env",
    "nonnegative_int",
    "parallel_jobs",
    "parallel_slots",
    "positive_int",
    "resolve_jobs",
    "seed_value",
]


#: The environment variable of the per-image pixel limit (``--max-pixels``), read by :mod:`shmp.io.umd`.
MAX_PIXELS_ENV = "SHMP_MAX_PIXELS"
#: The largest pixel limit accepted (``--max-pixels``, ``SHMP_MAX_PIXELS``): 1e12.
MAX_PIXELS_LIMIT = 10**12
#: The environment variable of the training budget (the default of ``--memory``).
MEMORY_ENV = "SHMP_MEMORY"
#: The largest memory budget accepted: 1 EB (10**18 bytes).
MAX_MEMORY_BYTES = 10**18


class _FromEnv(str):
    """An option's default read from the environment variable ``name``, so that its check can name it."""

    def __new__(cls, name: str, value: str):
        s = super().__new__(cls, value)
        s.env_name = name
        return s


def _env_default(name: str):
    raw = os.environ.get(name)
    return _FromEnv(name, raw) if raw else None


def _pixel_count(text) -> int | None:
    """``text`` as a whole number of pixels in 1 .. :data:`MAX_PIXELS_LIMIT`, or None."""
    try:
        v = float(str(text).strip())
    except (ValueError, OverflowError):
        return None
    if not (1 <= v <= MAX_PIXELS_LIMIT) or v != int(v):
        return None
    return int(v)


def max_pixels_from_env() -> int | None:
    """The pixel limit of ``$SHMP_MAX_PIXELS``, or None when it is unset or empty.

    Raises
    ------
    ConfigError
        Naming the variable: not a whole number of pixels in 1 .. 1e12
        (``abc``, ``-1``, ``1e400`` and ``1e300`` are refused, none is read
        as "no limit").
    """
    raw = os.environ.get(MAX_PIXELS_ENV, "").strip()
    if not raw:
        return None
    n = _pixel_count(raw)
    if n is None:
        raise ConfigError(f"{MAX_PIXELS_ENV} must be a whole number of pixels in 1 .. 1e12 (e.g. 20000000 or "
                          f"2e7), got {raw!r}")
    return n


def memory_bytes(value) -> int | None:
    """A memory budget in bytes: None, a number of bytes, or text such as ``"4GB"``, ``"512MiB"``, ``"4e9"``.

    Decimal units (kB, MB, GB, TB: powers of 1000) and binary ones (KiB,
    MiB, GiB, TiB: powers of 1024); case and spaces do not matter.

    Raises
    ------
    ConfigError
        Not a positive size.
    """
    if value is None:
        return None
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        n = int(value)
    else:
        m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:e[+-]?[0-9]+)?)\s*([kmgt]i?b?|b)?\s*", str(value).lower())
        if m is None or isinstance(value, bool):
            raise ConfigError(f"memory must be a size such as 4GB, 512MiB or a number of bytes, got {value!r}")
        unit = (m.group(2) or "b").rstrip("b")
        scale = {"": 1, "k": 10**3, "m": 10**6, "g": 10**9, "t": 10**12,
                 "ki": 2**10, "mi": 2**20, "gi": 2**30, "ti": 2**40}[unit]
        size = float(m.group(1)) * scale
        if not size <= MAX_MEMORY_BYTES:  # also inf (1e400GB)
            raise ConfigError(f"memory must be at most 1e18 bytes, got {value!r}")
        n = int(size)
    if n < 1:
        raise ConfigError(f"memory must be a positive size, got {value!r}")
    if n > MAX_MEMORY_BYTES:
        raise ConfigError(f"memory must be at most 1e18 bytes, got {value!r}")
    return n


def positive_int(text) -> int:
    """argparse type: an integer >= 1."""
    try:
        v = int(str(text).strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return v


def nonnegative_int(text) -> int:
    """argparse type: an integer >= 0."""
    try:
        v = int(str(text).strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 0, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return v


#: The largest seed (``--seed``): numpy's legacy generators take 32 bits.
MAX_SEED = 2**32 - 1


def seed_value(text) -> int:
    """argparse type of ``--seed``: a whole number in 0 .. 2**32 - 1."""
    try:
        v = int(str(text).strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number in 0 .. {MAX_SEED}, got {text!r}") from None
    if not 0 <= v <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"must be in 0 .. {MAX_SEED}, got {text!r}")
    return v


def jobs_value(text) -> int:
    """argparse type of ``--jobs``: a positive integer, or -1 for every core."""
    try:
        v = int(str(text).strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1 or -1 (every core), got {text!r}") from None
    if v == 0 or v < -1:
        raise argparse.ArgumentTypeError(f"must be >= 1 or -1 (every core), got {text!r}")
    return v


def _pixels(text) -> int:
    v = _pixel_count(text)
    if v is None:
        raise argparse.ArgumentTypeError(f"must be a whole number of pixels in 1 .. 1e12 (e.g. 20000000 or 2e7), "
                                         f"got {text!r}")
    return v


def add_jobs(parser, help_text: str = "worker processes (default 1)") -> None:
    """``--jobs N``: worker processes, default 1; -1 every core; more than the cores are capped."""
    parser.add_argument("--jobs", type=jobs_value, default=1, metavar="N",
                        help=f"{help_text}; -1: one per core; capped at the number of cores")


def resolve_jobs(jobs: int, n_items: int | None = None, command: str = "shmp") -> int:
    """``--jobs`` as a process count: -1 is every core; capped at the cores (with a note) and at ``n_items``."""

    cores = available_cores()
    n = cores if jobs == -1 else int(jobs)
    if n > cores:
        print(f"{command}: --jobs {n}: this machine has {cores} core(s); using {cores}", file=sys.stderr)
        n = cores
    if n_items is not None:
        n = min(n, max(1, int(n_items)))
    return max(1, n)


def add_quiet(parser) -> None:
    """``--quiet`` / ``--no-progress``: no progress bar (``args.quiet``)."""
    parser.add_argument("--quiet", "--no-progress", dest="quiet", action="store_true", help="no progress bar")


def add_max_pixels(parser) -> None:
    """``--max-pixels N``: refuse images with more pixels, read from their headers before decoding."""
    from_env = os.environ.get(MAX_PIXELS_ENV)
    parser.add_argument("--max-pixels", type=_pixels, default=None, metavar="N",
                        help="refuse images of more than N pixels, checked from the file header before decoding "
                             f"(default {from_env or '20000000'}; also the SHMP_MAX_PIXELS environment variable)")


def apply_max_pixels(args) -> None:
    """Make ``--max-pixels`` the limit of this process and of its workers (``SHMP_MAX_PIXELS``)."""
    if getattr(args, "max_pixels", None) is not None:
        os.environ[MAX_PIXELS_ENV] = str(int(args.max_pixels))


def add_wait(parser) -> None:
    """``--wait``: when another run holds the output's lock, wait for it instead of refusing."""
    parser.add_argument("--wait", action="store_true",
                        help="if another shmp run is writing to the same output, wait for it to end "
                             "(default: refuse at once, exit status 2)")


#: ``--roi`` values of a command that applies a model: ``auto`` (the default), the model's own setting,
#: none or the support plane's region (:func:`shmp.geometry.region_of_interest`).
ROI_CHOICES = ("auto", "model", "none", "support-plane")

_ROI_HELP = ("'auto': label only the points off the support plane (a table, a board) when one is found and the "
             "region off it looks like objects on it, else the whole frame (a hand-held tool, a frame that is all "
             "tool), the choice recorded per frame; 'support-plane': that region whenever a plane is found; "
             "'none': the whole frame")


def add_roi(parser, model_default: bool = False, experiments: bool = False) -> None:
    """``--roi``: label only the region of interest (the ``roi`` of :class:`~shmp.model.SHMP` and the CNN).

    ``model_default``: the option of a command that applies a model
    (``shmp predict``, ``evaluate``: default ``auto``; ``model`` keeps the
    model's own setting). Otherwise of ``shmp train`` (default ``auto``,
    stored in the model file), or with ``experiments`` of the experiments
    (default ``auto``: :func:`experiment_roi`).
    """
    if model_default:
        parser.add_argument("--roi", default="auto", choices=ROI_CHOICES,
                            help=_ROI_HELP + "; 'model': the model's own setting; default 'auto' (the SRF always "
                                             "labels the whole frame)")
    elif experiments:
        parser.add_argument("--roi", default="auto", choices=("auto", "none", "support-plane"),
                            help="code only the superpixels off the dominant support plane and label the rest "
                                 "background; default 'auto': 'support-plane' at --preset thesis (where it saves "
                                 "4x at the same accuracy, bench/bench_accuracy.py), else 'none' (the thesis's "
                                 "tables score whole frames)")
    else:
        parser.add_argument("--roi", default="auto", choices=("auto", "none", "support-plane"),
                            help=_ROI_HELP + "; default 'auto'; stored in the model file, so shmp predict "
                                             "--roi model uses it too; S-HMP codes only the region's superpixels "
                                             "(about 4x faster at --preset thesis)")


def train_roi(roi: str):
    """The ``roi`` of a model that ``shmp train --roi ROI`` trains: None (``"none"``), ``"auto"`` or ``"support-plane"``."""
    return None if roi == "none" else roi


def experiment_roi(roi: str, preset: str):
    """The ``roi`` of the experiments' S-HMP models for ``--roi ROI --preset PRESET``: None or ``"support-plane"``.

    ``"auto"`` is ``"support-plane"`` at the thesis architecture, where it
    saves 4x at the same accuracy, and None (whole frames, as the thesis's
    tables are scored) at the others.
    """
    if roi == "auto":
        roi = "support-plane" if preset == "thesis" else "none"
    return None if roi == "none" else roi


def memory_value(text) -> int:
    """argparse type of ``--memory``: a size such as ``4GB``, ``512MiB`` or a number of bytes.

    A default read from ``SHMP_MEMORY`` is refused naming that variable.
    """
    try:
        return memory_bytes(text)
    except ConfigError as e:
        where = f"{text.env_name}: " if isinstance(text, _FromEnv) else ""
        raise argparse.ArgumentTypeError(where + str(e).replace("memory must", "must")) from None


def add_memory(parser) -> None:
    """``--memory SIZE``: the training budget (:class:`~shmp.model.SHMP`'s ``memory``; default ``$SHMP_MEMORY``)."""
    parser.add_argument("--memory", type=memory_value, default=_env_default(MEMORY_ENV),
                        metavar="SIZE",
                        help="bound the SVM's training matrix and its fit's copies to SIZE (e.g. 4GB, 512MiB): "
                             "features wait on disk and are read a frame at a time, and superpixels of every tool "
                             "are left out alike (seeded) where they do not fit; default no bound "
                             "(the SHMP_MEMORY environment variable)")


def add_scheduler(parser) -> None:
    """``--scheduler ADDRESS``: a Dask scheduler whose workers do the parallel work (default ``$SHMP_SCHEDULER``)."""
    parser.add_argument("--scheduler", default=_env_default(SCHEDULER_ENV), metavar="ADDRESS",
                        help="run feature extraction, SVM fits and scoring on the workers of this Dask scheduler "
                             "(tcp://host:8786; needs shmp[cluster]; data, cache and model files on storage every "
                             f"worker sees at the same paths); default the {SCHEDULER_ENV} environment variable; "
                             "--jobs then sizes nothing: the cluster's workers do the work")


def parallel_jobs(jobs: int, n_items: int | None = None, command: str = "shmp") -> int:
    """Parallel tasks: the cluster's slots inside ``use_scheduler`` (at least 2, so that the pools run, on
    the cluster, even with ``jobs`` 1), else :func:`resolve_jobs` of ``jobs``."""
    if cluster_client() is not None:
        return max(2, cluster_slots())
    return resolve_jobs(jobs, n_items, command)


def parallel_slots(args, n_items: int | None = None, command: str = "shmp") -> int:
    """:func:`parallel_jobs` of a command's ``--jobs``."""
    return parallel_jobs(args.jobs, n_items, command)
