"""Training data: FIFA-layout split directories -> flat player-frame arrays + window indices.

A data root holds ``train/``, ``val/`` and ``test/``, each a FIFA-layout directory with
``joints_3d_gt/`` (what ``fieldsdk synth`` writes). Every player-frame of every sequence
becomes one row of flat arrays (no copy per window); a window is a ``(L,)`` row of flat
indices, so the 41/8 overlap costs no memory.
"""

from __future__ import annotations

import json

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import torch
from tqdm.auto import tqdm

from fieldsdk.core import geometry as geo
from fieldsdk.core.data import Sequence
from fieldsdk.core.errors import InputError
from fieldsdk.refiners.box_convention import matched_sequence
from fieldsdk.refiners.features import STATS_CHUNK_ROWS, FeatureConfig, FeatureStats, sequence_features
from fieldsdk.io.fifa import read_sequence, sequence_names
from fieldsdk.core.joints import AIRBORNE_M, foot_clearance, root_of
from fieldsdk.refiners.model import TargetStats
from fieldsdk.registry import get_registry
from fieldsdk.refiners.windows import track_windows

#: per player-frame arrays a batch gathers (name -> trailing shape)
FIELDS = ("x", "in_mask", "tgt_mask", "init", "gt_root", "gt_joints", "gt_jmask", "pose3d", "kp2d",
          "jvalid", "K", "dist", "airborne")


@dataclass
class SplitData:
    """One split as flat ``(M, ...)`` tensors over its player-frames and ``(W, L)`` windows."""

    arrays: dict[str, torch.Tensor]
    windows: torch.Tensor            # (W, L) long, flat indices
    unique: torch.Tensor             # (W, L) bool
    description: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.windows.shape[0])

    @property
    def player_frames(self) -> int:
        return int(self.arrays["tgt_mask"].sum())

    def window_weights(self, airborne_weight: float = 1.0) -> np.ndarray | None:
        """Sampling weight per window: ``airborne_weight`` where a frame of it is airborne, else 1.

        None when every weight is 1 (uniform sampling).
        """
        if airborne_weight == 1.0:
            return None
        air = self.arrays["airborne"][self.windows].any(-1).numpy()
        if not air.any():
            return None
        return np.where(air, airborne_weight, 1.0)

    def batch(self, idx: np.ndarray | torch.Tensor) -> dict[str, torch.Tensor]:
        """Window batch: every field gathered to ``(B, L, ...)``, plus ``unique``."""
        idx = torch.as_tensor(idx, dtype=torch.long)
        flat = self.windows[idx]
        out = {k: v[flat] for k, v in self.arrays.items()}
        out["unique"] = self.unique[idx]
        return out


def split_dir(root: str | Path, split: str) -> Path:
    d = Path(root) / split
    if not d.is_dir():
        raise InputError(f"missing split directory '{split}/'; expected a data root with train/, val/, test/ "
                         "FIFA-layout directories (e.g. from `fieldsdk synth`)", file=str(d))
    return d


def refuse_held_out_model(root: str | Path) -> None:
    """Refuse a data set simulated with a held-out observation model (``blind``, ``blind2``): they are
    for test sets only."""
    for m in (Path(root) / "synth_manifest.json", Path(root).parent / "synth_manifest.json"):
        try:
            model = json.loads(m.read_text())["config"]["noise"].get("model")
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            continue
        if model in ("blind", "blind2"):
            raise InputError(f"simulated with the held-out '{model}' observation model (noise.model = {model}), "
                             "which is for test sets only: training or selecting on it would make it "
                             "no longer held out", file=str(m))


def split_sequence_names(root: str | Path, split: str, max_sequences: int | None = None) -> tuple[Path, list[str]]:
    """The split directory of ``root`` and the names of its sequences (at most ``max_sequences``), every
    listed sequence's files checked, ground truth included: what can be refused before any is read."""
    refuse_held_out_model(root)
    d = split_dir(root, split)
    names = sequence_names(d)[:max_sequences]
    for n in names:
        if not (d / "joints_3d_gt" / f"{n}.npy").is_file():
            raise _no_ground_truth(d)
    return d, names


def _no_ground_truth(d: Path) -> InputError:
    return InputError("training needs ground truth: joints_3d_gt/ is missing", file=str(d / "joints_3d_gt"))


def read_training_sequence(d: Path, name: str) -> Sequence:
    """One sequence of a split directory, refused without ground truth."""
    s = read_sequence(d, name)
    if s.joints_world_gt is None:
        raise _no_ground_truth(d)
    return s


def load_split_sequences(root: str | Path, split: str, max_sequences: int | None = None) -> list[Sequence]:
    d, names = split_sequence_names(root, split, max_sequences)
    return [read_training_sequence(d, n) for n in names]


def ground_truth_camera(seq: Sequence) -> np.ndarray:
    """``(T, N, 25, 3)`` ground-truth joints in camera axes (NaN where absent)."""
    T, N = seq.observations.shape
    gt = torch.from_numpy(seq.joints_world_gt.reshape(T, N * 25, 3))
    c = seq.cameras
    return geo.world_to_camera(gt, torch.from_numpy(c.R), torch.from_numpy(c.t)).numpy().reshape(T, N, 25, 3)


def sequence_arrays(seq: Sequence, initializer, features: FeatureConfig) -> dict[str, np.ndarray]:
    """The per player-frame arrays of one sequence, flattened to ``(T*N, ...)`` (raw features)."""
    if features.box_convention == "match" and features.box_source == "detector":
        seq = matched_sequence(seq)
    o, c = seq.observations, seq.cameras
    T, N = o.shape
    init = initializer.initialize(seq)
    gt_cam = ground_truth_camera(seq)
    gt_root = root_of(gt_cam)
    gt_jmask = np.isfinite(gt_cam).all(-1)
    in_mask = init.valid
    tgt_mask = in_mask & np.isfinite(gt_root).all(-1)
    x = sequence_features(seq, features, init.extras.get("ground_cam"))
    jv = o.joint_valid
    f32 = np.float32

    def flat(a: np.ndarray) -> np.ndarray:
        return a.reshape(T * N, *a.shape[2:])

    return {
        "x": flat(x), "in_mask": flat(in_mask), "tgt_mask": flat(tgt_mask),
        "init": flat(np.nan_to_num(init.root_cam)).astype(f32),
        "gt_root": flat(np.nan_to_num(gt_root)).astype(f32),
        "gt_joints": flat(np.nan_to_num(gt_cam)).astype(f32), "gt_jmask": flat(gt_jmask),
        "pose3d": flat(np.where(jv[..., None], o.pose_3d, 0.0)).astype(f32),
        "kp2d": flat(np.where(jv[..., None], o.keypoints_2d, 0.0)).astype(f32), "jvalid": flat(jv),
        "K": np.repeat(c.K[:, None], N, 1).reshape(T * N, 3, 3).astype(f32),
        "dist": np.repeat(c.dist[:, None], N, 1).reshape(T * N, 2).astype(f32),
        "airborne": flat(np.nan_to_num(foot_clearance(seq.joints_world_gt), nan=0.0) > AIRBORNE_M),
        "_valid_tn": in_mask,
    }


def build_split(seqs: Iterable[Sequence], *, initializer: str = "ray-ground", initializer_config=None,
                features: FeatureConfig | None = None, mode: str = "residual", window: int = 41,
                stride: int = 8, feature_stats: FeatureStats | None = None,
                target_stats: TargetStats | None = None, window_stride: int = 1,
                progress: bool = False, name: str = "", total: int | None = None
                ) -> tuple[SplitData, FeatureStats, TargetStats]:
    """Flat arrays and windows of ``seqs``; fits the statistics when they are not given (training split).

    ``seqs`` may be a lazy iterable (``total`` its length, for the progress bar): each sequence is
    needed only while its own arrays are built, so a caller that reads them one at a time holds one
    clip's observations at once, not the split's. Only the player-frames some window reads, or the
    initializer answered, are kept as rows (an absent track slot outside every window is never
    gathered), and the split's arrays are joined field by field, so memory peaks near the
    arrays' own size."""
    features = features or FeatureConfig()
    init_stage = get_registry().create("initializer", initializer, initializer_config or {})
    parts, wins, uniq, offset = [], [], [], 0
    names, sources = [], set()
    if total is None and hasattr(seqs, "__len__"):
        total = len(seqs)
    for seq in tqdm(seqs, desc=f"features {name}".strip(), disable=not progress, leave=False, total=total):
        a = sequence_arrays(seq, init_stage, features)
        names.append(seq.name)
        sources.add(str(seq.source))
        del seq
        valid = a.pop("_valid_tn")
        N = valid.shape[1]
        w = track_windows(valid, window, stride)
        if window_stride > 1:
            keep = np.arange(len(w)) % window_stride == 0
            w.frames, w.player, w.unique = w.frames[keep], w.player[keep], w.unique[keep]
        flat = w.frames * N + w.player[:, None]
        rows = np.zeros(len(a["x"]), bool)
        rows[flat.reshape(-1)] = True
        rows |= a["in_mask"]
        new_index = np.cumsum(rows) - 1
        wins.append(offset + new_index[flat])
        uniq.append(w.unique)
        parts.append({k: a[k][rows] for k in FIELDS})
        offset += int(rows.sum())
        del a
    arrays = {}
    for k in FIELDS:                # field by field: each field's parts are freed once joined
        arrays[k] = np.concatenate([p.pop(k) for p in parts])
    del parts
    if feature_stats is None:
        x, m = arrays["x"], arrays["in_mask"]
        chunk = STATS_CHUNK_ROWS
        feature_stats = FeatureStats.fit(x[i:i + chunk][m[i:i + chunk]] for i in range(0, max(len(x), 1), chunk))
    arrays["x"] = feature_stats.apply(arrays["x"], inplace=True)
    if target_stats is None:
        m = arrays["tgt_mask"]
        tgt = arrays["gt_root"][m].astype(np.float64)
        if mode == "residual":
            tgt = tgt - arrays["init"][m]
        target_stats = TargetStats(mean=tgt.mean(0).tolist(), std=np.maximum(tgt.std(0), 1e-3).tolist())
    W = np.concatenate(wins) if wins else np.zeros((0, window), np.int64)
    U = np.concatenate(uniq) if uniq else np.zeros((0, window), bool)
    desc = {"sequences": names, "source": sorted(sources),
            "player_frames": int(arrays["tgt_mask"].sum()), "windows": int(len(W))}
    data = SplitData({k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in arrays.items()},
                     torch.from_numpy(W), torch.from_numpy(U), desc)
    return data, feature_stats, target_stats
