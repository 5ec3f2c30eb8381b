"""Errors against ground truth: root, World/Local/camera-space MPJPE, depth vs lateral, reprojection, FIFA score.

:func:`evaluate` is the short summary ``fieldsdk run`` prints (root error and World MPJPE,
cm). :func:`fieldsdk.evaluation.sequence_metrics.sequence_errors` computes every metric of
:data:`METRICS` per player-frame of one sequence, the input of
:mod:`fieldsdk.evaluation.evaluator` (intervals, tables). This module needs no torch, so that
reading and scoring result files stays light.

The FIFA Skeletal Tracking Light challenge scores a submission by
``Global MPJPE + 5 x Local MPJPE`` in metres over its 15 joints
(:data:`~fieldsdk.core.joints.FIFA15_INDICES`), Local with the root (mid-hip, the mean of
the 15-joint set's hips) subtracted from both sides; we pool both over every
(player-frame, joint) pair with a prediction and ground truth (our reading of the
challenge description, arXiv:2605.31551, section 1; the official scorer is not public to us).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fieldsdk.core.joints import root_of


def root_errors(pred_joints_world: np.ndarray, gt_joints_world: np.ndarray) -> np.ndarray:
    """Per player-frame root (hip-midpoint) distance ``(T, N)``, NaN where either side is missing."""
    return np.linalg.norm(root_of(pred_joints_world) - root_of(gt_joints_world), axis=-1)


def joint_errors(pred_joints_world: np.ndarray, gt_joints_world: np.ndarray) -> np.ndarray:
    """Per joint distance ``(T, N, 25)``, NaN where either side is missing."""
    return np.linalg.norm(pred_joints_world - gt_joints_world, axis=-1)


def evaluate(pred_joints_world: np.ndarray, gt_joints_world: np.ndarray,
             root_world: np.ndarray | None = None) -> dict[str, float]:
    """Root error and World MPJPE (cm) over player-frames with both a prediction and ground truth.

    ``root_world`` ``(T, N, 3)`` is the predicted root when it is not the hip midpoint of
    ``pred_joints_world`` (it always is in fieldsdk, but callers may pass their own).
    """
    gt_root = root_of(gt_joints_world)
    pr = root_of(pred_joints_world) if root_world is None else root_world
    re = np.linalg.norm(pr - gt_root, axis=-1)
    je = joint_errors(pred_joints_world, gt_joints_world)
    has_gt = np.isfinite(gt_root).all(-1)
    has_pred = np.isfinite(pr).all(-1)
    both = has_gt & has_pred
    out = {
        "root_error_cm": float(np.mean(re[both]) * 100) if both.any() else float("nan"),
        "root_error_median_cm": float(np.median(re[both]) * 100) if both.any() else float("nan"),
        "world_mpjpe_cm": float(np.nanmean(je[both]) * 100) if both.any() else float("nan"),
        "evaluated": int(both.sum()),
        "gt_without_prediction": int((has_gt & ~has_pred).sum()),
    }
    return out


# -- per player-frame errors of one sequence ----------------------------------------------------
@dataclass(frozen=True)
class Metric:
    """What a metric is called, its unit and how its table cell is printed."""

    name: str
    label: str
    unit: str
    digits: int = 2
    signed: bool = False


#: every metric :func:`sequence_errors` computes, in table order
METRICS: dict[str, Metric] = {m.name: m for m in (
    Metric("root", "root error", "cm"),
    Metric("world_mpjpe", "World MPJPE", "cm"),
    Metric("local_mpjpe", "Local MPJPE (root removed)", "cm"),
    Metric("camera_mpjpe", "camera-space MPJPE", "cm"),
    Metric("depth", "root error along the ray (depth)", "cm"),
    Metric("depth_bias", "depth bias (+ = too far)", "cm", signed=True),
    Metric("lateral", "root error across the ray (lateral)", "cm"),
    Metric("lateral_bias_h", "lateral bias, image right", "cm", signed=True),
    Metric("lateral_bias_v", "lateral bias, image down", "cm", signed=True),
    Metric("cam_x", "root error, camera x (right)", "cm"),
    Metric("cam_y", "root error, camera y (down)", "cm"),
    Metric("cam_z", "root error, camera z (forward)", "cm"),
    Metric("reprojection", "reprojection error", "px"),
    Metric("velocity", "root velocity error", "cm/s"),
    Metric("acceleration", "root acceleration error", "m/s²"),
    Metric("fifa_global", "FIFA Global MPJPE (15 joints)", "m", digits=4),
    Metric("fifa_local", "FIFA Local MPJPE (15 joints)", "m", digits=4),
    Metric("fifa_score", "FIFA score = Global + 5 x Local", "m", digits=4),
)}


def _pooled(err: np.ndarray, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """``(T, N, J)`` sub-unit errors -> per player-frame (sum, count) of the finite ones."""
    ok = np.isfinite(err)
    return np.where(ok, err, 0.0).sum(-1) * scale, ok.sum(-1).astype(float)


def _single(err: np.ndarray, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    ok = np.isfinite(err)
    return np.where(ok, err * scale, np.nan), ok.astype(float)


def to_camera(x_world: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """World points ``(T, N, [J,] 3)`` into per-frame camera axes (``X_cam = R X + t``)."""
    if x_world.ndim == 4:
        return np.einsum("tij,tnkj->tnki", R, x_world) + t[:, None, None, :]
    return np.einsum("tij,tnj->tni", R, x_world) + t[:, None, :]


def ray_components(delta: np.ndarray, ray: np.ndarray) -> dict[str, np.ndarray]:
    """Split camera-axis errors ``delta`` ``(*, 3)`` along/across the unit direction of ``ray``.

    ``depth``: signed component along the ray from the camera centre through the true
    root (+ = estimate too far); ``h``/``v``: signed components across the ray, ``h`` in the
    plane of the ray and the camera x axis (image right), ``v = ray x h`` (image down).
    """
    u = ray / np.linalg.norm(ray, axis=-1, keepdims=True)
    ex = np.zeros_like(u)
    ex[..., 0] = 1.0
    h = ex - (ex * u).sum(-1, keepdims=True) * u
    h = h / np.linalg.norm(h, axis=-1, keepdims=True)
    v = np.cross(u, h)
    return {"depth": (delta * u).sum(-1), "h": (delta * h).sum(-1), "v": (delta * v).sum(-1)}
