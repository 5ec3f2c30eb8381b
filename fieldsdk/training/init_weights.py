"""Fine-tuning from trained weights with fewer feature groups than they were trained on.

A refiner trained on all 370 inputs can start a model that sees only some of its feature
groups (e.g. without the pitch landmarks or the box): the input layer keeps the columns of
the groups that stay, and the feature statistics are cut to the same columns. Every other
weight is copied as it is. This is how the feature-group study (issue 11) measures a group
without training a network from scratch for each.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from fieldsdk.core.errors import WeightsError
from fieldsdk.refiners.features import FeatureConfig, FeatureStats
from fieldsdk.refiners.model import ModelSpec, RefinerModel


def feature_columns(source: FeatureConfig, target: FeatureConfig) -> np.ndarray:
    """Indices into ``source``'s feature vector of ``target``'s columns, in ``target``'s order.

    Raises :class:`WeightsError` when ``target`` enables a group that ``source`` lacks.
    """
    src = source.slices()
    missing = [g for g in target.groups if g not in src]
    if missing:
        raise WeightsError(f"the initial weights were trained without the feature group(s) {', '.join(missing)}; "
                           f"they have {', '.join(source.groups)}")
    return np.concatenate([np.arange(src[g].start, src[g].stop) for g in target.groups])


def _input_layer(net: nn.Module, in_features: int) -> tuple[nn.Module, str]:
    """The first ``nn.Linear`` reading the feature vector, and its attribute name in its parent."""
    for parent in net.modules():
        for name, child in parent.named_children():
            if isinstance(child, nn.Linear) and child.in_features == in_features:
                return parent, name
    raise WeightsError(f"no input layer with {in_features} inputs in the {type(net).__name__} network")


def narrow_features(model: RefinerModel, features: FeatureConfig) -> RefinerModel:
    """``model`` reading only ``features``' groups: input columns and statistics cut to them."""
    if features == model.spec.features:
        return model
    cols = feature_columns(model.spec.features, features)
    parent, name = _input_layer(model.net, model.spec.features.size)
    old: nn.Linear = getattr(parent, name)
    new = nn.Linear(len(cols), old.out_features, bias=old.bias is not None)
    with torch.no_grad():
        new.weight.copy_(old.weight[:, torch.from_numpy(cols)])
        if old.bias is not None:
            new.bias.copy_(old.bias)
    setattr(parent, name, new)
    fs = model.spec.feature_stats
    stats = FeatureStats(mean=[fs.mean[i] for i in cols], std=[fs.std[i] for i in cols], clip=fs.clip)
    spec = ModelSpec.model_validate(model.spec.model_dump() | {"features": features.model_dump(),
                                                               "feature_stats": stats.model_dump()})
    return RefinerModel(spec=spec, net=model.net, metadata=dict(model.metadata))
