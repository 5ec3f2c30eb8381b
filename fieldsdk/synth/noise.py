"""The upstream error model: what a detector and a monocular body model get wrong.

All functions are vectorised over ``(T, N, ...)``, seeded through the ``rng`` they are
given, and configured by :class:`~fieldsdk.synth.config.NoiseConfig` (whose docstring
describes the model). Temporal correlation uses AR(1) processes along frames.
"""

from __future__ import annotations

import numpy as np

from fieldsdk.core.data import ordered_xyxy
from fieldsdk.core.joints import FOOT_JOINTS, NUM_JOINTS
from fieldsdk.synth.config import NoiseConfig
from fieldsdk.synth.processes import ar1, episodes

WRISTS = (4, 7)
LIMB_ENDS = (4, 7, 11, 14, 19, 20, 21, 22, 23, 24)


def _joint_factor(foot: float, wrist: float) -> np.ndarray:
    f = np.ones(NUM_JOINTS)
    f[list(FOOT_JOINTS)] = foot
    f[list(WRISTS)] = wrist
    return f


#: Body parts whose 2D keypoints err together (a detector misplaces a whole foot, not each toe).
PARTS = ((0, 15, 16, 17, 18), (1, 2, 5, 8, 9, 12), (3, 4), (6, 7), (10,), (13,),
         (11, 22, 23, 24), (14, 19, 20, 21))
_PART_OF = np.zeros(NUM_JOINTS, dtype=int)
for _k, _joints in enumerate(PARTS):
    _PART_OF[list(_joints)] = _k


def keypoint_noise(kp: np.ndarray, box_h: np.ndarray, cfg: NoiseConfig, fps: float,
                   rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Noisy 2D keypoints ``(T, N, 25, 2)`` and a missing mask ``(T, N, 25)`` from exact ones.

    ``box_h`` ``(T, N)`` is the player's box height in pixels (NaN where absent).
    """
    T, N, J, _ = kp.shape
    h = np.nan_to_num(box_h, nan=100.0)[..., None, None]
    sd = (cfg.kp_sigma_px + cfg.kp_sigma_rel * h) * _joint_factor(cfg.kp_foot_factor, cfg.kp_wrist_factor)[:, None]
    a = np.sqrt(1.0 - cfg.kp_white_share)
    # a share of each joint's variance (slow and white alike) is common to its body part
    b, c = np.sqrt(cfg.kp_part_share), np.sqrt(1.0 - cfg.kp_part_share)
    P = len(PARTS)
    corr = b * ar1(rng, (T, N, P, 2), cfg.kp_tau_s * fps)[:, :, _PART_OF] + c * ar1(rng, (T, N, J, 2), cfg.kp_tau_s * fps)
    white = b * rng.standard_normal((T, N, P, 2))[:, :, _PART_OF] + c * rng.standard_normal((T, N, J, 2))
    out = kp + sd * (a * corr + np.sqrt(cfg.kp_white_share) * white)
    return outliers_and_missing(out, h, cfg, rng)


def outliers_and_missing(out: np.ndarray, h: np.ndarray, cfg: NoiseConfig,
                         rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Gross outliers added to keypoints ``out`` ``(T, N, J, 2)`` (scale ``h``: box heights) and the
    missing-keypoint episodes ``(T, N, J)`` bool, feet with their own rates (shared by the 2D families)."""
    T, N, J, _ = out.shape
    p_out = np.full(J, cfg.outlier_prob)
    p_out[list(FOOT_JOINTS)] = cfg.foot_outlier_prob
    outlier = rng.random((T, N, J)) < p_out
    out = out + outlier[..., None] * rng.normal(0.0, cfg.outlier_scale_rel, (T, N, J, 2)) * h
    p_miss = np.full(J, cfg.missing_prob)
    p_miss[list(FOOT_JOINTS)] = cfg.foot_missing_prob
    return out, episodes(rng, (T, N, J), p_miss, cfg.missing_mean_frames)


def box_noise(boxes: np.ndarray, cfg: NoiseConfig, fps: float, rng: np.random.Generator) -> np.ndarray:
    """Detector jitter on XYXY boxes ``(T, N, 4)``: correlated edge noise proportional to the height."""
    h = (boxes[..., 3] - boxes[..., 1])[..., None]
    jit = ar1(rng, boxes.shape, cfg.box_tau_s * fps) * cfg.box_jitter_rel * h
    return ordered_xyxy(boxes + jit)             # keep a valid box (x2 >= x1, y2 >= y1)


def _rotations(angles: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(*, 3, 3)`` from small rotation vectors ``(*, 3)`` (Rodrigues)."""
    th = np.linalg.norm(angles, axis=-1, keepdims=True)
    k = angles / np.maximum(th, 1e-12)
    Kx = np.zeros(angles.shape + (3,))
    Kx[..., 0, 1], Kx[..., 0, 2] = -k[..., 2], k[..., 1]
    Kx[..., 1, 0], Kx[..., 1, 2] = k[..., 2], -k[..., 0]
    Kx[..., 2, 0], Kx[..., 2, 1] = -k[..., 1], k[..., 0]
    th = th[..., None]
    return np.eye(3) + np.sin(th) * Kx + (1 - np.cos(th)) * (Kx @ Kx)


def pose_noise(pose: np.ndarray, cfg: NoiseConfig, fps: float, rng: np.random.Generator) -> np.ndarray:
    """Monocular-model errors on root-relative camera-axes poses ``(T, N, 25, 3)``.

    Per-track scale (log-normal) with slow drift; a slowly varying rotation about the root
    (sd per camera axis ``orient_sd_deg``, the vertical y axis largest: monocular models
    misjudge the facing most); temporally correlated joint noise, larger in depth and at
    the limb ends.
    """
    T, N, J, _ = pose.shape
    scale = np.exp(rng.normal(0.0, cfg.pose_scale_sd, N)[None]
                   + ar1(rng, (T, N), cfg.pose_scale_tau_s * fps, cfg.pose_scale_drift_sd))
    ang = ar1(rng, (T, N, 3), cfg.orient_tau_s * fps) * np.deg2rad(np.asarray(cfg.orient_sd_deg))
    Rn = _rotations(ang)
    out = np.einsum("tnij,tnkj->tnki", Rn, pose) * scale[..., None, None]
    sd = np.full((J, 3), cfg.joint_sd_m)
    sd[:, 2] *= cfg.joint_depth_factor
    sd[list(LIMB_ENDS)] *= cfg.joint_limb_factor
    out = out + ar1(rng, (T, N, J, 3), cfg.joint_tau_s * fps) * sd
    return out


def calibration_noise(K: np.ndarray, R: np.ndarray, t: np.ndarray, cfg: NoiseConfig, fps: float,
                      rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The *published* cameras: focal, rotation and centre perturbed by slowly varying errors."""
    T = len(K)
    if cfg.calib_focal_sd_rel == 0 and cfg.calib_rot_sd_deg == 0 and cfg.calib_pos_sd_m == 0:
        return K, R, t
    tau = cfg.calib_tau_s * fps
    K2 = K.copy()
    s = np.exp(ar1(rng, (T,), tau, cfg.calib_focal_sd_rel))
    K2[:, 0, 0] *= s
    K2[:, 1, 1] *= s
    dR = _rotations(ar1(rng, (T, 3), tau, np.deg2rad(cfg.calib_rot_sd_deg)))
    R2 = dR @ R
    C = -np.einsum("tji,tj->ti", R, t) + ar1(rng, (T, 3), tau, cfg.calib_pos_sd_m)
    t2 = -np.einsum("tij,tj->ti", R2, C)
    return K2, R2, t2
