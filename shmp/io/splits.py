"""The official splits and tool metadata of the UMD dataset.

Copies of the dataset's split files ship with shmp (``shmp/resources/umd_meta``),
so a user with only the images still gets the official splits. A dataset folder
that has its own copy of a file overrides the shipped one.

Files
-----
``category_split.txt``
    ``<1 or 2> <tool>``: 1 = train, 2 = test (known categories, 54 / 51 tools).
``novel_split.txt``
    Same format; the test side holds categories never seen in training.
``category_10_fold.txt``
    ``folds: b1 .. b10  object: <tool>``; ``b_k = 1`` when the tool is tested
    in fold k (one tool per category per fold).
``tool_categories.txt``
    ``<1..17> <tool>``: category ids in alphabetical order.
``tool_type.txt``
    One row per category (alphabetical): the affordance ids of its tools.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from shmp.core.errors import ConfigError, DataError
from shmp.core.files import read_limited
from shmp.core.labels import N_AFFORDANCES
from shmp.io.frame import category_of
from shmp.resources import UMD_META

__all__ = [
    "Split",
    "META_DIR",
    "SPLIT_NAMES",
    "meta_path",
    "load_split",
    "read_two_column",
    "read_folds",
    "tool_names",
    "categories",
    "category_affordances",
    "object_fold",
    "N_OBJECT_FOLDS",
]

META_DIR = UMD_META
SPLIT_NAMES = ("category_split", "novel_split", "fold:K (K = 1..10)", "object-fold:K (K = 1..5)", "all")
N_FOLDS = 10
#: Folds of the by-object split of the extended dataset (thesis section 4.4.2, Table 4.1).
N_OBJECT_FOLDS = 5


@dataclass(frozen=True)
class Split:
    """Train and test sides of a split, as tuples of tool names.

    ``all`` has every tool on both sides: train on all tools, or evaluate on
    every labelled frame.
    """

    name: str
    train: tuple[str, ...]
    test: tuple[str, ...]


def meta_path(filename: str, root=None) -> Path:
    """The metadata file ``filename``: the dataset's own copy if it has one.

    Anything at the dataset's name counts as its copy (a FIFO or folder
    there is then refused when read, not passed over for the shipped file).
    """
    if root is not None:
        for cand in (Path(root) / filename, Path(root) / "part-affordance-tools" / filename):
            if os.path.lexists(cand):
                return cand
    return META_DIR / filename


def _lines(path: Path) -> list[str]:
    """The non-blank, non-comment lines of a split or metadata file (a regular file of at most 16 MiB)."""
    try:
        if isinstance(path, (str, os.PathLike)):
            text = read_limited(path, 1 << 24, what="split/metadata file").decode("utf-8")
        else:  # package data inside an archive (importlib.resources): shipped, trusted
            text = path.read_text()
    except DataError as e:
        if e.problem == "file not found":
            raise DataError(path, "split/metadata file not found") from None
        raise
    except UnicodeDecodeError:
        raise DataError(path, "not a text file") from None
    return [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]


def _key(path) -> tuple:
    """Cache key of a metadata file: its path and modification stamp."""
    path = Path(path).resolve()
    try:
        st = path.stat()
        return path, st.st_mtime_ns, st.st_size
    except OSError:
        return path, None, None


@lru_cache(maxsize=64)
def _read_two_column_cached(path: Path, *_stamp) -> tuple[tuple[int, str], ...]:
    rows = []
    for i, ln in enumerate(_lines(path), 1):
        parts = ln.split()
        if len(parts) != 2 or not parts[0].isdigit():
            raise DataError(path, f"line {i}: expected '<number> <tool>', got {ln!r}")
        rows.append((int(parts[0]), parts[1]))
    return tuple(rows)


def read_two_column(path) -> list[tuple[int, str]]:
    """Rows ``(number, tool)`` of a ``<number> <tool>`` file."""
    return list(_read_two_column_cached(*_key(path)))


@lru_cache(maxsize=16)
def _read_folds_cached(path: Path, *_stamp) -> tuple[tuple[str, tuple[int, ...]], ...]:
    rows = []
    pat = re.compile(r"folds:\s*(.*?)\s*object:\s*(\S+)$")
    for i, ln in enumerate(_lines(path), 1):
        m = pat.match(ln)
        if m is None or not re.fullmatch(r"[01](\s+[01]){%d}" % (N_FOLDS - 1), m.group(1)):
            raise DataError(path, f"line {i}: expected 'folds: b1 .. b{N_FOLDS} object: <tool>', got {ln!r}")
        bits = tuple(int(b) for b in m.group(1).split())
        rows.append((m.group(2), bits))
    return tuple(rows)


def read_folds(path) -> list[tuple[str, tuple[int, ...]]]:
    """Rows ``(tool, (b1..b10))`` of ``category_10_fold.txt``."""
    return list(_read_folds_cached(*_key(path)))


def tool_names(root=None) -> tuple[str, ...]:
    """All tool names in the order of ``tool_categories.txt``."""
    return tuple(t for _, t in read_two_column(meta_path("tool_categories.txt", root)))


def categories(root=None) -> dict[str, int]:
    """Category name -> 1-based category id (alphabetical, as ``tool_categories.txt``)."""
    out: dict[str, int] = {}
    for cid, tool in read_two_column(meta_path("tool_categories.txt", root)):
        out.setdefault(category_of(tool), cid)
    return out


def category_affordances(root=None) -> dict[str, tuple[int, ...]]:
    """Category name -> affordance ids its tools carry (``tool_type.txt``)."""
    path = meta_path("tool_type.txt", root)
    cat_ids = categories(root)
    cats = sorted(cat_ids, key=cat_ids.get)
    rows = _lines(path)
    if len(rows) != len(cats):
        raise DataError(path, f"{len(rows)} rows but tool_categories.txt has {len(cats)} categories")
    out = {}
    for cat, ln in zip(cats, rows):
        ids = [int(v) for v in ln.split()]
        if any(v < 0 or v > N_AFFORDANCES for v in ids):
            raise DataError(path, f"affordance id outside 0..{N_AFFORDANCES} in row {ln!r}")
        out[cat] = tuple(v for v in ids if v)
    return out


def load_split(name: str, root=None) -> Split:
    """Train and test tools of a named split.

    Parameters
    ----------
    name : str
        ``"category_split"`` (known categories, 2-way), ``"novel_split"``
        (novel categories), ``"fold:K"`` with K in 1..10 (known-category
        10-fold of ``category_10_fold.txt``: fold K tests one tool per
        category), ``"object-fold:K"`` with K in 1..5 (the 5 folds split by
        object of thesis section 4.4.2: :func:`object_fold` over the tools
        and the dataset's non-tool objects) or ``"all"``.
    root : path-like, optional
        Dataset folder whose own split files take precedence.

    Returns
    -------
    Split
    """
    name = name.strip()
    if name == "all":
        tools = tool_names(root)
        return Split("all", tools, tools)
    if name in ("category_split", "novel_split"):
        rows = read_two_column(meta_path(f"{name}.txt", root))
        bad = [s for s, _ in rows if s not in (1, 2)]
        if bad:
            raise DataError(meta_path(f"{name}.txt", root), f"side must be 1 (train) or 2 (test), found {bad[0]}")
        return Split(name, tuple(t for s, t in rows if s == 1), tuple(t for s, t in rows if s == 2))
    m = re.fullmatch(r"object-fold[:_-]?(\d+)", name)
    if m:
        k = int(m.group(1))
        if not 1 <= k <= N_OBJECT_FOLDS:
            raise ConfigError(f"object fold must be 1..{N_OBJECT_FOLDS}, got {k}")
        names = sorted(set(tool_names(root)) | set(_dataset_names(root)))
        folds = object_fold(names)
        return Split(f"object-fold:{k}", tuple(n for n in names if folds[n] != k),
                     tuple(n for n in names if folds[n] == k))
    m = re.fullmatch(r"fold[:_-]?(\d+)", name)
    if m:
        k = int(m.group(1))
        if not 1 <= k <= N_FOLDS:
            raise ConfigError(f"fold must be 1..{N_FOLDS}, got {k}")
        rows = read_folds(meta_path("category_10_fold.txt", root))
        test = tuple(t for t, bits in rows if bits[k - 1] == 1)
        train = tuple(t for t, bits in rows if bits[k - 1] == 0)
        return Split(f"fold:{k}", train, test)
    raise ConfigError(f"unknown split {name!r}; use one of: {', '.join(SPLIT_NAMES)}")


def _dataset_names(root) -> list[str]:
    """The tools and objects that have a folder under ``root/tools`` (none without a root)."""
    if root is None:
        return []
    d = Path(root) / "tools"
    return [p.name for p in d.iterdir() if p.is_dir()] if d.is_dir() else []


def object_fold(names) -> dict[str, int]:
    """The fold (1..:data:`N_OBJECT_FOLDS`) of every tool or object name: the 5-fold split by object.

    Names ``<kind>_<nn>`` are grouped by kind (a tool category or a kind of
    non-tool object); within a kind the names, sorted, take folds in turn,
    starting at a fold that moves on by one from kind to kind (kinds sorted).
    So each fold tests about a fifth of the instances of every kind with
    five or more, and the kinds with fewer are spread over the folds. A
    pure function of the names.
    """
    kinds: dict[str, list[str]] = {}
    for n in sorted(set(names)):
        kinds.setdefault(category_of(n), []).append(n)
    out = {}
    for j, kind in enumerate(sorted(kinds)):
        for i, n in enumerate(kinds[kind]):
            out[n] = (i + j) % N_OBJECT_FOLDS + 1
    return out
