"""Breakdowns as in the paper's figures: root error binned by a covariate, per camera axis, and per motion regime.

Bins are quantiles of the covariate over the player-frames the *first* method evaluates,
so every method is binned the same way; each bin's mean carries a sequence-cluster
bootstrap interval. The regime table gives each temporal model's gain over a reference
(the MLP): ``reference − model`` root error, paired, positive where the model is better.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fieldsdk.evaluation.covariates import COVARIATES, REGIMES
from fieldsdk.evaluation.evaluator import MethodErrors, bounded, check_aligned
from fieldsdk.evaluation.intervals import cluster_bootstrap_ratio, paired_ratio_difference

#: bootstrap replicates per bin (many bins x methods: fewer than for the headline numbers)
N_BOOT_BIN = 300
AXES = (("cam_x", "x (right)"), ("cam_y", "y (down)"), ("cam_z", "z (forward, depth)"))


def quantile_edges(x: np.ndarray, n_bins: int) -> np.ndarray:
    """Up to ``n_bins + 1`` distinct quantile edges of the finite ``x``."""
    x = x[np.isfinite(x)]
    if x.size == 0:
        return np.array([0.0, 1.0])
    return np.unique(np.quantile(x, np.linspace(0, 1, n_bins + 1)))


def _masked(m: MethodErrors, metric: str, mask: np.ndarray):
    num, den = m.errors[metric]
    return np.where(mask, num, np.nan), np.where(mask, den, 0.0)


def binned(methods: list[MethodErrors], covariate: str, *, metric: str = "root", n_bins: int = 8,
           n_boot: int = N_BOOT_BIN) -> dict[str, Any]:
    """``metric`` per quantile bin of ``covariate`` for every method (same bins for all)."""
    first = methods[0]
    x0 = first.covariates[covariate]
    evaluated = first.errors[metric][1] > 0
    edges = quantile_edges(np.where(evaluated, x0, np.nan), n_bins)
    label, unit = COVARIATES.get(covariate, (covariate, ""))
    out: dict[str, Any] = {"covariate": covariate, "label": label, "unit": unit, "metric": metric,
                           "edges": edges.tolist(), "centres": [], "counts": [], "methods": {}}
    bins = np.clip(np.searchsorted(edges, x0, side="right") - 1, 0, len(edges) - 2)
    bins = np.where(np.isfinite(x0), bins, -1)
    for b in range(len(edges) - 1):
        sel = (bins == b) & evaluated
        out["centres"].append(float(np.median(x0[sel])) if sel.any() else float("nan"))
        out["counts"].append(int(sel.sum()))
    for m in methods:
        check_aligned(first, m)
        out["methods"][m.label] = [
            bounded(metric, cluster_bootstrap_ratio(*_masked(m, metric, bins == b), m.clusters, n_boot=n_boot)).as_dict()
            for b in range(len(edges) - 1)]
    return out


def per_axis(methods: list[MethodErrors], *, n_boot: int = N_BOOT_BIN) -> dict[str, Any]:
    """Root error per camera axis (mean absolute component, cm) for every method."""
    return {"axes": [a for _, a in AXES],
            "methods": {m.label: [bounded(k, cluster_bootstrap_ratio(*m.errors[k], m.clusters, n_boot=n_boot)).as_dict()
                                  for k, _ in AXES] for m in methods}}


def regime_gains(reference: MethodErrors, models: list[MethodErrors], *, metric: str = "root",
                 n_boot: int = N_BOOT_BIN) -> dict[str, Any]:
    """Per motion regime: the reference's error and each model's gain ``reference − model`` (paired)."""
    regime = reference.covariates["regime"]
    evaluated = reference.errors[metric][1] > 0
    out: dict[str, Any] = {"reference": reference.label, "regimes": list(REGIMES), "metric": metric,
                           "counts": [int(((regime == i) & evaluated).sum()) for i in range(len(REGIMES))],
                           "reference_error": [], "gains": {}}
    for i in range(len(REGIMES)):
        out["reference_error"].append(
            bounded(metric, cluster_bootstrap_ratio(*_masked(reference, metric, regime == i), reference.clusters,
                                                    n_boot=n_boot)).as_dict())
    for m in models:
        check_aligned(reference, m)
        gains = []
        for i in range(len(REGIMES)):
            sel = regime == i
            d = paired_ratio_difference(*_masked(m, metric, sel), *_masked(reference, metric, sel),
                                        m.clusters, n_boot=n_boot)
            gains.append(d.as_dict())
        out["gains"][m.label] = gains
    return out


def all_breakdowns(methods: list[MethodErrors], *, reference: str | None = None,
                   temporal: list[str] | None = None, n_bins: int = 8, n_boot: int = N_BOOT_BIN) -> dict[str, Any]:
    """Every breakdown of the paper's figures as plain data (JSON-ready).

    ``reference`` and ``temporal`` name the methods of the regime table (the MLP and the
    temporal models); without a reference it is left out.
    """
    out: dict[str, Any] = {"binned": {c: binned(methods, c, n_bins=n_bins, n_boot=n_boot) for c in COVARIATES},
                           "per_axis": per_axis(methods, n_boot=n_boot)}
    by_label = {m.label: m for m in methods}
    if reference in by_label:
        models = [by_label[t] for t in (temporal or []) if t in by_label and t != reference]
        if models:
            out["regimes"] = regime_gains(by_label[reference], models, n_boot=n_boot)
    return out
