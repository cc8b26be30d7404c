"""Figures of the experiment reports, in the layout of the thesis's figures.

Figures are drawn on :class:`matplotlib.figure.Figure` objects with the Agg
canvas, never through :mod:`matplotlib.pyplot`, so importing this module
changes no global matplotlib state and works without a display.

- :func:`plot_feature_accuracy`: Fig. 2.3 of the thesis, mean affordance
  accuracy per raw feature, known against novel categories;
- :func:`plot_affordance_accuracy`: Fig. 2.4, accuracy per affordance with
  one bar per raw feature (appearance blue-green, geometry orange-yellow,
  :func:`feature_colors`);
- :func:`plot_metric_bars`: Table 3.3 as bars (F^w, R^w, tau per affordance);
- :func:`plot_confusion`: row-normalised confusion matrix;
- :func:`overlay_labels` / :func:`plot_overlay`: label maps over the RGB
  image, in the one colour table :data:`shmp.core.labels.LABEL_COLORS`;
- :func:`new_figure`, :func:`save_figure`.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LinearSegmentedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from shmp.core.errors import ConfigError
from shmp.core.features import feature_family
from shmp.core.labels import (
    AFFORDANCES,
    BACKGROUND,
    LABEL_COLORS,
    LABEL_NAMES,
    N_CLASSES,
)
from shmp.evaluation import label_box
from shmp.io.umd import atomic_write_bytes
from shmp.outputs import overlay_labels as _overlay

__all__ = [
    "feature_colors",
    "new_figure",
    "overlay_labels",
    "plot_affordance_accuracy",
    "plot_confusion",
    "plot_feature_accuracy",
    "plot_metric_bars",
    "plot_overlay",
    "save_figure",
]

#: Bar shades of Fig. 2.4 by feature family (:func:`shmp.core.features.feature_family`).
_FAMILY_SHADES = {
    "appearance": ("#1b7f8c", "#3fb8a4", "#7fd6c2", "#0b5d70"),
    "geometry": ("#e8710a", "#f3a712", "#f9d14b", "#c94f0c", "#fbe29a"),
    "other": ("#6b6b9a", "#9a6b8f", "#7a7a7a", "#4d6b8a"),
}


def feature_colors(features: Sequence[str]) -> list[str]:
    """Bar colours of Fig. 2.4: blue-green shades for appearance features,
    orange-yellow for geometry, muted others (e.g. ``All``)."""
    out, seen = [], {family: 0 for family in _FAMILY_SHADES}
    for f in features:
        family = feature_family(f)
        shades = _FAMILY_SHADES[family]
        out.append(shades[seen[family] % len(shades)])
        seen[family] += 1
    return out


# --------------------------------------------------------------------------
# Label images
# --------------------------------------------------------------------------

def _check_label_map(labels, name="labels") -> np.ndarray:
    labels = np.asarray(labels)
    if labels.ndim != 2 or labels.dtype == bool or not np.issubdtype(labels.dtype, np.integer):
        raise ConfigError(f"{name} must be an (H, W) integer label map, got {labels.dtype} {labels.shape}")
    if labels.size and (labels.min() < 0 or labels.max() >= N_CLASSES):
        raise ConfigError(f"{name} must lie in 0..{N_CLASSES - 1}, got values in [{labels.min()}, {labels.max()}]")
    return labels


def overlay_labels(rgb, labels, alpha: float = 0.6, dim_background: float = 0.35) -> np.ndarray:
    """Label colours over an RGB image, background dimmed, no legend (for figures).

    :func:`shmp.outputs.overlay_labels` with the figure defaults.
    """
    _check_label_map(labels)
    return _overlay(rgb, labels, alpha=alpha, legend=False, dim_background=dim_background)


def _legend_handles(ids):
    return [Patch(facecolor=LABEL_COLORS[k] / 255.0, edgecolor="0.3", label=LABEL_NAMES[k]) for k in ids]


def plot_overlay(rgb, labels, gt_labels=None, path=None, title: str | None = None, alpha: float = 0.6,
                 crop: bool = True) -> Figure:
    """Show predicted labels over the RGB image, beside the ground truth.

    Parameters
    ----------
    rgb : ndarray of uint8, shape (H, W, 3)
    labels : ndarray of int, shape (H, W)
        Predicted label ids.
    gt_labels : ndarray of int, shape (H, W), optional
        Ground truth, drawn in a second panel.
    path : path-like, optional
        Where to save the PNG.
    title : str, optional
    alpha : float, default 0.6
    crop : bool, default True
        Show only the region around the labelled pixels of the prediction
        and the ground truth (:func:`~shmp.evaluation.label_box`,
        a margin of 25 % of the box and at least 16 px): tools fill a small
        part of a UMD frame.

    Returns
    -------
    matplotlib.figure.Figure
        Panels: the image, [ground truth,] prediction; a legend lists the
        labels that appear.
    """
    panels = [("image", np.asarray(rgb))]
    ids = set(np.unique(_check_label_map(labels)).tolist())
    if gt_labels is not None:
        panels.append(("ground truth", overlay_labels(rgb, gt_labels, alpha)))
        ids |= set(np.unique(_check_label_map(gt_labels, "gt_labels")).tolist())
    panels.append(("prediction", overlay_labels(rgb, labels, alpha)))
    if crop:
        box = label_box(labels, *([] if gt_labels is None else [gt_labels]), margin=0.25, min_margin=16)
        panels = [(name, im[box]) for name, im in panels]
    h, w = panels[0][1].shape[:2]
    ids = sorted(k for k in ids if k != BACKGROUND)
    panel_w = 3.2
    fig = new_figure((panel_w * len(panels), panel_w * h / w + 0.9))
    axes = fig.subplots(1, len(panels))
    for ax, (name, im) in zip(np.atleast_1d(axes), panels):
        ax.imshow(im, interpolation="nearest")
        ax.set_title(name, fontsize=10)
        ax.set_axis_off()
    if ids:
        fig.legend(handles=_legend_handles(ids), loc="outside lower center", ncol=min(len(ids), 7),
                   fontsize=8, frameon=False, handlelength=1.2, columnspacing=1.0)
    if title:
        fig.suptitle(title, fontsize=11)
    if path is not None:
        save_figure(fig, path)
    return fig


# --------------------------------------------------------------------------
# Bar charts in the layout of the thesis figures
# --------------------------------------------------------------------------

def _style_axes(ax, ylabel, ylim=(0, 100)):
    ax.set_ylabel(ylabel)
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.grid(axis="y", color="0.88", linewidth=0.8)
    ax.set_axisbelow(True)
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)


def _as_percent(v):
    v = float(v) if v is not None else float("nan")
    return 100.0 * v


#: Colours of the series of a bar chart (settings, methods), in order.
_SERIES_COLORS = ("#2a6f97", "#e07a1f", "#6a994e", "#8d6cab", "#bc4749")


def _bar_slots(n_groups: int, n_bars: int, span: float):
    """Grouped bars: group centres ``x``, each bar's positions and the bar width.

    Bar ``j`` of every group sits at ``slots[j]``; the ``n_bars`` bars of a
    group fill ``span`` of the unit spacing between groups, with gaps.
    """
    x = np.arange(n_groups)
    width = span / n_bars
    return x, [x + (j - (n_bars - 1) / 2) * width for j in range(n_bars)], width * 0.92


def _label_bars(ax, bars, values, fmt="{:.1f}", fontsize=7, errors=None):
    errors = [0.0] * len(values) if errors is None else errors
    for b, v, e in zip(bars, values, errors):
        if math.isfinite(v):
            top = max(b.get_height(), 0.0) + (e if e is not None and math.isfinite(e) else 0.0)
            ax.annotate(fmt.format(v), (b.get_x() + b.get_width() / 2, top),
                        xytext=(0, 2), textcoords="offset points", ha="center", va="bottom",
                        fontsize=fontsize, color="0.25")


def plot_feature_accuracy(accuracy: Mapping[str, Mapping[str, float]], path=None,
                          title: str | None = "Average affordance accuracy per raw feature",
                          errors: Mapping[str, Mapping[str, float]] | None = None) -> Figure:
    """Fig. 2.3: mean affordance accuracy of each raw feature, per setting.

    Parameters
    ----------
    accuracy : mapping ``setting -> {feature: accuracy}``
        Accuracies in [0, 1] (plotted as %), e.g.
        ``{"known": {"rgb": 0.61, ...}, "novel": {...}}``. The features'
        order is that of the first setting.
    path : path-like, optional
        Where to save the PNG.
    title : str or None
    errors : mapping like ``accuracy``, optional
        Standard deviations (in [0, 1]) drawn as error bars.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if not accuracy:
        raise ConfigError("accuracy must name at least one setting")
    settings = list(accuracy)
    features = list(next(iter(accuracy.values())))
    if not features:
        raise ConfigError("accuracy must hold at least one feature")
    n = len(settings)
    x, slots, bar_width = _bar_slots(len(features), n, span=0.8)
    fig = new_figure((max(5.0, 1.1 * len(features) + 1.5), 3.6))
    ax = fig.subplots()
    for j, s in enumerate(settings):
        vals = [_as_percent(accuracy[s].get(f)) for f in features]
        err = None
        if errors is not None and s in errors:
            err = [_as_percent(errors[s].get(f, float("nan"))) for f in features]
        bars = ax.bar(slots[j], vals, bar_width, yerr=err,
                      color=_SERIES_COLORS[j % len(_SERIES_COLORS)], label=f"{s} category",
                      error_kw={"ecolor": "0.3", "capsize": 2, "linewidth": 0.8})
        _label_bars(ax, bars, vals, errors=err)
    ax.set_xticks(x, [str(f) for f in features])
    _style_axes(ax, "average accuracy (%)")
    ax.legend(frameon=False, fontsize=9, loc="upper left", ncol=n)
    if title:
        ax.set_title(title, fontsize=11)
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_affordance_accuracy(accuracy: Mapping[str, Mapping[str, float]], path=None,
                             title: str | None = "Accuracy per affordance and raw feature (known categories)",
                             affordances: Sequence[str] = AFFORDANCES) -> Figure:
    """Fig. 2.4: per-affordance accuracy, one bar per raw feature.

    Parameters
    ----------
    accuracy : mapping ``feature -> {affordance: accuracy}``
        Accuracies in [0, 1] (plotted as %). A feature's value may also be a
        sequence of 7 accuracies in affordance order.
    path : path-like, optional
    title : str or None
    affordances : sequence of str
        Affordances on the x axis (default all seven).

    Returns
    -------
    matplotlib.figure.Figure
        Appearance features in blue-green, geometry features in
        orange-yellow, as the thesis's figure.
    """
    if not accuracy:
        raise ConfigError("accuracy must name at least one feature")
    features = list(accuracy)
    affordances = list(affordances)
    table = np.full((len(features), len(affordances)), np.nan)
    for i, f in enumerate(features):
        v = accuracy[f]
        if isinstance(v, Mapping):
            table[i] = [_as_percent(v.get(a, float("nan"))) for a in affordances]
        else:
            v = np.asarray(v, dtype=np.float64).ravel()
            if v.size != len(affordances):
                raise ConfigError(f"feature {f!r}: need {len(affordances)} accuracies, got {v.size}")
            table[i] = 100.0 * v
    colors = feature_colors(features)
    n = len(features)
    x, slots, bar_width = _bar_slots(len(affordances), n, span=0.84)
    fig = new_figure((max(6.5, 1.25 * len(affordances) + 1.5), 3.8))
    ax = fig.subplots()
    for i, f in enumerate(features):
        ax.bar(slots[i], table[i], bar_width, color=colors[i], label=str(f),
               edgecolor="white", linewidth=0.3)
    ax.set_xticks(x, affordances)
    _style_axes(ax, "accuracy (%)")
    ax.legend(frameon=False, fontsize=8, ncol=n, loc="lower center", bbox_to_anchor=(0.5, 1.0))
    if title:
        ax.set_title(title, fontsize=11, pad=22)
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_metric_bars(metrics: Mapping, path=None, title: str | None = None,
                     names: Sequence[str] = ("fw", "rw", "tau")) -> Figure:
    """Table 3.3 as bars: F^w, R^w and tau per affordance.

    Parameters
    ----------
    metrics : dict
        Either one ``Evaluation.to_dict()`` result, or a mapping
        ``method -> to_dict()`` (one colour per method, one panel per metric).
    path : path-like, optional
    title : str or None
    names : sequence of str
        Metric keys, one panel each.

    Returns
    -------
    matplotlib.figure.Figure
    """
    runs = {"": metrics} if "affordances" in metrics else dict(metrics)
    if not runs:
        raise ConfigError("metrics is empty")
    pretty = {"fw": "$F^w_\\beta$", "rw": "$R^w_\\beta$", "tau": "Kendall $\\bar\\tau$", "accuracy": "accuracy"}
    affs = list(AFFORDANCES) + ["mean"]
    fig = new_figure((7.5, 2.3 * len(names) + 0.6))
    axes = np.atleast_1d(fig.subplots(len(names), 1, sharex=True))
    n = len(runs)
    x, slots, bar_width = _bar_slots(len(affs), n, span=0.8)
    for ax, m in zip(axes, names):
        lo = 0.0
        for j, (label, d) in enumerate(runs.items()):
            per = d.get("affordances", {})
            vals = [per.get(a, {}).get(m) for a in AFFORDANCES] + [d.get("mean", {}).get(m)]
            vals = [float("nan") if v is None else float(v) for v in vals]
            base = _SERIES_COLORS[j % len(_SERIES_COLORS)]
            bars = ax.bar(slots[j], vals, bar_width, color=base, label=label or None)
            bars[-1].set_hatch("///")  # the mean over affordances
            bars[-1].set_edgecolor("white")
            if n == 1:
                _label_bars(ax, bars, vals, fmt="{:.2f}")
            lowest = min([v for v in vals if math.isfinite(v)] + [0.0])
            if lowest < 0:
                lo = -1.0
        _style_axes(ax, pretty.get(m, m), ylim=(lo, 1.08))
        ax.axvline(len(AFFORDANCES) - 0.5, color="0.6", linewidth=0.8, linestyle=":")
        if lo < 0:
            ax.axhline(0, color="0.4", linewidth=0.6)
    axes[-1].set_xticks(x, affs)
    if n > 1:
        axes[0].legend(frameon=False, fontsize=8, ncol=n, loc="lower center", bbox_to_anchor=(0.5, 1.0))
    if title:
        fig.suptitle(title, fontsize=11)
    if path is not None:
        save_figure(fig, path)
    return fig


_CONFUSION_CMAP = LinearSegmentedColormap.from_list("shmp_blues", ["#ffffff", "#c6dbef", "#4292c6", "#08306b"])


def plot_confusion(cm, path=None, labels: Sequence[str] | None = None, include_background: bool = True,
                   title: str | None = "Confusion matrix (row-normalised)") -> Figure:
    """Heat map of a row-normalised confusion matrix.

    Parameters
    ----------
    cm : array_like, shape (C, C)
        Pixel counts, rows ground truth (:func:`shmp.evaluation.metrics.confusion_matrix`).
    path : path-like, optional
    labels : sequence of str, optional
        Class names; default :data:`shmp.core.labels.LABEL_NAMES`.
    include_background : bool, default True
        Keep the background row and column.
    title : str or None

    Returns
    -------
    matplotlib.figure.Figure
        Each cell shows the percentage of the row's pixels; rows without
        ground-truth pixels are blank.
    """
    cm = np.asarray(cm, dtype=np.float64)
    if cm.ndim != 2 or cm.shape[0] != cm.shape[1]:
        raise ConfigError(f"cm must be square, got shape {cm.shape}")
    names = list(LABEL_NAMES if labels is None else labels)
    if len(names) != cm.shape[0]:
        raise ConfigError(f"need {cm.shape[0]} label names, got {len(names)}")
    if not include_background and cm.shape[0] == N_CLASSES:
        keep = [k for k in range(N_CLASSES) if k != BACKGROUND]
        cm = cm[np.ix_(keep, keep)]
        names = [names[k] for k in keep]
    rows = cm.sum(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        norm = np.where(rows > 0, cm / np.where(rows > 0, rows, 1), np.nan)
    c = len(names)
    fig = new_figure((0.62 * c + 2.2, 0.58 * c + 1.4))
    ax = fig.subplots()
    im = ax.imshow(np.ma.masked_invalid(norm), cmap=_CONFUSION_CMAP, vmin=0, vmax=1)
    for i in range(c):
        for j in range(c):
            v = norm[i, j]
            if math.isfinite(v) and v >= 0.005:
                ax.text(j, i, f"{100 * v:.0f}", ha="center", va="center", fontsize=8,
                        color="white" if v > 0.55 else "0.15")
    ax.set_xticks(range(c), names, rotation=40, ha="right", fontsize=9)
    ax.set_yticks(range(c), names, fontsize=9)
    ax.set_xlabel("predicted")
    ax.set_ylabel("ground truth")
    ax.set_xticks(np.arange(c + 1) - 0.5, minor=True)
    ax.set_yticks(np.arange(c + 1) - 0.5, minor=True)
    ax.grid(which="minor", color="white", linewidth=1.0)
    ax.tick_params(which="minor", length=0)
    for s in ax.spines.values():
        s.set_visible(False)
    cb = fig.colorbar(im, ax=ax, shrink=0.8, format=lambda v, _: f"{100 * v:.0f}%")
    cb.outline.set_visible(False)
    if title:
        ax.set_title(title, fontsize=11)
    if path is not None:
        save_figure(fig, path)
    return fig


def new_figure(figsize) -> Figure:
    """A constrained-layout figure on the Agg canvas (no pyplot, no global state)."""
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, path, dpi: int = 150) -> Path:
    """Save a figure as PNG (atomically) and return the path."""
    path = Path(path)
    bio = io.BytesIO()
    fig.savefig(bio, format="png", dpi=dpi, facecolor="white")
    atomic_write_bytes(path, bio.getvalue())
    return path
