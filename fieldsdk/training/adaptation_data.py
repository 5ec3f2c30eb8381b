"""Unlabeled clips for adaptation: settings, refusal checks, feet at rest, flat arrays and windows.

:func:`prepare_clips` reads no ground truth: it runs the initializer and the source model
once per clip and keeps, per player-frame, what the label-free terms of
:mod:`fieldsdk.training.adaptation_losses` need (features, initial root, relative pose,
2D keypoints, cameras, the foot joint of each side and whether it is at rest), plus the
source model's root at every window position (for the trust region).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Annotated, Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator
from tqdm.auto import tqdm

from fieldsdk.core import geometry as geo
from fieldsdk.core.data import Sequence
from fieldsdk.core.errors import InputError
from fieldsdk.refiners.box_convention import BoxConventionSetting, matched_sequence
from fieldsdk.refiners.model import RefinerModel
from fieldsdk.refiners.windows import overlap_average
from fieldsdk.training.adaptation_losses import FEET

FIELDS = ("x", "in_mask", "init", "pose3d", "kp2d", "jvalid", "K", "dist", "R", "t", "foot", "rest", "ground",
          "gvalid")


#: the label-free terms (the names of ``criterion_weights``)
LABEL_FREE = ("reprojection", "smoothness", "contact", "consistency", "box_ground")


class AdaptConfig(BaseModel):
    """Settings of :func:`adapt` (recorded in the adapted weights' metadata)."""

    # every number finite (no NaN, no infinity)
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    steps: int = Field(300, ge=0, description="optimizer steps at most")
    box_convention: BoxConventionSetting = Field("match", description=(
        "the boxes adapted on, as the refiners' option of that name feeds them at inference (match, its "
        "default: mapped toward the training convention; auto: as the source weights were trained); "
        "recorded in the adapted weights' features.box_convention, so auto finds it there"))
    batch_size: int = Field(32, ge=1, description="windows per step")
    chunk: int = Field(4, ge=1, description="consecutive windows of one track per batch slot (they overlap)")
    lr: float = Field(2e-5, gt=0)
    grad_clip: float = Field(1.0, gt=0)
    reprojection: float = Field(1.0, ge=0, description="weight of the robust reprojection term")
    smoothness: float = Field(1.0, ge=0, description="weight of the root speed/acceleration term")
    contact: float = Field(1.0, ge=0, description="weight of the feet-at-rest term")
    consistency: float = Field(1.0, ge=0, description="weight of the overlapping-window term")
    box_ground: float = Field(0.0, ge=0, description=(
        "weight of the root's horizontal distance to the pitch point under the box's bottom centre"))
    reprojection_joints: Literal["all", "hips"] = Field("all", description=(
        "joints the reprojection term reads: the whole anchored skeleton, or the hips only (free of bone lengths)"))
    trust: float = Field(1.0, ge=0, description="weight of the trust region on the output change")
    trust_radius_m: float = Field(0.3, gt=0, description="free output change vs the source model, metres")
    l2sp: float = Field(1.0, ge=0, description="weight of the squared weight distance to the source")
    v_max: float = Field(10.0, gt=0, description="root speed players stay under, m/s")
    a_max: float = Field(15.0, gt=0, description="root acceleration players stay under, m/s^2")
    rest_height_m: float = Field(0.05, gt=0, description="a foot within this of the pose's lowest point may rest")
    rest_speed: float = Field(1.5, gt=0, description="...if the source model moves it slower than this, m/s")
    criterion_weights: dict[str, Annotated[float, Field(ge=0, allow_inf_nan=False)]] = Field(
        {"reprojection": 10.0, "smoothness": 1.0, "contact": 1.0, "consistency": 0.0}, description=(
            "weights of the source-normalised label-free terms in the early-stopping criterion: the data term "
            "(reprojection) dominates, the priors the model can satisfy by drifting count less, and window "
            "consistency not at all (inference averages the windows anyway); chosen on a tuning condition "
            "of the simulator, see docs/adaptation.md"))
    eval_every: int = Field(25, ge=1, description="steps between evaluations of the label-free criterion")
    patience: int = Field(4, ge=1, description="evaluations without a better criterion before stopping")
    select: Literal["criterion", "last"] = Field("criterion", description=(
        "keep the weights with the best criterion (early stopping), or the last step's (studies of the guards)"))
    guard: Literal["large-gain", "none"] = Field("large-gain", description=(
        "keep the selected weights only if, on the held-out tracks, the data term (reprojection) fell by at least "
        "min_data_gain or the root-motion term (smoothness) by min_motion_gain vs the source model, else return "
        "the source weights ('large-gain'); or keep them whatever they did ('none', the behaviour before)"))
    min_data_gain: float = Field(0.15, ge=0, lt=1, description=(
        "relative fall of the held-out data term that lets the 'large-gain' guard adopt (0.15: 15 %)"))
    min_motion_gain: float = Field(0.13, ge=0, lt=1, description=(
        "relative fall of the held-out root-motion term that lets the 'large-gain' guard adopt (0.13: 13 %; "
        "0.10 adopted a harmful run, docs/adaptation.md)"))
    holdout: float = Field(0.2, gt=0, lt=1, description="share of tracks held out for the criterion")
    max_holdout_windows: int = Field(1024, ge=1)
    max_frames: int | None = Field(12_500, ge=1, description=(
        "adapt on at most this many frames per clip: a longer clip is adapted on evenly spaced segments of "
        "segment_frames totalling this many (12,500 = 50 segments of 250 frames, ~4.6 % of a 90-minute match "
        "at 50 fps: about 2 minutes on 2 cores, docs/adaptation.md); null: every frame of every clip"))
    segment_frames: int = Field(250, ge=41, description="length of those segments")
    min_frames: int = Field(41, ge=2, description="refuse a clip shorter than this (one window)")
    min_player_frames: int = Field(400, ge=1, description="refuse a clip with fewer answered player-frames")
    min_joint_share: float = Field(0.5, ge=0, le=1, description="refuse a clip with fewer observed 2D joints")
    seed: int = 0
    threads: int | None = Field(1, ge=1, description="torch CPU threads (None: torch's default)")

    @model_validator(mode="after")
    def _a_segment_fits(self) -> "AdaptConfig":
        if self.max_frames is not None and self.max_frames < self.segment_frames:
            raise ValueError(f"max_frames {self.max_frames} is less than one segment (segment_frames "
                             f"{self.segment_frames}): a long clip is adapted on whole segments; expected "
                             "segment_frames <= max_frames")
        return self

    @field_validator("criterion_weights")
    @classmethod
    def _known_terms(cls, value: dict[str, float]) -> dict[str, float]:
        unknown = [k for k in value if k not in LABEL_FREE]
        if unknown:
            raise ValueError(f"{', '.join(unknown)} is not a label-free term "
                             f"(expected some of: {', '.join(LABEL_FREE)})")
        if not any(w > 0 for w in value.values()):
            raise ValueError("every weight is 0: the criterion could not tell two models apart (expected at least "
                             "one weight > 0)")
        return value


@dataclass
class AdaptData:
    """Flat ``(M, ...)`` player-frame tensors of every clip, windows ``(W, L)`` and their tracks."""

    arrays: dict[str, torch.Tensor]
    windows: torch.Tensor
    unique: torch.Tensor
    track: torch.Tensor               # (W,) global track id
    fps: float
    source_root: torch.Tensor | None = None   # (W, L, 3) the source model's root per window position

    def batch(self, idx) -> dict[str, torch.Tensor]:
        idx = torch.as_tensor(idx, dtype=torch.long)
        flat = self.windows[idx]
        out = {k: v[flat] for k, v in self.arrays.items()}
        out.update(unique=self.unique[idx], flat=flat, source_root=self.source_root[idx])
        return out


def clip_digest(seq: Sequence) -> str:
    """SHA-256 of a clip's observations and cameras (what adaptation reads)."""
    h = hashlib.sha256()
    o, c = seq.observations, seq.cameras
    for a in (o.boxes, o.keypoints_2d, o.pose_3d, o.joint_valid, c.K, c.R, c.t, c.dist):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def check_clip(seq: Sequence, valid: np.ndarray, cfg: AdaptConfig) -> None:
    """Refuse (one-line :class:`InputError`) a clip too short or too poorly observed to adapt on."""
    T = seq.num_frames
    if T < cfg.min_frames:
        raise InputError(f"clip has {T} frames; adaptation needs at least {cfg.min_frames} (one window)",
                         file=seq.name)
    n = int(valid.sum())
    if n < cfg.min_player_frames:
        raise InputError(f"only {n} player-frames have an initial root; adaptation needs at least "
                         f"{cfg.min_player_frames}", file=seq.name)
    share = float(seq.observations.joint_valid[valid].mean())
    if share < cfg.min_joint_share:
        raise InputError(f"only {share:.1%} of the 2D joints are observed on answered player-frames; "
                         f"adaptation needs at least {cfg.min_joint_share:.1%}", file=seq.name)


def rest_feet(seq: Sequence, root_cam: np.ndarray, cfg: AdaptConfig) -> tuple[np.ndarray, np.ndarray]:
    """Per side (right, left): the lowest foot joint ``(T, N, 2)`` and whether it is at rest ``(T, N, 2)``.

    At rest: within ``rest_height_m`` of the pose's lowest foot point (heights from the
    relative pose turned to the pitch frame), observed, below 0.3 m and moving slower than
    ``rest_speed`` over ±2 frames where ``root_cam`` (the source model's root) puts it.
    """
    o, c = seq.observations, seq.cameras
    pw = np.einsum("tji,tnkj->tnki", c.R, o.pose_3d)                          # pitch-oriented pose
    h = np.where(o.joint_valid, pw[..., 2], np.inf)
    joint = np.zeros(root_cam.shape[:2] + (2,), np.int64)
    height = np.zeros(root_cam.shape[:2] + (2,))
    for s, feet in enumerate(FEET):
        k = np.argmin(h[..., list(feet)], -1)
        joint[..., s] = np.asarray(feet)[k]
        height[..., s] = np.take_along_axis(h, joint[..., s:s + 1], -1)[..., 0]
    low = height.min(-1, keepdims=True)
    foot_cam = root_cam[..., None, :] + np.take_along_axis(o.pose_3d, joint[..., None], 2)
    fw = np.einsum("tji,tnsj->tnsi", c.R, foot_cam - c.t[:, None, None, :])   # (T, N, 2, 3)
    speed = np.full(height.shape, np.inf)
    if len(fw) > 4:
        speed[2:-2] = np.linalg.norm(fw[4:, ..., :2] - fw[:-4, ..., :2], axis=-1) * seq.fps / 4
    with np.errstate(invalid="ignore"):
        rest = np.isfinite(height) & (height - low < cfg.rest_height_m) & (fw[..., 2] < 0.3) \
            & (speed < cfg.rest_speed)
    return joint, rest & np.isfinite(fw).all(-1)


def box_ground_points(seq: Sequence) -> tuple[np.ndarray, np.ndarray]:
    """The pitch point ``(T, N, 3)`` under each box's bottom centre (its ray meets z = 0), and where it exists."""
    b, c = seq.observations.boxes, seq.cameras
    uv = np.stack((0.5 * (b[..., 0] + b[..., 2]), b[..., 3]), -1)
    with torch.no_grad():
        rays, ok = geo.pixel_rays(torch.from_numpy(uv).double(), torch.from_numpy(c.K).double(),
                                  torch.from_numpy(c.dist).double())
        q, _, code = geo.intersect_ground(rays, torch.from_numpy(c.R).double(), torch.from_numpy(c.t).double())
    q = q.numpy()
    ok = ok.numpy() & (code.numpy() == 0) & np.isfinite(q).all(-1)
    return np.where(ok[..., None], q, 0.0), ok


def segment_starts(T: int, cfg: AdaptConfig) -> np.ndarray | None:
    """First frames of the evenly spaced ``segment_frames`` segments a clip of ``T`` frames is adapted on
    (``max_frames`` in all at most), or None where the whole clip is used."""
    if cfg.max_frames is None or T <= cfg.max_frames:
        return None
    n = max(1, cfg.max_frames // cfg.segment_frames)
    return np.linspace(0, T - cfg.segment_frames, n).astype(int)


def segment_clip(name: str) -> str | None:
    """The clip a segment named by :func:`segment_name` was cut from (None: not a segment)."""
    return name.rsplit("@", 1)[0] if "@" in name else None


def segment_name(name: str, start: int) -> str:
    """The name a segment of clip ``name`` starting at frame ``start`` goes by (in the adapted file's metadata)."""
    return f"{name}@{start}"


def sample_segments(seq: Sequence, cfg: AdaptConfig) -> list[Sequence]:
    """The clip itself, or evenly spaced ``segment_frames`` segments of it totalling ``max_frames`` at most."""
    starts = segment_starts(seq.num_frames, cfg)
    if starts is None:
        return [seq]
    return [seq.slice(slice(a, a + cfg.segment_frames)).model_copy(update={"name": segment_name(seq.name, a)})
            for a in starts]


def prepare_clips(model: RefinerModel, seqs: list[Sequence], initializer, cfg: AdaptConfig,
                  progress: bool = False) -> AdaptData:
    """Features, windows, the source model's roots and the feet at rest of every clip (no ground truth)."""
    parts, wins, uniq, tracks, src_roots, offset, n_tracks = [], [], [], [], [], 0, 0
    ts = model.spec.target_stats
    mean, std = np.asarray(ts.mean), np.asarray(ts.std)
    residual = model.spec.mode == "residual"
    for seq in tqdm(seqs, desc="preparing clips", disable=not progress, leave=False):
        if model.spec.features.box_convention == "match":
            seq = matched_sequence(seq)
        init = initializer.initialize(seq)
        check_clip(seq, init.valid, cfg)
        o, c = seq.observations, seq.cameras
        T, N = o.shape
        x = model.features(seq, init)
        w, _ = model.windows(init.valid)
        wm = init.valid[w.frames, w.player[:, None]]
        y = model.predict_windows(torch.from_numpy(x[w.frames, w.player[:, None]]), torch.from_numpy(wm)).numpy()
        d = model.denormalise(overlap_average(y, w, wm & w.unique, (T, N)))
        src = init.root_cam + d if residual else d                              # the source model's answer
        joint, rest = rest_feet(seq, np.where(np.isfinite(src), src, init.root_cam), cfg)
        base = np.nan_to_num(init.root_cam)[w.frames, w.player[:, None]] if residual else 0.0
        src_roots.append((base + y * std + mean).astype(np.float32))            # (W, L, 3) per window
        jv = o.joint_valid
        ground, gvalid = box_ground_points(seq)

        def flat(a):
            return np.ascontiguousarray(a.reshape(T * N, *a.shape[2:]))

        def per_frame(a):
            return np.repeat(a[:, None], N, 1).reshape(T * N, *a.shape[1:]).astype(np.float32)

        parts.append({
            "x": flat(x), "in_mask": flat(init.valid), "init": flat(np.nan_to_num(init.root_cam)).astype(np.float32),
            "pose3d": flat(np.where(jv[..., None], o.pose_3d, 0.0)).astype(np.float32),
            "kp2d": flat(np.where(jv[..., None], o.keypoints_2d, 0.0)).astype(np.float32), "jvalid": flat(jv),
            "K": per_frame(c.K), "dist": per_frame(c.dist), "R": per_frame(c.R), "t": per_frame(c.t),
            "foot": flat(joint), "rest": flat(rest), "ground": flat(ground).astype(np.float32),
            "gvalid": flat(gvalid & init.valid)})
        wins.append(offset + w.frames * N + w.player[:, None])
        uniq.append(w.unique)
        _, tr = np.unique(w.player, return_inverse=True)
        tracks.append(n_tracks + tr)
        n_tracks += int(tr.max()) + 1 if len(tr) else 0
        offset += T * N
    arrays = {k: torch.from_numpy(np.concatenate([p[k] for p in parts])) for k in FIELDS}
    return AdaptData(arrays, torch.from_numpy(np.concatenate(wins)), torch.from_numpy(np.concatenate(uniq)),
                     torch.from_numpy(np.concatenate(tracks)), fps=float(seqs[0].fps),
                     source_root=torch.from_numpy(np.concatenate(src_roots)))
