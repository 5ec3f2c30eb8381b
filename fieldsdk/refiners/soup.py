"""Weight soups: one refiner whose parameters are the weighted average of several fine-tunes of one source.

Fine-tunes that start from the same weights (other seeds, other data, another rate) stay in one basin
of the loss, so the average of their parameters is a network of the same size that often does better
than each (Wortsman et al., *Model soups*, ICML 2022); the shipped ``tcn`` is one (G5 and G6, half and
half). Averaging is only meaningful between files that describe the same model: the same
architecture, inputs, windows, initializer and feature and target statistics (a fine-tune takes its
source's statistics over); anything else is refused, naming the first difference.

The soup's metadata records what it was made of (each part's name, file, SHA-256 and training record)
and the mixing weights; ``fieldsdk refiners --weights SOUP`` shows them.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import torch

from fieldsdk.core.errors import FieldsdkError, WeightsError
from fieldsdk.refiners.model import RefinerModel
from fieldsdk.refiners.weights import file_digest, load_model, save_model
from fieldsdk.registry import get_registry

__all__ = ["weight_soup", "save_weight_soup"]


def _first_difference(a: Any, b: Any, where: str = "") -> str | None:
    """The dotted path of the first field where two JSON-like values differ (None: equal)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            d = _first_difference(a.get(k), b.get(k), f"{where}.{k}" if where else str(k))
            if d is not None:
                return d
        return None
    return None if a == b else (where or "value")


def _comparable_spec(model: RefinerModel) -> dict[str, Any]:
    """The spec as JSON, its initializer settings resolved to every value they run with (a file that
    records ``{}``, the defaults, equals one that records the same defaults spelt out)."""
    spec = model.spec.model_dump(mode="json")
    try:
        stage = get_registry().create("initializer", model.spec.initializer, dict(model.spec.initializer_config))
        config = getattr(stage, "config", None)
        if config is not None:
            spec["initializer_config"] = config.model_dump(mode="json")
    except FieldsdkError:
        pass                                # an initializer not installed here: compare as recorded
    return spec


def weight_soup(paths: Sequence[str | Path], weights: Sequence[float] | None = None,
                names: Sequence[str] | None = None) -> RefinerModel:
    """The weighted average of the refiners in ``paths`` (equal weights by default).

    ``weights`` are normalised to sum to 1 (each must be > 0); ``names`` label the parts in the
    metadata (default: the file names without suffix). Raises :class:`WeightsError` when fewer than
    two files are given, a weight is not positive, or two files do not describe the same model.
    """
    paths = [Path(p) for p in paths]
    if len(paths) < 2:
        raise WeightsError(f"a weight soup needs at least two weights files, got {len(paths)}")
    if weights is None:
        weights = [1.0] * len(paths)
    if len(weights) != len(paths):
        raise WeightsError(f"{len(weights)} mixing weights for {len(paths)} files; give one per file")
    if not all(math.isfinite(w) and w > 0 for w in weights):
        raise WeightsError(f"mixing weights must be finite and > 0, got {list(weights)}")
    names = list(names) if names is not None else [p.stem for p in paths]
    if len(names) != len(paths):
        raise WeightsError(f"{len(names)} names for {len(paths)} files; give one per file")
    total = float(sum(weights))
    mix = [float(w) / total for w in weights]
    models = [load_model(p) for p in paths]
    first = _comparable_spec(models[0])
    for p, m in zip(paths[1:], models[1:]):
        diff = _first_difference(first, _comparable_spec(m))
        if diff is not None:
            raise WeightsError(f"{p}: its {diff} differs from {paths[0]}'s; a weight soup averages fine-tunes "
                               "of one source (same network, inputs, windows, initializer and statistics)")
    states = [m.net.state_dict() for m in models]
    soup = {}
    for k, v in states[0].items():
        if not v.is_floating_point():
            if any(not torch.equal(s[k], v) for s in states[1:]):
                raise WeightsError(f"{paths[0]}: tensor '{k}' is not a float and differs between the files; "
                                   "it cannot be averaged")
            soup[k] = v.clone()
            continue
        acc = torch.zeros_like(v, dtype=torch.float64)
        for w, s in zip(mix, states):
            acc += w * s[k].double()
        soup[k] = acc.to(v.dtype)
    out = RefinerModel.create(models[0].spec)
    out.net.load_state_dict(soup)
    out.metadata = {"training": {"soup": {
        "weights": mix,
        "of": [{"name": n, "path": str(p), "sha256": file_digest(p), "training": m.metadata.get("training", {})}
               for n, p, m in zip(names, paths, models)]}}, "metrics": {}}
    return out


def save_weight_soup(paths: Sequence[str | Path], out: str | Path, weights: Sequence[float] | None = None,
                     names: Sequence[str] | None = None, dtype: str = "float32") -> Path:
    """:func:`weight_soup` written to ``out`` (atomically, safetensors; ``dtype`` float32 or float16)."""
    soup = weight_soup(paths, weights, names)
    return save_model(out, soup, dtype=dtype)
