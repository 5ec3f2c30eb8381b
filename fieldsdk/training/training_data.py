"""The data a training run prepares: the model it starts from, its data roots, windows and statistics."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterator, Sequence

from fieldsdk.core.errors import InputError, WeightsError
from fieldsdk.core.memory import release_freed_memory
from fieldsdk.core.mirror import mirror_sequence
from fieldsdk.registry import get_registry
from fieldsdk.refiners.model import RefinerModel
from fieldsdk.refiners.weights import WEIGHTS_DIR, load_model
from fieldsdk.training.config import TrainConfig
from fieldsdk.training.dataset import build_split, read_training_sequence, split_sequence_names
from fieldsdk.training.init_weights import narrow_features

#: one data root (train/ and val/ splits) or several, pooled
DataRoots = str | Path | Sequence[str | Path]


def initial_model(cfg: TrainConfig) -> RefinerModel | None:
    """The model ``cfg.init_weights`` names (fine-tuning), checked against ``cfg``; None without one.

    Mode and window must agree; the initializer may differ (a residual refiner fine-tuned onto
    another initializer's roots; the new weights record ``cfg``'s initializer)."""
    if cfg.init_weights is None:
        return None
    path = Path(cfg.init_weights)
    if not path.suffix and path.parent == Path(".") and not path.exists():
        path = WEIGHTS_DIR / f"{path}.safetensors"          # a shipped file by name, e.g. tcn
    m = load_model(path, arch=cfg.arch)
    s = m.spec
    for name, mine, theirs in (("mode", cfg.mode, s.mode), ("window", cfg.window, s.window)):
        if mine != theirs:
            raise WeightsError(f"{cfg.init_weights}: init_weights has {name} {theirs!r}, the config {mine!r}")
    try:    # fewer feature groups than the weights were trained on: cut the input layer to them
        return narrow_features(m, cfg.features)
    except WeightsError as exc:
        raise WeightsError(f"{cfg.init_weights}: {exc}") from None


def recorded_initializer_config(cfg: TrainConfig) -> dict[str, Any]:
    """Every setting of the initializer the training ran (the given ones and the defaults), as the
    weights record it: a default changed later cannot silently change what the weights run after."""
    stage = get_registry().create("initializer", cfg.initializer, dict(cfg.initializer_config))
    config = getattr(stage, "config", None)
    return config.model_dump(mode="json") if config is not None else dict(cfg.initializer_config)


def data_roots(data_root: DataRoots) -> list[Path]:
    """One data root or several, as a list of paths (a root given twice would count its clips twice: refused)."""
    roots = [Path(data_root)] if isinstance(data_root, (str, Path)) else [Path(r) for r in data_root]
    seen: dict[Path, Path] = {}
    for r in roots:
        if r.resolve() in seen:
            raise InputError(f"is given twice (also as {seen[r.resolve()]}): its clips would count twice; give "
                             "each data root once", file=str(r))
        seen[r.resolve()] = r
    return roots


class SplitSequences:
    """The sequences of one split over one data root or several, in the order given (``max_sequences``
    per root), read lazily: every root's split directory, listing and ground-truth files are checked
    when this is made (before any clip is read), and each clip is read only when iterated to.
    ``mirrored=True`` yields the originals, then their mirror images (each clip read again), the
    order the split had when the mirrors were appended to a list of every clip."""

    def __init__(self, data_root: DataRoots, split: str, max_sequences: int | None, mirrored: bool = False):
        self.listed = [split_sequence_names(r, split, max_sequences) for r in data_roots(data_root)]
        self.mirrored = mirrored

    def __len__(self) -> int:
        return sum(len(names) for _, names in self.listed) * (2 if self.mirrored else 1)

    def __iter__(self) -> Iterator:
        for copy in ((False, True) if self.mirrored else (False,)):
            for d, names in self.listed:
                for n in names:
                    s = read_training_sequence(d, n)
                    yield mirrored_copy(s) if copy else s


def mirrored_copy(seq):
    """A training clip's mirror image (:mod:`fieldsdk.core.mirror`, ground truth included), named ``NAME-mirror``."""
    m = mirror_sequence(seq)
    m.name = f"{seq.name}-mirror"
    return m


def prepare_data(cfg: TrainConfig, data_root: DataRoots, progress: bool = True):
    """Train and val :class:`SplitData` and the statistics (from train only).

    ``data_root`` is one root with train/ and val/ splits or several, whose splits are pooled
    (e.g. clips on the operator camera beside clips on the real camera rigs).
    """
    kw = dict(initializer=cfg.initializer, initializer_config=cfg.initializer_config, features=cfg.features,
              mode=cfg.mode, window=cfg.window, stride=cfg.stride, progress=progress)
    # every root of both splits is checked before any clip is read; the clips are then read one at a
    # time (a split's arrays are built clip by clip, so its observations are never all in memory)
    tr_seqs = SplitSequences(data_root, cfg.data.train, cfg.data.max_sequences, mirrored=cfg.data.mirror)
    va_seqs = SplitSequences(cfg.data.val_roots or data_root, cfg.data.val, cfg.data.max_val_sequences)
    init = initial_model(cfg)
    stats = {} if init is None else {"feature_stats": init.spec.feature_stats, "target_stats": init.spec.target_stats}
    train, fstats, tstats = build_split(tr_seqs, window_stride=cfg.data.frame_stride, name="train", **stats, **kw)
    val, _, _ = build_split(va_seqs, feature_stats=fstats, target_stats=tstats, name="val", **kw)
    release_freed_memory()

    def label(roots) -> str | list[str]:            # one root as itself, several as a list
        roots = [str(r) for r in roots]
        return roots[0] if len(roots) == 1 else roots

    train.description["root"] = label(data_roots(data_root))
    val.description["root"] = label(cfg.data.val_roots or data_roots(data_root))
    return train, val, fstats, tstats
