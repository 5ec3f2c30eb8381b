"""Every metric of :data:`~fieldsdk.evaluation.metrics.METRICS` per player-frame of one sequence.

The input of :mod:`fieldsdk.evaluation.evaluator` (intervals, tables). Apart from
:mod:`fieldsdk.evaluation.metrics` because the reprojection error projects through the
distorted camera (:mod:`fieldsdk.core.geometry`, torch), which reading results does not need.
"""

from __future__ import annotations

import numpy as np
import torch

from fieldsdk.core import geometry as geo
from fieldsdk.core.data import Sequence
from fieldsdk.core.joints import FIFA15_INDICES, root_of
from fieldsdk.evaluation.metrics import _pooled, _single, joint_errors, ray_components, to_camera
from fieldsdk.evaluation.temporal import temporal_errors

__all__ = ["reprojection_px", "sequence_errors"]


def reprojection_px(joints_world: np.ndarray, seq: Sequence, valid: np.ndarray) -> np.ndarray:
    """``(T, N, 25)`` px distance of each projected world joint (distorted camera) to its observed keypoint.

    NaN where the player-frame is not ``valid`` or the joint was not observed.
    """
    c, o = seq.cameras, seq.observations
    T, N = valid.shape
    jw = torch.from_numpy(np.nan_to_num(joints_world.astype(np.float64)).reshape(T, N * 25, 3))
    uv = geo.project_world(jw, *(torch.from_numpy(np.asarray(a, dtype=np.float64))
                                 for a in (c.K, c.R, c.t, c.dist))).numpy().reshape(T, N, 25, 2)
    m = o.joint_valid & valid[..., None]
    return np.where(m, np.linalg.norm(uv - o.keypoints_2d, axis=-1), np.nan)


def sequence_errors(result, seq: Sequence) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every metric of :data:`METRICS` per player-frame of one sequence: ``{name: (num, den)}``.

    ``num`` and ``den`` are ``(T, N)``: the sum of the player-frame's sub-unit errors
    (joints) and their number (1 for root metrics, 0 where not evaluated). The pooled mean
    of a metric is ``sum(num) / sum(den)``. A player-frame is evaluated where both the
    prediction and the ground truth have a root. ``result`` is a :class:`fieldsdk.Result`.
    """
    gt = np.asarray(seq.joints_world_gt, dtype=np.float64)
    pj = np.asarray(result.joints_world, dtype=np.float64)
    c = seq.cameras
    g_root, p_root = root_of(gt), root_of(pj)
    both = np.isfinite(g_root).all(-1) & np.isfinite(p_root).all(-1)
    nan = np.where(both, 1.0, np.nan)
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    out["root"] = _single(np.linalg.norm(p_root - g_root, axis=-1) * nan, 100)
    out["world_mpjpe"] = _pooled(joint_errors(pj, gt) * nan[..., None], 100)
    local = np.linalg.norm((pj - p_root[..., None, :]) - (gt - g_root[..., None, :]), axis=-1)
    out["local_mpjpe"] = _pooled(local * nan[..., None], 100)
    # camera space: the predicted camera-space joints (refined root + relative pose) against the
    # true joints in the evaluation data's cameras; differs from World MPJPE when the run used
    # other cameras (a calibration source)
    g_cam = to_camera(gt, c.R, c.t)
    p_root_cam = np.asarray(result.root_cam, dtype=np.float64)
    p_cam = p_root_cam[:, :, None, :] + seq.observations.pose_3d
    out["camera_mpjpe"] = _pooled(np.linalg.norm(p_cam - g_cam, axis=-1) * nan[..., None], 100)
    g_root_cam = root_of(g_cam)
    delta = (p_root_cam - g_root_cam) * nan[..., None]
    comp = ray_components(delta, g_root_cam)
    out["depth"] = _single(np.abs(comp["depth"]), 100)
    out["depth_bias"] = _single(comp["depth"], 100)
    out["lateral"] = _single(np.hypot(comp["h"], comp["v"]), 100)
    out["lateral_bias_h"] = _single(comp["h"], 100)
    out["lateral_bias_v"] = _single(comp["v"], 100)
    for i, ax in enumerate("xyz"):
        out[f"cam_{ax}"] = _single(np.abs(delta[..., i]), 100)
    out["reprojection"] = _pooled(reprojection_px(pj, seq, both))
    out["velocity"], out["acceleration"] = temporal_errors(p_root, g_root, seq.fps)
    idx = list(FIFA15_INDICES)
    g15, p15 = gt[..., idx, :], pj[..., idx, :]
    r_g, r_p = 0.5 * (g15[..., 7, :] + g15[..., 8, :]), 0.5 * (p15[..., 7, :] + p15[..., 8, :])
    glob = np.linalg.norm(p15 - g15, axis=-1) * nan[..., None]
    loc = np.linalg.norm((p15 - r_p[..., None, :]) - (g15 - r_g[..., None, :]), axis=-1) * nan[..., None]
    out["fifa_global"] = _pooled(glob)
    out["fifa_local"] = _pooled(np.where(np.isfinite(glob), loc, np.nan))
    out["fifa_score"] = _pooled(np.where(np.isfinite(loc), glob + 5 * loc, np.nan))
    return out
