"""The thesis's published figures, printed beside ours in the experiment reports.

Quoted exactly from the thesis (chapter 2, Table 2.2; chapter 3, Tables 3.3,
3.4 and 3.5). An experiment config names the table it reproduces with its
``reference`` option (:data:`REFERENCES`); :mod:`shmp.experiments.report`
then adds the thesis's values to the matching rows or columns:

``table22``
    Average class accuracy (%), background excluded, per setting (``known``:
    mean ± std over the 10 folds; ``novel``: one split) and feature set.
``table33``, ``table34``
    ``(F^w, R^w, tau)`` per affordance and their mean, for the three methods
    of chapter 3; the reports print the S-HMP column (``HMP`` in the thesis)
    and, when the experiment has SRF or CNN models, the SRF or CNN column.
``table35``
    Mean F^w per feature set (the ablation), for the same three methods;
    the reports print the S-HMP column, and the SRF and CNN columns beside
    the SRF and CNN models (a model's row is the thesis's row of its feature
    kinds, :data:`TABLE_3_5_KINDS`).

``table41``
    ``(F^w, R^w, tau)`` per affordance, the "no affordance" row and the mean
    on the Extended RGB-D Part Affordance dataset (chapter 4, 5 folds split
    by object), for the CNN and the CNN with material information (the
    two-stream network of section 4.3); the reports print the CNN column
    beside ``cnn`` models and the CNN+Material column beside ``cnn-material`` ones.

Figures 2.3 and 2.4 (the per-feature accuracies of ``make features``) are
bar charts without printed values, so they have no entry here.

References
----------
.. [1] Thesis, section 2.7.3, Table 2.2; section 3.6.4, Table 3.3;
   section 3.6.5, Table 3.4; section 3.6.6, Table 3.5; section 4.4.2, Table 4.1.
"""

from __future__ import annotations

from shmp.core.errors import ConfigError
from shmp.core.labels import AFFORDANCES

__all__ = [
    "CNN_COLUMN",
    "METHOD_COLUMNS",
    "REFERENCES",
    "SHMP_COLUMN",
    "SRF_COLUMN",
    "TABLE_2_2",
    "TABLE_3_3",
    "TABLE_3_4",
    "TABLE_3_5",
    "TABLE_3_5_KINDS",
    "TABLE_4_1",
    "ablation_reference",
    "accuracy_reference",
    "metrics_reference",
]

#: Table 2.2: ``setting -> {feature set: (mean %, std % or None)}``.
TABLE_2_2 = {
    "known": {"Appearance": (73.2, 3.5), "Geometry": (86.5, 6.6), "All": (86.2, 5.6), "All + CRF": (86.5, 5.0)},
    "novel": {"Appearance": (46.0, None), "Geometry": (63.6, None), "All": (64.8, None), "All + CRF": (64.8, None)},
}

#: Table 3.3 (RGB-D Affordance dataset): ``method -> {affordance or "Mean": (F^w, R^w, tau)}``.
TABLE_3_3 = {
    "CNN": {"grasp": (0.520, 0.216, 0.908), "cut": (0.534, 0.062, 0.916), "scoop": (0.581, 0.101, 0.854),
            "contain": (0.815, 0.176, 0.916), "pound": (0.686, 0.045, 0.949), "support": (0.701, 0.049, 0.911),
            "wrap-grasp": (0.864, 0.115, 0.963), "Mean": (0.672, 0.109, 0.917)},
    "HMP": {"grasp": (0.367, 0.149, 0.711), "cut": (0.373, 0.043, 0.831), "scoop": (0.415, 0.046, 0.627),
            "contain": (0.810, 0.168, 0.814), "pound": (0.643, 0.035, 0.787), "support": (0.524, 0.030, 0.717),
            "wrap-grasp": (0.767, 0.102, 0.867), "Mean": (0.557, 0.082, 0.751)},
    "SRF": {"grasp": (0.314, 0.133, 0.409), "cut": (0.285, 0.033, 0.798), "scoop": (0.412, 0.097, 0.559),
            "contain": (0.635, 0.142, 0.579), "pound": (0.429, 0.033, 0.801), "support": (0.481, 0.039, 0.724),
            "wrap-grasp": (0.666, 0.089, 0.821), "Mean": (0.460, 0.081, 0.643)},
}

#: Table 3.4 (the clutter subset): as :data:`TABLE_3_3`.
TABLE_3_4 = {
    "CNN": {"grasp": (0.330, 0.196, 0.713), "cut": (0.221, 0.090, 0.831), "scoop": (0.225, 0.176, 0.705),
            "contain": (0.437, 0.231, 0.688), "pound": (0.261, 0.096, 0.732), "support": (0.376, 0.075, 0.636),
            "wrap-grasp": (0.232, 0.128, 0.563), "Mean": (0.298, 0.142, 0.695)},
    "HMP": {"grasp": (0.227, 0.124, 0.583), "cut": (0.160, 0.065, 0.754), "scoop": (0.165, 0.083, 0.519),
            "contain": (0.437, 0.222, 0.627), "pound": (0.257, 0.079, 0.609), "support": (0.297, 0.049, 0.462),
            "wrap-grasp": (0.208, 0.109, 0.482), "Mean": (0.250, 0.105, 0.563)},
    "SRF": {"grasp": (0.200, 0.122, 0.165), "cut": (0.072, 0.030, 0.724), "scoop": (0.114, 0.106, 0.446),
            "contain": (0.322, 0.178, 0.316), "pound": (0.072, 0.023, 0.595), "support": (0.098, 0.022, 0.509),
            "wrap-grasp": (0.156, 0.099, 0.482), "Mean": (0.165, 0.083, 0.435)},
}

#: Table 3.5 (ablation, mean F^w): ``feature set -> {method: (F^w, change over Depth or None)}``,
#: the changes as the thesis prints them (its +0.228 is 0.659 - 0.430 of unrounded values).
TABLE_3_5 = {
    "Depth": {"CNN": (0.430, None), "HMP": (0.539, None), "SRF": (0.323, None)},
    "Depth+SNorm": {"CNN": (0.659, 0.228), "HMP": (0.547, 0.008), "SRF": (0.444, 0.121)},
    "Depth+SNorm+PCurv": {"CNN": (0.663, 0.232), "HMP": (0.562, 0.023), "SRF": (0.449, 0.126)},
    "Depth+SNorm+PCurv+SI+CV": {"CNN": (0.672, 0.241), "HMP": (0.557, 0.018), "SRF": (0.460, 0.137)},
}

#: The raw feature kinds of each row of Table 3.5 (section 3.3: SNorm the
#: surface normals, PCurv the principal curvatures, SI+CV shape index and curvedness).
TABLE_3_5_KINDS = {
    "Depth": ("depth",),
    "Depth+SNorm": ("depth", "normal"),
    "Depth+SNorm+PCurv": ("depth", "normal", "curvature"),
    "Depth+SNorm+PCurv+SI+CV": ("depth", "normal", "curvature", "sicv"),
}

#: Table 4.1 (Extended RGB-D Part Affordance dataset, mean of 5 folds split by object):
#: ``method -> {affordance, "no affordance" or "Mean": (F^w, R^w, tau)}``, as printed (its CNN+Material
#: mean F^w has four decimals, 0.4551).
TABLE_4_1 = {
    "CNN": {"grasp": (0.211, 0.088, 0.950), "cut": (0.111, 0.013, 0.989), "scoop": (0.167, 0.029, 0.947),
            "contain": (0.711, 0.153, 0.963), "pound": (0.123, 0.008, 0.957), "support": (0.134, 0.009, 0.969),
            "wrap-grasp": (0.776, 0.103, 0.987), "no affordance": (0.991, 0.290, 0.991),
            "Mean": (0.403, 0.087, 0.969)},
    "CNN+Material": {"grasp": (0.282, 0.117, 0.950), "cut": (0.335, 0.039, 0.986), "scoop": (0.271, 0.047, 0.959),
                     "contain": (0.628, 0.135, 0.970), "pound": (0.186, 0.012, 0.965),
                     "support": (0.225, 0.016, 0.967), "wrap-grasp": (0.723, 0.096, 0.990),
                     "no affordance": (0.992, 0.290, 0.991), "Mean": (0.4551, 0.094, 0.972)},
}

#: The thesis's name of S-HMP's column in Tables 3.3 to 3.5.
SHMP_COLUMN = "HMP"
#: The thesis's name of the structured random forest's column in Tables 3.3 to 3.5.
SRF_COLUMN = "SRF"
#: The thesis's name of the affordance CNN's column in Tables 3.3 to 3.5.
CNN_COLUMN = "CNN"
#: The column of each method of :data:`shmp.experiments.config.METHODS`.
#: The thesis's name of the two-stream network's column in Table 4.1.
CNN_MATERIAL_COLUMN = "CNN+Material"
METHOD_COLUMNS = {"shmp": SHMP_COLUMN, "srf": SRF_COLUMN, "cnn": CNN_COLUMN, "cnn-material": CNN_MATERIAL_COLUMN}

#: The tables a config's ``reference`` option can name.
REFERENCES = {"table22": TABLE_2_2, "table33": TABLE_3_3, "table34": TABLE_3_4, "table35": TABLE_3_5,
              "table41": TABLE_4_1}


def _table(reference):
    if reference is None:
        return None
    try:
        return reference, REFERENCES[reference]
    except (KeyError, TypeError):
        raise ConfigError(f"unknown thesis table {reference!r}; use one of {sorted(REFERENCES)}") from None


def accuracy_reference(reference) -> dict:
    """``{setting: {feature set: "73.2 ± 3.5"}}`` of Table 2.2 (empty for other tables)."""
    t = _table(reference)
    if t is None or t[0] != "table22":
        return {}
    return {s: {m: (f"{v:.1f}" if sd is None else f"{v:.1f} ± {sd:.1f}") for m, (v, sd) in cols.items()}
            for s, cols in t[1].items()}


def metrics_reference(reference, method: str = SHMP_COLUMN) -> dict | None:
    """One method's column of Table 3.3, 3.4 or 4.1 in the form of ``Evaluation.to_dict()``.

    Returns ``{"affordances": {a: {"fw", "rw", "tau"}}, "mean": {...}}`` (what
    :func:`shmp.experiments.tables.metrics_table` takes; Table 4.1 adds
    ``"no_affordance"``), or None when ``reference`` is not one of those
    tables or has no column for ``method``.
    """
    t = _table(reference)
    if t is None or t[0] not in ("table33", "table34", "table41") or method not in t[1]:
        return None
    col = t[1][method]

    def entry(v):
        return dict(zip(("fw", "rw", "tau"), v))

    out = {"affordances": {a: entry(col[a]) for a in AFFORDANCES}, "mean": entry(col["Mean"])}
    if "no affordance" in col:
        out["no_affordance"] = entry(col["no affordance"])
    return out


def ablation_reference(reference, method: str = SHMP_COLUMN) -> dict:
    """``{feature set: (F^w, change over Depth or None)}`` of one method in Table 3.5 (empty for other tables)."""
    t = _table(reference)
    if t is None or t[0] != "table35":
        return {}
    return {name: v[method] for name, v in t[1].items()}
