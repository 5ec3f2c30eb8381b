"""PNG figures of the breakdowns (matplotlib, the ``plot`` extra): error vs covariate, per axis, per regime, per family set."""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Any

import numpy as np

from fieldsdk.evaluation.breakdowns import all_breakdowns
from fieldsdk.io.atomic import atomic_path

DPI = 72
SIZE = (5.2, 3.1)
#: no antialiasing: flat colours compress 3-4x better, so the self-contained HTML report stays small
COMPACT = {"lines.antialiased": False, "patch.antialiased": False, "text.antialiased": False}


def _compact(draw):
    """Run a figure function under :data:`COMPACT` rc settings."""
    @functools.wraps(draw)
    def wrapper(*args, **kwargs):
        with _plt().rc_context(COMPACT):
            return draw(*args, **kwargs)
    return wrapper


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI, bbox_inches="tight", pil_kwargs={"optimize": True})
    _plt().close(fig)
    return path


@_compact
def binned_figure(bd: dict[str, Any], path: Path, title_note: str = "") -> Path:
    """Root error per covariate bin, one line with its 95 % band per method."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=SIZE)
    x = np.asarray(bd["centres"], dtype=float)
    for label, ivs in bd["methods"].items():
        est = np.array([i["estimate"] for i in ivs], dtype=float)
        lo = np.array([i["low"] for i in ivs], dtype=float)
        hi = np.array([i["high"] for i in ivs], dtype=float)
        ax.plot(x, est, marker="o", ms=3, label=label)
        ax.fill_between(x, lo, hi, alpha=0.2)
    ax.set_xlabel(f"{bd['label']} ({bd['unit']}), bin median")
    ax.set_ylabel("root error (cm)")
    ax.set_title(f"root error vs {bd['label']}{title_note}", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return _save(fig, path)


def _interval_bars(ax, series: dict[str, list[dict[str, float]]], categories: list[str],
                   nan_as_zero: bool = False, fontsize: float | None = None) -> None:
    """Grouped bars, one group per category and one bar per series, with interval error bars.

    ``series`` maps a label to one interval dict (``estimate``, ``low``, ``high``) per category.
    """
    labels = list(series)
    w = 0.8 / max(len(labels), 1)
    xs = np.arange(len(categories))
    for i, label in enumerate(labels):
        ivs = series[label]
        est = np.array([v["estimate"] for v in ivs], dtype=float)
        err = np.array([[v["estimate"] - v["low"] for v in ivs], [v["high"] - v["estimate"] for v in ivs]])
        if nan_as_zero:
            est, err = np.nan_to_num(est), np.nan_to_num(err)
        ax.bar(xs + i * w, est, w, yerr=err, capsize=2, label=label)
    ax.set_xticks(xs + w * (len(labels) - 1) / 2, categories, **({"fontsize": fontsize} if fontsize else {}))


@_compact
def axis_figure(pa: dict[str, Any], path: Path, title_note: str = "") -> Path:
    """Mean absolute root error per camera axis, grouped bars with 95 % intervals."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=SIZE)
    _interval_bars(ax, pa["methods"], pa["axes"])
    ax.set_ylabel("mean |root error| (cm)")
    ax.set_title(f"root error per camera axis{title_note}", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, axis="y")
    return _save(fig, path)


@_compact
def regime_figure(rg: dict[str, Any], path: Path, title_note: str = "") -> Path:
    """Each temporal model's gain over the reference per motion regime, with 95 % intervals."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=SIZE)
    ticks = [f"{r}\n({n:,})" for r, n in zip(rg["regimes"], rg["counts"])]
    _interval_bars(ax, rg["gains"], ticks, nan_as_zero=True, fontsize=8)
    ax.axhline(0, color="k", lw=0.6)
    ax.set_ylabel(f"gain over {rg['reference']} (cm)")
    ax.set_title(f"root error gain over {rg['reference']} per motion regime{title_note}", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, axis="y")
    return _save(fig, path)


@_compact
def cross_family_figure(series: dict[str, list[dict[str, float]]], sets: list[str], out_of_family: list[bool],
                        path: Path) -> Path:
    """Root error per evaluation set, one bar per pipeline with its 95 % interval; out-of-family sets shaded."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(max(SIZE[0], 1.1 * len(sets) + 2.0), SIZE[1]))
    w = 0.8 / max(len(series), 1)
    for i, oof in enumerate(out_of_family):
        if oof:
            ax.axvspan(i - w / 2 - 0.08, i + 0.8 - w / 2 + 0.08, color="0.9", zorder=0)
    _interval_bars(ax, series, [s.replace(" + ", "\n+ ") for s in sets], nan_as_zero=True, fontsize=7)
    ax.set_ylabel("root error (cm)")
    ax.set_title("root error per set (shaded, *: out-of-family)", fontsize=9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.grid(alpha=0.3, axis="y")
    return _save(fig, path)


def write_figures(breakdowns: dict[str, Any], out_dir: Path, title_note: str = "") -> dict[str, Path]:
    """Every figure of :func:`fieldsdk.evaluation.breakdowns.all_breakdowns` as ``out_dir/*.png``."""
    out_dir = Path(out_dir)
    paths = {f"binned_{k}": binned_figure(bd, out_dir / f"root_error_vs_{k}.png", title_note)
             for k, bd in breakdowns["binned"].items()}
    paths["per_axis"] = axis_figure(breakdowns["per_axis"], out_dir / "root_error_per_axis.png", title_note)
    if "regimes" in breakdowns:
        paths["regimes"] = regime_figure(breakdowns["regimes"], out_dir / "gain_per_regime.png", title_note)
    return paths


def write_breakdowns(methods, out_dir: Path, *, reference: str | None = None, temporal: list[str] | None = None,
                     n_bins: int = 8, title_note: str = "") -> dict[str, Path]:
    """``out_dir/breakdowns.json`` and the PNG figures of every breakdown of ``methods``."""
    bd = all_breakdowns(methods, reference=reference, temporal=temporal, n_bins=n_bins)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with atomic_path(out_dir / "breakdowns.json") as tmp:
        Path(tmp).write_text(json.dumps(bd, indent=1, default=float).replace("NaN", "null"))
    return {"json": out_dir / "breakdowns.json", **write_figures(bd, out_dir, title_note)}
