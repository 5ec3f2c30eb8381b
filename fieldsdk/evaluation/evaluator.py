"""The evaluation API: predictions or a pipeline against ground truth -> every metric with 95 % intervals.

Example::

    from fieldsdk import Pipeline
    from fieldsdk.evaluation import evaluator as ev

    seqs = ev.load_sequences("data/synth/test")
    a = ev.evaluate_pipeline(seqs, Pipeline(refiner="none"), label="geometry")
    b = ev.evaluate_pipeline(seqs, Pipeline(refiner="tcn"), label="tcn")
    report = ev.compare_methods([a, b])          # b - a, paired by sequence clusters
    print(report.summaries[1]["metrics"]["root"].format(2, "cm"))

Intervals come from the sequence-cluster bootstrap of :mod:`fieldsdk.evaluation.intervals`:
player-frames of one sequence are resampled together.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np
from tqdm.auto import tqdm

from fieldsdk.core.data import Sequence
from fieldsdk.core.errors import InputError, load_error_message
from fieldsdk.core.joints import root_of
from fieldsdk.evaluation.coverage import Coverage, sequence_coverage
from fieldsdk.evaluation.covariates import sequence_covariates
from fieldsdk.evaluation.intervals import (N_BOOT, Interval, cluster_bootstrap, cluster_bootstrap_ratio,
                                           paired_ratio_difference)
from fieldsdk.evaluation.metrics import METRICS
from fieldsdk.evaluation.sequence_metrics import sequence_errors
from fieldsdk.io import outputs
from fieldsdk.pipeline import Pipeline
from fieldsdk.result import Result, read_result

#: bootstrap replicates for the median and p90 (each replicate re-sorts all player-frames)
N_BOOT_QUANTILE = 300


@dataclass
class MethodErrors:
    """Per player-frame errors of one method over a data set (sequences concatenated)."""

    label: str
    clusters: np.ndarray                                   #: (M,) sequence name per player-frame
    errors: dict[str, tuple[np.ndarray, np.ndarray]]      #: metric -> (num, den), (M,) each
    covariates: dict[str, np.ndarray]                     #: covariate -> (M,)
    coverage: Coverage
    sequences: list[str]
    shapes: list[tuple[int, int]]
    description: dict[str, Any] = field(default_factory=dict)

    def values(self, metric: str) -> np.ndarray:
        """Per player-frame mean of ``metric`` (NaN where not evaluated)."""
        num, den = self.errors[metric]
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(den > 0, num / np.where(den > 0, den, 1), np.nan)


def collect(pairs: Iterable[tuple[Result, Sequence]], label: str, description: dict | None = None,
            progress: bool = False) -> MethodErrors:
    """:class:`MethodErrors` from ``(result, sequence with ground truth)`` pairs."""
    errs: dict[str, list] = {}
    covs: dict[str, list] = {}
    clusters, names, shapes = [], [], []
    cov = Coverage()
    for result, seq in tqdm(pairs, desc=label, disable=not progress, leave=False, unit="seq"):
        if seq.joints_world_gt is None:
            raise InputError("has no ground truth (joints_world_gt) to evaluate against", field=f"sequence {seq.name}")
        for k, (num, den) in sequence_errors(result, seq).items():
            errs.setdefault(k, []).append((num.ravel(), den.ravel()))
        for k, v in sequence_covariates(result, seq).items():
            covs.setdefault(k, []).append(v.ravel())
        cov = cov + sequence_coverage(result, seq.joints_world_gt)
        T, N = result.valid.shape
        clusters.append(np.full(T * N, seq.name, dtype=object))
        names.append(seq.name)
        shapes.append((T, N))
    if not names:
        raise InputError("no sequences to evaluate")
    if cov.ground_truth == 0:
        raise InputError(f"no player-frame has ground truth to evaluate against: joints_world_gt has no root "
                         f"(hip midpoint) anywhere in sequence(s) {', '.join(names)}", field="joints_world_gt")
    return MethodErrors(
        label=label, clusters=np.concatenate(clusters),
        errors={k: (np.concatenate([a for a, _ in v]), np.concatenate([b for _, b in v])) for k, v in errs.items()},
        covariates={k: np.concatenate(v) for k, v in covs.items()}, coverage=cov, sequences=names,
        shapes=shapes, description=description or {})


# -- inputs ----------------------------------------------------------------------------------
def load_sequences(data: str | Path, names: list[str] | None = None, pose_source: str = "auto",
                   pose_source_config: dict | None = None) -> list[Sequence]:
    """Every sequence (or ``names``) of a FIFA-layout directory or video.json, with ground truth
    (read by ``pose_source`` with ``pose_source_config``, e.g. ``{"fps": 25}``)."""
    pipe = Pipeline(pose_source=pose_source, pose_source_config=pose_source_config or {})
    opened = pipe.open(Path(data))
    seqs = [pipe.load(opened, n) for n in pipe.select(opened, names)]
    for s in seqs:
        if s.joints_world_gt is None:
            raise InputError(f"sequence '{s.name}' has no ground truth (joints_world_gt) to evaluate against",
                             file=str(data))
    if seqs and not any(np.isfinite(root_of(np.asarray(s.joints_world_gt, dtype=np.float64))).all(-1).any()
                        for s in seqs):
        raise InputError(f"no player-frame has ground truth to evaluate against: joints_world_gt is missing "
                         f"(NaN) in every frame of sequence(s) {', '.join(s.name for s in seqs)}",
                         file=str(data), field="joints_world_gt")
    return seqs


def _is_result_file(path: Path) -> bool:
    """:func:`~fieldsdk.io.outputs.is_result_file`, with a damaged archive reported as one clear error."""
    try:
        return outputs.is_result_file(path)
    except (ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise InputError(load_error_message(exc, "result .npz"), file=str(path)) from None


def load_predictions(pred: str | Path) -> dict[str, Result]:
    """``{sequence: Result}`` from a result file or a directory of per-sequence result files."""
    return {name: r for name, (r, _) in _load_predictions(pred).items()}


def _load_predictions(pred: str | Path) -> dict[str, tuple[Result, Path]]:
    """``{sequence: (Result, its file)}``: :func:`load_predictions` with where each came from."""
    pred = Path(pred)
    if pred.is_dir():
        files = sorted(p for p in pred.iterdir() if p.suffix.lower() in (".npz", ".json") and _is_result_file(p))
        if not files:
            raise InputError("holds no result files (.npz or .json of `fieldsdk run`)", file=str(pred))
    elif pred.is_file():
        files = [pred]
    else:
        raise InputError("no such result file or directory", file=str(pred))
    out: dict[str, tuple[Result, Path]] = {}
    for f in files:
        r = read_result(f)                     # .npz or .json
        if r.sequence in out:
            raise InputError(f"a second result for sequence '{r.sequence}' (the first is in {out[r.sequence][1]})",
                             file=str(f))
        out[r.sequence] = (r, f)
    return out


def evaluate_predictions(seqs: list[Sequence], pred: str | Path, label: str | None = None,
                         progress: bool = False) -> MethodErrors:
    """Result files (``fieldsdk run``'s output) against the sequences' ground truth."""
    found = _load_predictions(pred)
    pairs = []
    for s in seqs:
        if s.name not in found:
            raise InputError(f"no prediction for sequence '{s.name}' (results there: {', '.join(sorted(found))})",
                             file=str(pred))
        result, file = found[s.name]
        pairs.append((outputs.attach_ground_truth(result, s, result_file=file), s))
    meta = next(iter(found.values()))[0].metadata if found else {}
    return collect(pairs, label or Path(pred).name, {"predictions": str(pred), **meta}, progress)


def evaluate_pipeline(seqs: list[Sequence], pipeline: Pipeline, label: str | None = None,
                      progress: bool = False) -> MethodErrors:
    """Run ``pipeline`` on every sequence (:meth:`Pipeline.process`) and collect its errors."""
    pipeline.initializer_stage                  # the initializer it follows, for the label
    label = label or f"{pipeline.initializer} + {pipeline.refiner}"
    pairs = ((pipeline.process(s), s) for s in seqs)
    return collect(pairs, label, pipeline.describe(), progress)


# -- summaries -------------------------------------------------------------------------------
def summarize(m: MethodErrors, *, n_boot: int = N_BOOT, seed: int = 0) -> dict[str, Any]:
    """Every metric's pooled mean with its interval, the root error's median and p90, coverage."""
    metrics = {k: bounded(k, cluster_bootstrap_ratio(*m.errors[k], m.clusters, n_boot=n_boot, seed=seed))
               for k in METRICS if k in m.errors}
    root = m.values("root")
    nq = min(n_boot, N_BOOT_QUANTILE)
    scored = len(set(m.clusters[m.errors["root"][1] > 0])) if "root" in m.errors else len(m.sequences)
    return {"label": m.label, "sequences": len(m.sequences), "sequences_scored": scored, "metrics": metrics,
            "root_median": cluster_bootstrap(np.median, root, m.clusters, n_boot=nq, seed=seed).nonnegative(),
            "root_p90": cluster_bootstrap(lambda x: float(np.quantile(x, 0.9)), root, m.clusters, n_boot=nq,
                                          seed=seed).nonnegative(),
            "coverage": m.coverage}


def bounded(metric: str, iv: Interval) -> Interval:
    """``iv`` bounded below by 0 for a metric that cannot be negative (every unsigned one: errors)."""
    return iv if METRICS[metric].signed else iv.nonnegative()


def check_aligned(a: MethodErrors, b: MethodErrors) -> None:
    if a.sequences != b.sequences or a.shapes != b.shapes:
        raise InputError(f"'{a.label}' and '{b.label}' were evaluated on different sequences or track layouts; "
                         "paired differences need the same data")


def difference(a: MethodErrors, b: MethodErrors, *, n_boot: int = N_BOOT, seed: int = 0) -> dict[str, Interval]:
    """``B − A`` of every metric over the player-frames both evaluate (paired cluster bootstrap)."""
    check_aligned(a, b)
    return {k: paired_ratio_difference(*a.errors[k], *b.errors[k], a.clusters, n_boot=n_boot, seed=seed)
            for k in METRICS if k in a.errors and k in b.errors}


@dataclass
class EvaluationReport:
    """Summaries of several methods on one data set and each one's difference to the first."""

    data: str
    methods: list[MethodErrors]
    summaries: list[dict[str, Any]]
    differences: list[dict[str, Any]]         #: {"a": label, "b": label, "metrics": {name: Interval}}
    roles: dict[str, Any] = field(default_factory=dict)   #: reference (MLP) and temporal labels

    def to_dict(self) -> dict[str, Any]:
        def iv(x):
            return x.as_dict() if isinstance(x, Interval) else x
        return {
            "data": self.data,
            "metrics": {k: {"label": m.label, "unit": m.unit} for k, m in METRICS.items()},
            "methods": [{"label": s["label"], "description": me.description, "sequences": me.sequences,
                         "metrics": {k: iv(v) for k, v in s["metrics"].items()},
                         "root_median": iv(s["root_median"]), "root_p90": iv(s["root_p90"]),
                         "coverage": s["coverage"].as_dict()} for s, me in zip(self.summaries, self.methods)],
            "differences": [{"a": d["a"], "b": d["b"], "metrics": {k: iv(v) for k, v in d["metrics"].items()}}
                            for d in self.differences],
            "interval": ("95 % interval: a sequence-cluster bootstrap's percentile interval, expanded for the number "
                         "of sequences (paired for differences; an error's bounded below by 0; docs/evaluation.md)"
                         + ("; one sequence: no interval (low = high)" if len(self.methods) and
                            len(self.methods[0].sequences) < 2 else "")),
        }


def compare_methods(methods: list[MethodErrors], data: str = "", *, n_boot: int = N_BOOT,
                    seed: int = 0) -> EvaluationReport:
    """Summaries of ``methods`` and the paired difference of each later method to the first."""
    summaries = [summarize(m, n_boot=n_boot, seed=seed) for m in methods]
    diffs = [{"a": methods[0].label, "b": m.label, "metrics": difference(methods[0], m, n_boot=n_boot, seed=seed)}
             for m in methods[1:]]
    return EvaluationReport(data, methods, summaries, diffs)


# -- the `fieldsdk evaluate` job -------------------------------------------------------------
#: refiner plugins that see a window of frames (the regime breakdown compares them to the MLP)
TEMPORAL_REFINERS = ("tcn", "transformer")


def evaluate_all(data: str | Path, *, predictions: Iterable[str | Path] = (), rows: Iterable = (),
                 initializer: str | None = None, initializer_config: dict | None = None,
                 refiner_config: dict | None = None, sequences: list[str] | None = None,
                 n_boot: int = N_BOOT, progress: bool = False, pose_source: str = "auto",
                 pose_source_config: dict | None = None, smoother: str | None = None,
                 smoother_config: dict | None = None) -> EvaluationReport:
    """Evaluate result files and/or pipeline rows on ``data`` and compare them to the first.

    ``rows`` are :class:`fieldsdk.evaluation.study.ModelRow` (label, refiner plugin, optional
    weights and options); ``refiner_config`` applies to every learned row (the row's own
    options and weights win). ``smoother`` (and its config) follows every row's refiner; unset: the
    pipeline's default (``rts``).
    The report's ``roles`` name the MLP row and the temporal rows for the regime breakdown.
    """
    predictions = [Path(p) for p in predictions]
    seen: dict[Path, Path] = {}
    for p in predictions:                          # before any work: each --pred once
        key = p.resolve() if p.exists() else p
        if key in seen:
            raise InputError("the same prediction is given twice (--pred); give each result file or "
                             "directory once", file=str(p))
        seen[key] = p
    rows = list(rows)
    labels = [str(p) for p in predictions] + [r.label for r in rows]
    twice = sorted({x for x in labels if labels.count(x) > 1})
    if twice:                                      # before any work: a long evaluation must not fail at its end
        raise InputError(f"two methods share a label ({', '.join(twice)}); name them LABEL=REFINER")
    chosen = {} if initializer is None else {"initializer": initializer}   # unset: the row's trained one
    if smoother is not None:
        chosen["smoother"] = smoother
    if smoother_config:
        chosen["smoother_config"] = dict(smoother_config)
    pipes = [Pipeline(**chosen, initializer_config=initializer_config or {}, refiner=row.refiner,
                      refiner_config=row.config(refiner_config)) for row in rows]     # every row's weights checked now
    seqs = load_sequences(data, sequences, pose_source, pose_source_config)
    methods: list[MethodErrors] = []
    roles: dict[str, Any] = {"reference": None, "temporal": []}
    for p in predictions:
        methods.append(evaluate_predictions(seqs, p, label=str(p), progress=progress))
    for row, pipe in zip(rows, pipes):
        methods.append(evaluate_pipeline(seqs, pipe, label=row.label, progress=progress))
        if row.refiner == "mlp" and roles["reference"] is None:
            roles["reference"] = row.label
        elif row.refiner in TEMPORAL_REFINERS:
            roles["temporal"].append(row.label)
    labels = [m.label for m in methods]
    if len(set(labels)) != len(labels):
        raise InputError(f"two methods share a label ({', '.join(labels)}); name them LABEL=REFINER")
    report = compare_methods(methods, str(data), n_boot=n_boot)
    report.roles = roles
    return report
