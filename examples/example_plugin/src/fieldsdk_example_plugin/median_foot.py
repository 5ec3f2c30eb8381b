"""``median-foot``: every valid foot keypoint proposes a root; the median wins.

See the package README for the derivation. Shapes: ``T`` frames, ``N`` players, ``F = 8``
foot joints (``fieldsdk.core.joints.FOOT_JOINTS``).
"""

from __future__ import annotations

import numpy as np
import torch
from pydantic import Field

from fieldsdk import Initializer, Invalid, RootEstimate, Sequence, StageConfig
from fieldsdk.core import geometry as geo
from fieldsdk.core.joints import FOOT_JOINTS
from fieldsdk.core.validity import combine

_FOOT = list(FOOT_JOINTS)


def median_foot(
    keypoints_2d: torch.Tensor, joint_valid: torch.Tensor, pose_3d: torch.Tensor,
    K: torch.Tensor, R: torch.Tensor, t: torch.Tensor, dist: torch.Tensor,
    present: torch.Tensor, *, contact_height: float = 0.0, min_candidates: int = 1,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Median of the per-foot-joint root proposals.

    Args:
        keypoints_2d: ``(T, N, 25, 2)`` pixels; joint_valid ``(T, N, 25)`` bool;
            pose_3d ``(T, N, 25, 3)`` relative pose, camera axes (root-centred).
        K, R, t, dist: ``(T, 3, 3)``, ``(T, 3, 3)``, ``(T, 3)``, ``(T, 2)``.
        present: ``(T, N)`` bool.
        contact_height: height of the lowest foot joint above the pitch, metres.
        min_candidates: fewest valid proposals for an answer.

    Returns:
        ``root_cam`` ``(T, N, 3)`` (NaN where invalid), ``code`` ``(T, N)`` uint8 and
        ``candidates`` ``(T, N)`` int: how many proposals the median was taken over.
    """
    uv = keypoints_2d[..., _FOOT, :]                                   # (T, N, F, 2)
    P = pose_3d[..., _FOOT, :]                                         # (T, N, F, 3)
    valid = joint_valid[..., _FOOT] & torch.isfinite(uv).all(-1) & torch.isfinite(P).all(-1)
    up = R[:, :, 2]                                                    # (T, 3): world z in camera axes
    height = (P * up[:, None, None, :]).sum(-1)                        # (T, N, F)
    lowest = torch.where(valid, height, torch.full_like(height, float("inf"))).amin(-1, keepdim=True)
    plane = contact_height + (height - lowest)                         # (T, N, F) metres above z = 0
    T, N, F = valid.shape
    uv0 = torch.where(valid[..., None], uv, torch.zeros_like(uv)).reshape(T, N * F, 2)
    rays, ok = geo.pixel_rays(uv0, K, dist)                            # (T, N*F, 3)
    plane0 = torch.where(valid, plane, torch.zeros_like(plane)).reshape(T, N * F)
    _, q_cam, hit = geo.intersect_ground(rays, R, t, height=plane0)
    proposals = q_cam.reshape(T, N, F, 3) - P                          # r_j = q_j - P_j
    good = valid & ok.reshape(T, N, F) & (hit.reshape(T, N, F) == 0) & torch.isfinite(proposals).all(-1)
    props = np.where(good.numpy()[..., None], proposals.numpy(), np.nan)
    count = good.sum(-1).numpy()
    enough = count >= max(min_candidates, 1)
    with np.errstate(invalid="ignore"):
        root = np.full((T, N, 3), np.nan)
        if enough.any():
            root[enough] = np.nanmedian(props[enough], axis=-2)
    # why a player-frame failed: the first foot joint's own reason when no proposal survived
    first = valid.numpy().argmax(-1)
    ray_code = np.where(ok.reshape(T, N, F).numpy(), hit.reshape(T, N, F).numpy(), int(Invalid.UNDISTORT_FAILED))
    first_code = np.take_along_axis(ray_code, first[..., None], -1)[..., 0].astype(np.uint8)
    code = combine(
        np.where(present.numpy(), 0, int(Invalid.ABSENT)).astype(np.uint8),
        np.where(valid.any(-1).numpy(), 0, int(Invalid.NO_FOOT)).astype(np.uint8),
        np.where(count > 0, 0, np.where(first_code != 0, first_code, int(Invalid.NON_FINITE))).astype(np.uint8),
        np.where(enough, 0, int(Invalid.NO_FOOT)).astype(np.uint8),
    )
    root[code != 0] = np.nan
    return root, code, count


class MedianFootConfig(StageConfig):
    contact_height: float = Field(0.0, ge=0.0, le=1.0,
                                  description="height of the lowest foot joint above the pitch (m)")
    min_candidates: int = Field(1, ge=1, le=8, description="fewest valid foot proposals for an answer")


class MedianFoot(Initializer):
    """Every valid foot keypoint proposes a root (ray to its own height); the median wins."""

    name = "median-foot"
    description = ("Robust ray-ground: each valid foot keypoint's ray meets the plane at that joint's "
                   "height in the pose; root = median of the proposals.")
    Config = MedianFootConfig

    def initialize(self, sequence: Sequence) -> RootEstimate:
        o, c = sequence.observations, sequence.cameras
        as_t = lambda a: torch.as_tensor(a, dtype=torch.float64)  # noqa: E731
        root, code, count = median_foot(
            as_t(o.keypoints_2d), torch.as_tensor(o.joint_valid), as_t(o.pose_3d),
            as_t(c.K), as_t(c.R), as_t(c.t), as_t(c.dist), torch.as_tensor(o.present),
            contact_height=self.config.contact_height, min_candidates=self.config.min_candidates)
        # a player in view without a relative pose is said as such, not as a missing foot
        no_pose = np.where(o.missing_pose(), int(Invalid.NO_POSE_3D), 0).astype(np.uint8)
        code = combine(no_pose, code)
        root[code != 0] = np.nan
        return RootEstimate(root, code, {"candidates": count})
