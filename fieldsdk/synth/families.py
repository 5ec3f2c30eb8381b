"""Observation-model families: upstream errors that differ in kind, not only in scale.

A learned refiner trained on one error model learns that model's systematic quirks; the
families let fieldsdk train over many and test on held-out ones (issue 11). Each kind of
upstream output has its own families, chosen in :class:`~fieldsdk.synth.config.NoiseConfig`:

* 2D keypoints (``family2d``): ``independent`` (the default: noise growing as boxes shrink,
  :func:`fieldsdk.synth.noise.keypoint_noise`); ``heatmap`` (a heatmap decoder: positions
  quantised to a grid of ``box height / 64``, left/right leg swaps, systematic per-joint
  offsets, feet drawn toward heel or toe per track); ``drift`` (slow temporally correlated
  drift of the whole body and of each part, little white noise).
* relative 3D pose (``family3d``): ``orient-scale`` (the default,
  :func:`fieldsdk.synth.noise.pose_noise`); ``depth-scale`` (the pose stretched or
  flattened along the camera depth axis per track, jittery joint noise); ``bone-bias``
  (per-track bone-length bias of legs, arms and torso, over-smoothed in time: the pose
  lags the motion); ``orientation`` (large global orientation error about the root,
  jittery).
* boxes (``box``): ``tight`` (the default, :func:`fieldsdk.synth.noise.box_noise`),
  ``padded`` (a per-clip padding on every side, a per-track offset and strong jitter) or
  ``broadcast`` (calibrated on the real FIFA broadcast boxes of ``../shared/data``: about 10 %
  taller than ``tight`` and almost free of jitter, :func:`broadcast_boxes`).

``randomise`` draws a family per clip from the matching ``pool`` and a strength factor
(domain randomisation). On top of any 2D family, training data can carry *systematic 2D
biases* (``bias2d_*``, issue 11 part 2): a per-track offset of the whole body and of each
body part, constant or changing linearly through the clip, its size drawn per clip — what
a detector's systematic error looks like to a refiner, without copying a held-out family's
temporal form. The defaults consume the noise stream exactly as before, so default data
are unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fieldsdk.core.data import ordered_xyxy
from fieldsdk.core.joints import root_of, scale_bones
from fieldsdk.synth.config import NoiseConfig
from fieldsdk.synth.noise import PARTS, _PART_OF, _rotations, box_noise, keypoint_noise, outliers_and_missing, pose_noise
from fieldsdk.synth.processes import ar1, episodes

FAMILIES_2D: tuple[str, ...] = ("independent", "heatmap", "drift")
FAMILIES_3D: tuple[str, ...] = ("orient-scale", "depth-scale", "bone-bias", "orientation")
BOX_CONVENTIONS: tuple[str, ...] = ("tight", "padded", "broadcast")

#: Left/right pairs below the hips (knees, ankles, toes, heels) that a heatmap decoder swaps.
LEG_SWAPS = ((10, 13), (11, 14), (22, 19), (23, 20), (24, 21))
#: Foot joints of each side: (ankle, big toe, small toe, heel).
FEET = ((11, 22, 23, 24), (14, 19, 20, 21))


@dataclass(frozen=True)
class FamilyDraw:
    """The families one clip uses and the strength factor of their parameters."""

    family2d: str
    family3d: str
    box: str
    strength2d: float = 1.0
    strength3d: float = 1.0
    strength_box: float = 1.0
    bias2d: float = 0.0
    bias_box: float = 0.0

    @property
    def is_default(self) -> bool:
        return (self.family2d, self.family3d, self.box) == ("independent", "orient-scale", "tight") and \
            (self.strength2d, self.strength3d, self.strength_box, self.bias2d, self.bias_box) == \
            (1.0, 1.0, 1.0, 0.0, 0.0)


def draw_families(cfg: NoiseConfig, rng: np.random.Generator) -> FamilyDraw:
    """Resolve ``randomise`` fields (family from the pool, strength in ``cfg.strength``); no draw otherwise."""
    def pick(value: str, pool: tuple[str, ...], strength: tuple[float, float] | None) -> tuple[str, float]:
        if value != "randomise":
            return value, 1.0
        lo, hi = strength or cfg.strength
        return str(pool[int(rng.integers(len(pool)))]), float(rng.uniform(lo, hi))

    f2, s2 = pick(cfg.family2d, tuple(cfg.pool2d), cfg.strength2d)
    f3, s3 = pick(cfg.family3d, tuple(cfg.pool3d), cfg.strength3d)
    fb, sb = pick(cfg.box, tuple(cfg.pool_box), cfg.strength_box)
    biased = cfg.bias2d_body_rel > 0 or cfg.bias2d_part_rel > 0 or cfg.bias2d_ramp_rel > 0
    # the biases draw from a child stream, so a biased clip shares every other error with the unbiased one
    bias2d = float(rng.spawn(1)[0].uniform(0.0, 1.0)) if biased else 0.0
    # the box biases from a child stream of their own, spawned only when on (data without them unchanged)
    bias_box = float(rng.spawn(1)[0].uniform(0.0, 1.0)) if cfg.bias_box_rel > 0 else 0.0
    return FamilyDraw(f2, f3, fb, s2, s3, sb, bias2d, bias_box)


def systematic_bias_2d(kp: np.ndarray, box_h: np.ndarray, cfg: NoiseConfig, fps: float,
                       rng: np.random.Generator, factor: float) -> np.ndarray:
    """Keypoints ``(T, N, 25, 2)`` plus per-track systematic offsets (``cfg.bias2d_*`` x ``factor``).

    Per track: one offset of the whole body and one per body part (constant), plus a linear
    change of the body offset through the clip (``bias2d_ramp_rel`` per 10 s), all in units
    of the track's box height.
    """
    T, N, J, _ = kp.shape
    h = np.nan_to_num(box_h, nan=100.0)[..., None, None]
    body = rng.normal(0.0, cfg.bias2d_body_rel * factor, (1, N, 1, 2))
    part = rng.normal(0.0, cfg.bias2d_part_rel * factor, (1, N, len(PARTS), 2))[:, :, _PART_OF]
    slope = rng.normal(0.0, cfg.bias2d_ramp_rel * factor, (1, N, 1, 2)) / (10.0 * fps)
    ramp = slope * (np.arange(T) - 0.5 * (T - 1))[:, None, None, None]
    return kp + (body + part + ramp) * h


def heatmap_keypoints(kp: np.ndarray, box_h: np.ndarray, cfg: NoiseConfig, fps: float,
                      rng: np.random.Generator, strength: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Heatmap-decoder errors on exact keypoints ``(T, N, 25, 2)``: see the module docstring."""
    T, N, J, _ = kp.shape
    h = np.nan_to_num(box_h, nan=100.0)[..., None, None]
    out = kp.copy()
    # feet toward heel (< 0) or toe (> 0), per track, along that foot's heel -> toe vector
    toward = rng.normal(0.0, 0.3 * strength, (N, 2))
    for side, (ankle, big, small, heel) in enumerate(FEET):
        vec = 0.5 * (kp[:, :, big] + kp[:, :, small]) - kp[:, :, heel]            # (T, N, 2)
        out[:, :, [ankle, big, small, heel]] += (toward[None, :, side, None, None] * vec[:, :, None, :])
    # systematic per-joint offsets (one detector: the same for every player of the clip)
    out += rng.normal(0.0, 0.012 * strength, (1, 1, J, 2)) * h
    out += rng.normal(0.0, 0.5 + 0.006 * strength * h, (T, N, J, 2))
    # left/right leg swaps in short episodes
    swap = episodes(rng, (T, N), 0.03 * strength, 4.0)
    for a, b in LEG_SWAPS:
        ua, ub = out[:, :, a].copy(), out[:, :, b].copy()
        out[:, :, a] = np.where(swap[..., None], ub, ua)
        out[:, :, b] = np.where(swap[..., None], ua, ub)
    # quantised to a heatmap grid of box height / 64, anchored at the player's root pixel
    step = h / 64.0
    origin = kp[:, :, [9, 12]].mean(2, keepdims=True)
    out = origin + np.round((out - origin) / step) * step
    return outliers_and_missing(out, h, cfg, rng)


def drift_keypoints(kp: np.ndarray, box_h: np.ndarray, cfg: NoiseConfig, fps: float,
                    rng: np.random.Generator, strength: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Slow, temporally correlated drift of the whole body and of each part, little white noise."""
    T, N, J, _ = kp.shape
    h = np.nan_to_num(box_h, nan=100.0)[..., None, None]
    body = ar1(rng, (T, N, 1, 2), 1.5 * fps, 0.025 * strength)
    part = ar1(rng, (T, N, len(PARTS), 2), 0.8 * fps, 0.015 * strength)[:, :, _PART_OF]
    white = rng.normal(0.0, 0.004, (T, N, J, 2))
    out = kp + (body + part + white) * h + rng.normal(0.0, 0.5, (T, N, J, 2))
    return outliers_and_missing(out, h, cfg, rng)


def _lag(x: np.ndarray, tau_frames: float) -> np.ndarray:
    """Causal exponential smoothing along axis 0 (a temporal model that over-smooths and lags)."""
    a = float(np.exp(-1.0 / max(tau_frames, 1e-9)))
    out = np.empty_like(x)
    out[0] = x[0]
    for t in range(1, len(x)):          # T steps over whole (N, 25, 3) arrays
        out[t] = a * out[t - 1] + (1 - a) * x[t]
    return out


def family_pose(pose: np.ndarray, family: str, cfg: NoiseConfig, fps: float, rng: np.random.Generator,
                strength: float = 1.0) -> np.ndarray:
    """Relative-pose errors ``(T, N, 25, 3)`` of a non-default 3D family (see the module docstring)."""
    T, N, J, _ = pose.shape
    if family == "depth-scale":
        sz = np.exp(rng.normal(0.0, 0.2 * strength, N))
        s = np.exp(rng.normal(0.0, 0.03 * strength, N))
        out = pose * s[None, :, None, None]
        out[..., 2] *= sz[None, :, None]
        sd = np.array([1.0, 1.0, 2.0]) * 0.025 * strength
        return out + rng.standard_normal((T, N, J, 3)) * sd
    if family == "bone-bias":
        legs = 1 + rng.normal(0.0, 0.07 * strength, N)
        arms = 1 + rng.normal(0.0, 0.07 * strength, N)
        torso = 1 + rng.normal(0.0, 0.05 * strength, N)
        scaled = scale_bones(pose, legs, arms, torso)
        out = _lag(scaled - root_of(scaled)[..., None, :], 0.1 * fps)
        return out + ar1(rng, (T, N, J, 3), 0.5 * fps, 0.015 * strength)
    if family == "orientation":
        sd = np.deg2rad(np.array([5.0, 15.0, 5.0])) * strength
        ang = ar1(rng, (T, N, 3), 0.5 * fps) * sd + rng.normal(0.0, 1.0, (1, N, 3)) * sd * 0.5
        out = np.einsum("tnij,tnkj->tnki", _rotations(ang), pose)
        return out + rng.normal(0.0, 0.02 * strength, (T, N, J, 3))
    raise ValueError(f"unknown 3D pose family '{family}' (one of {', '.join(FAMILIES_3D)})")


def padded_boxes(boxes: np.ndarray, cfg: NoiseConfig, fps: float, rng: np.random.Generator,
                 strength: float = 1.0) -> np.ndarray:
    """A detector that pads its boxes: per-clip padding on every side, per-track offset, strong jitter."""
    T, N, _ = boxes.shape
    h = (boxes[..., 3] - boxes[..., 1])[..., None]
    pad = rng.uniform(0.08, 0.2) * strength
    out = boxes + np.array([-1.0, -1.0, 1.0, 1.0]) * pad * h
    out = out + rng.normal(0.0, 0.03 * strength, (1, N, 4)) * h
    out = out + (ar1(rng, boxes.shape, 0.1 * fps, 0.03) + rng.normal(0.0, 0.02, boxes.shape)) * strength * h
    return ordered_xyxy(out)


#: ``broadcast`` boxes, fractions of the box height: the per-clip extra height (uniform range; the
#: real FIFA boxes stand ~10 % taller on the player than ``tight``), the share of it below the feet
#: (uniform range: boxes alone cannot tell top from bottom), the per-clip extra on each side, the
#: per-track offset sd of each edge and the jitter (sd, time constant in s): the real boxes'
#: frame-to-frame change is that of noise-free ones (benchmarks/real_boxes.py)
BROADCAST_EXTRA_H = (0.06, 0.14)
BROADCAST_BOTTOM_SHARE = (0.15, 0.5)
BROADCAST_EXTRA_SIDE = (0.0, 0.02)
BROADCAST_TRACK_SD = 0.01
BROADCAST_JITTER = (0.003, 0.3)


def broadcast_boxes(boxes: np.ndarray, cfg: NoiseConfig, fps: float, rng: np.random.Generator,
                    strength: float = 1.0) -> np.ndarray:
    """Boxes of the convention seen on real broadcast data: taller than the body, smooth in time.

    Per clip an extra height (split between head and feet in a random share) and an extra
    width; per track a small constant offset of each edge; a slow jitter far below ``tight``'s.
    ``strength`` scales the offsets and the jitter, not the extra height (a convention, not
    an error).
    """
    T, N, _ = boxes.shape
    h = (boxes[..., 3] - boxes[..., 1])[..., None]
    extra = rng.uniform(*BROADCAST_EXTRA_H)
    below = rng.uniform(*BROADCAST_BOTTOM_SHARE)
    side = rng.uniform(*BROADCAST_EXTRA_SIDE)
    out = boxes + np.array([-side, -extra * (1.0 - below), side, extra * below]) * h
    out = out + rng.normal(0.0, BROADCAST_TRACK_SD * strength, (1, N, 4)) * h
    sd, tau = BROADCAST_JITTER
    out = out + ar1(rng, boxes.shape, tau * fps) * sd * strength * h
    return ordered_xyxy(out)


def systematic_bias_boxes(boxes: np.ndarray, sd: float, rng: np.random.Generator) -> np.ndarray:
    """XYXY boxes ``(T, N, 4)`` with systematic edge offsets of sd ``sd`` (fraction of box height).

    One offset per clip for the bottom edge, one for the top and one for the sides (outwards
    on both, so the box stays centred), plus each track's own at half that sd: a detector's
    box convention (how far below the feet, above the head and beside the body its boxes
    reach), independent of its frame-to-frame jitter.
    """
    T, N, _ = boxes.shape
    h = (boxes[..., 3] - boxes[..., 1])[..., None]
    side, top, bottom = (rng.normal(0.0, sd, (1, 1, 1)) + rng.normal(0.0, 0.5 * sd, (1, N, 1)) for _ in range(3))
    return ordered_xyxy(boxes + np.concatenate((-side, -top, side, bottom), -1) * h)


def _scaled(cfg: NoiseConfig, fields: tuple[str, ...], s: float) -> NoiseConfig:
    return cfg if s == 1.0 else cfg.model_copy(update={f: getattr(cfg, f) * s for f in fields})


def apply_keypoints(kp, box_h, cfg: NoiseConfig, draw: FamilyDraw, fps: float, rng):
    """Noisy keypoints and missing mask of the clip's 2D family (with the systematic biases, if any)."""
    if draw.family2d == "independent":
        out = keypoint_noise(kp, box_h, _scaled(cfg, ("kp_sigma_px", "kp_sigma_rel"), draw.strength2d), fps, rng)
    elif draw.family2d == "heatmap":
        out = heatmap_keypoints(kp, box_h, cfg, fps, rng, draw.strength2d)
    elif draw.family2d == "drift":
        out = drift_keypoints(kp, box_h, cfg, fps, rng, draw.strength2d)
    else:
        raise ValueError(f"unknown 2D keypoint family '{draw.family2d}' (one of {', '.join(FAMILIES_2D)})")
    if draw.bias2d > 0:
        return systematic_bias_2d(out[0], box_h, cfg, fps, rng.spawn(1)[0], draw.bias2d), out[1]
    return out


def apply_pose(pose, cfg: NoiseConfig, draw: FamilyDraw, fps: float, rng):
    """Noisy relative poses of the clip's 3D family."""
    if draw.family3d == "orient-scale":
        c = _scaled(cfg, ("pose_scale_sd", "joint_sd_m"), draw.strength3d)
        if draw.strength3d != 1.0:
            c = c.model_copy(update={"orient_sd_deg": tuple(a * draw.strength3d for a in cfg.orient_sd_deg)})
        return pose_noise(pose, c, fps, rng)
    return family_pose(pose, draw.family3d, cfg, fps, rng, draw.strength3d)


def apply_boxes(boxes, cfg: NoiseConfig, draw: FamilyDraw, fps: float, rng):
    """Observed boxes of the clip's box convention (with the systematic edge offsets, if any)."""
    if draw.box == "tight":
        out = box_noise(boxes, _scaled(cfg, ("box_jitter_rel",), draw.strength_box), fps, rng)
    elif draw.box == "padded":
        out = padded_boxes(boxes, cfg, fps, rng, draw.strength_box)
    elif draw.box == "broadcast":
        out = broadcast_boxes(boxes, cfg, fps, rng, draw.strength_box)
    else:
        raise ValueError(f"unknown box convention '{draw.box}' (one of {', '.join(BOX_CONVENTIONS)})")
    if draw.bias_box > 0:
        return systematic_bias_boxes(out, cfg.bias_box_rel * draw.bias_box, rng.spawn(1)[0])
    return out
