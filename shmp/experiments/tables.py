"""Markdown tables and CSV files of the experiment reports.

- :func:`markdown_table`: a GitHub-flavoured table of any rows;
- :func:`accuracy_table`: Table 2.2, average class accuracy per setting and
  feature set (mean ± std over folds, :func:`mean_std`; the std of
  :func:`fold_std`, MATLAB's ``std``);
- :func:`metrics_table`: Table 3.3, F^w, R^w and tau per affordance;
- :func:`ablation_table`: Table 3.5, mean F^w per feature set and its change
  over the first;
- :func:`write_markdown`, :func:`write_csv`: atomic writes.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from shmp.core.errors import ConfigError
from shmp.core.labels import AFFORDANCES
from shmp.io.umd import atomic_write_bytes

__all__ = ["ablation_table", "accuracy_table", "fold_std", "markdown_table", "mean_std", "metrics_table", "write_csv", "write_markdown"]


def _fmt_cell(v, floatfmt):
    if v is None:
        return "-"
    if isinstance(v, (float, np.floating)):
        return "-" if not math.isfinite(float(v)) else format(float(v), floatfmt)
    if isinstance(v, (np.integer,)):
        return str(int(v))
    return str(v).replace("|", "\\|")


def markdown_table(rows: Sequence[Sequence], headers: Sequence[str], floatfmt: str = ".3f",
                   align: Sequence[str] | None = None) -> str:
    """A GitHub-flavoured Markdown table.

    Parameters
    ----------
    rows : sequence of sequences
        Cell values; floats are formatted with ``floatfmt``, NaN and None
        print as ``-``.
    headers : sequence of str
    floatfmt : str, default '.3f'
    align : sequence of {'l', 'r', 'c'}, optional
        Per column; default left for the first column, right for the others.

    Returns
    -------
    str
        The table, ending in a newline.
    """
    headers = [str(h) for h in headers]
    ncol = len(headers)
    body = []
    for r in rows:
        r = list(r)
        if len(r) != ncol:
            raise ConfigError(f"row {r!r} has {len(r)} cells, the header {ncol}")
        body.append([_fmt_cell(v, floatfmt) for v in r])
    if align is None:
        align = ["l"] + ["r"] * (ncol - 1)
    if len(align) != ncol or any(a not in "lrc" for a in align):
        raise ConfigError(f"align must give one of 'l', 'r', 'c' per column, got {align!r}")
    widths = [max([len(headers[j])] + [len(b[j]) for b in body] + [3]) for j in range(ncol)]

    def line(cells):
        out = []
        for j, c in enumerate(cells):
            out.append(c.rjust(widths[j]) if align[j] == "r" else
                       c.center(widths[j]) if align[j] == "c" else c.ljust(widths[j]))
        return "| " + " | ".join(out) + " |"

    rule = []
    for j in range(ncol):
        d = "-" * widths[j]
        rule.append(":" + d[1:] if align[j] == "l" else d[:-1] + ":" if align[j] == "r" else ":" + d[2:] + ":")
    return "\n".join([line(headers), "| " + " | ".join(rule) + " |"] + [line(b) for b in body]) + "\n"


def _finite(values, scale: float = 1.0) -> np.ndarray:
    v = np.asarray([np.nan if x is None else x for x in np.ravel(values)], dtype=np.float64) * scale
    return v[np.isfinite(v)]


def fold_std(values, ddof: int = 1) -> float | None:
    """Standard deviation over folds (or splits) of the finite values; None if fewer than two.

    Parameters
    ----------
    values : sequence of float or None
        One score per fold; None and NaN are left out.
    ddof : int, default 1
        Delta degrees of freedom: 1 (default) is the sample standard
        deviation ``sqrt(sum (x - mean)^2 / (n - 1))`` of MATLAB's ``std``,
        with which the thesis's "± std" over the 10 folds (Table 2.2) is
        computed; 0 is numpy's default, the population one.

    Returns
    -------
    float or None
    """
    v = _finite(values)
    if v.size < 2:
        return None
    return float(v.std(ddof=int(ddof)))


def mean_std(values, scale: float = 100.0, fmt: str = ".1f", ddof: int = 1) -> str:
    """``"mean ± std"`` of the finite values (scaled, e.g. to %), ``"-"`` if none.

    The standard deviation over folds is :func:`fold_std`'s (``ddof=1`` as
    MATLAB's ``std``, by default); a single value prints without ``±``.
    """
    v = _finite(values, scale)
    if v.size == 0:
        return "-"
    if v.size == 1:
        return format(float(v[0]), fmt)
    return f"{format(float(v.mean()), fmt)} ± {format(fold_std(v, ddof), fmt)}"


def metrics_table(metrics: Mapping, names: Sequence[str] = ("fw", "rw", "tau"), floatfmt: str = ".3f") -> str:
    """Table 3.3: one row per affordance plus the mean, ``(F^w, R^w, tau)`` per method.

    With a ``"no_affordance"`` entry (Table 4.1), its row follows the
    affordances', and two means replace the one: over the seven affordances,
    and over those and "no affordance" (Table 4.1's Mean row); each is the
    mean of the rows shown that have a value, computed the same way for
    every column (the thesis's included).

    Parameters
    ----------
    metrics : dict
        One ``Evaluation.to_dict()`` result, or ``method -> to_dict()``.
    names : sequence of str
        Metric keys shown in each method's cell, in order.
    floatfmt : str

    Returns
    -------
    str
        Markdown; each method's cell reads ``0.557, 0.082, 0.751``.
    """
    runs = {"S-HMP": metrics} if "affordances" in metrics else dict(metrics)
    pretty = {"fw": "F^w", "rw": "R^w", "tau": "tau", "accuracy": "acc"}
    headers = ["Affordance"] + [f"{m} ({', '.join(pretty.get(n, n) for n in names)})" for m in runs]

    def cell(d):
        vals = [d.get(n) for n in names]
        return ", ".join(_fmt_cell(float("nan") if v is None else float(v), floatfmt) for v in vals)

    rows = []
    for a in AFFORDANCES:
        rows.append([a] + [cell(r.get("affordances", {}).get(a, {})) for r in runs.values()])
    if not any("no_affordance" in r for r in runs.values()):
        rows.append(["Mean"] + [cell(r.get("mean", {})) for r in runs.values()])
        return markdown_table(rows, headers)
    # Table 4.1: the "no affordance" row (Evaluation's no_affordance), and its Mean, which averages the eight
    # rows; both means are computed from the rows shown, the same way for every column
    rows.append(["no affordance"] + [cell(r.get("no_affordance", {})) for r in runs.values()])

    def mean_of(r, with_none: bool) -> dict:
        ds = [r.get("affordances", {}).get(a, {}) for a in AFFORDANCES] + ([r.get("no_affordance", {})] if with_none
                                                                            else [])
        out = {}
        for n in names:
            v = [float(d[n]) for d in ds if d.get(n) is not None and np.isfinite(float(d[n]))]
            out[n] = float(np.mean(v)) if v else None
        return out

    rows.append(["Mean of the 7 affordances"] + [cell(mean_of(r, False)) for r in runs.values()])
    rows.append(["Mean with no affordance (Table 4.1's)"] + [cell(mean_of(r, True)) for r in runs.values()])
    return markdown_table(rows, headers)


def accuracy_table(results: Mapping[str, Mapping[str, object]], scale: float = 100.0, fmt: str = ".1f",
                   reference: Mapping[str, Mapping[str, str]] | None = None) -> str:
    """Table 2.2: average class accuracy per setting and feature set.

    Parameters
    ----------
    results : mapping ``setting -> {column: value or sequence over folds}``
        E.g. ``{"Known": {"Appearance": [0.73, ...], "Geometry": [...],
        "All": [...], "All + CRF": [...]}, "Novel": {...}}``. Sequences print
        as mean ± std (in %).
    scale, fmt : as :func:`mean_std`.
    reference : mapping ``setting -> {column: text}``, optional
        Published values (:func:`shmp.experiments.thesis.accuracy_reference`):
        each setting that has them gets a row ``"<setting> (thesis)"`` below
        its own.

    Returns
    -------
    str
        Markdown with one row per setting and one column per feature set
        (the union of all settings' columns, in first-seen order).
    """
    reference = reference or {}
    columns: list[str] = []
    for cols in results.values():
        for c in cols:
            if c not in columns:
                columns.append(c)
    rows = []
    for setting, cols in results.items():
        rows.append([setting] + [mean_std(cols[c], scale, fmt) if c in cols else "-" for c in columns])
        if setting in reference:
            rows.append([f"{setting} (thesis)"] + [reference[setting].get(c, "-") for c in columns])
    return markdown_table(rows, ["Setting"] + columns)


def ablation_table(fw: Mapping[str, float | None], reference: Mapping[str, tuple] | None = None,
                   floatfmt: str = ".3f", reference_label: str = "thesis S-HMP") -> str:
    """Table 3.5: mean F^w per feature set, with its change over the first set.

    Parameters
    ----------
    fw : mapping ``feature set -> mean F^w``
        In the table's order; the first row is the baseline (*Depth* in the
        thesis).
    reference : mapping ``feature set -> (F^w, change or None)``, optional
        The thesis's values and printed changes
        (:func:`shmp.experiments.thesis.ablation_reference`), in one more
        column for the sets it has.
    floatfmt : str
    reference_label : str
        Names the reference column: ``F^w (<reference_label>)``.

    Returns
    -------
    str
        Markdown; a value reads ``0.547 (+0.008)`` as in the thesis.
    """
    names = list(fw)
    reference = dict(reference or {})

    def cell(v, change):
        if v is None or not math.isfinite(float(v)):
            return "-"
        if change is None or not math.isfinite(float(change)):
            return format(float(v), floatfmt)
        return f"{format(float(v), floatfmt)} ({float(change):+{floatfmt}})"

    base = fw[names[0]] if names else None
    rows = []
    for i, n in enumerate(names):  # the first row is the baseline: no change printed
        v = fw[n]
        change = None if i == 0 or v is None or base is None else float(v) - float(base)
        row = [n, cell(v, change)]
        if reference:
            r = reference.get(n)
            row.append("-" if r is None else cell(*r))
        rows.append(row)
    headers = ["Feature set", "F^w (ours)"] + ([f"F^w ({reference_label})"] if reference else [])
    return markdown_table(rows, headers)


def write_markdown(path, text: str) -> Path:
    """Write a Markdown report atomically (UTF-8)."""
    path = Path(path)
    atomic_write_bytes(path, text.encode("utf-8"))
    return path


def write_csv(path, rows: Sequence[Mapping], fieldnames: Sequence[str] | None = None) -> Path:
    """Write dict rows as CSV atomically; NaN and None become empty cells.

    ``fieldnames`` defaults to the keys of all rows in first-seen order.
    """
    rows = list(rows)
    if fieldnames is None:
        fieldnames = []
        for r in rows:
            for k in r:
                if k not in fieldnames:
                    fieldnames.append(k)
    sio = io.StringIO()
    w = csv.DictWriter(sio, fieldnames=list(fieldnames), lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    for r in rows:
        clean = {}
        for k in fieldnames:
            v = r.get(k)
            if isinstance(v, (float, np.floating)) and not math.isfinite(float(v)) or v is None:
                v = ""
            elif isinstance(v, (np.integer, np.floating)):
                v = v.item()
            clean[k] = v
        w.writerow(clean)
    path = Path(path)
    atomic_write_bytes(path, sio.getvalue().encode("utf-8"))
    return path
