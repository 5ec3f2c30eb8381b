"""Label-free adaptation terms: reprojection, root smoothness, foot contact, window consistency, guards.

Pure tensor functions over a window batch ``(B, L, ...)`` of camera-space roots; none of
them reads ground truth. Units are chosen so a term of 1 is a large error:

* :func:`reprojection` — the anchored skeleton ``root + pose3d`` through the calibrated,
  distorted camera (kornia, :func:`fieldsdk.core.geometry.project_camera`) vs the observed
  2D keypoints, a robust Cauchy loss on the pixel error in units of 100 px (scale 10 px),
  masked by joint validity and by joints in front of the camera;
* :func:`smoothness` — the world root's speed and acceleration beyond what players do
  (``v_max`` m/s, ``a_max`` m/s², a linear hinge relative to the limit: robust to the
  large jumps of a jittery estimate);
* :func:`contact` — foot joints the pose shows at rest: height above the pitch (z = 0)
  and horizontal sliding between consecutive frames, Smooth L1 in units of 10 cm;
* :func:`window_consistency` — overlapping windows of one track must agree on a frame's
  root: distance to the batch's per-frame mean, units of 10 cm;
* :func:`box_ground` — the root's horizontal distance to the pitch point under the box's
  bottom centre (the detector's box, which the other terms do not read), units of 1 m;
* :func:`trust_region` — the refined root may leave the source model's by ``radius``
  metres for free, beyond that a squared hinge;
* :func:`l2_sp` — squared distance in weight space to the source weights (L2-SP).

Every term is a masked mean; an empty mask gives 0.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from fieldsdk.core import geometry as geo
from fieldsdk.training.losses import masked_mean

#: foot joints per side (right, left): ankle, big toe, small toe, heel
FEET = ((11, 22, 23, 24), (14, 19, 20, 21))
#: the pelvis joints (mid, right, left hip): where the root itself is seen
HIPS = (8, 9, 12)


def to_world(X_cam: Tensor, R: Tensor, t: Tensor) -> Tensor:
    """Camera-axes points ``(..., 3)`` to the pitch frame with per-point ``R`` ``(..., 3, 3)``, ``t`` ``(..., 3)``."""
    return torch.einsum("...ji,...j->...i", R, X_cam - t)


def cauchy(err: Tensor, scale: float) -> Tensor:
    """Robust Cauchy loss ``log(1 + (e / c)^2)``, scaled so it starts like ``(e / c)^2``."""
    return torch.log1p((err / scale) ** 2)


def reprojection(root: Tensor, pose3d: Tensor, kp2d: Tensor, jvalid: Tensor, K: Tensor, dist: Tensor,
                 mask: Tensor, scale_px: float = 10.0, joints_used: tuple[int, ...] | None = None) -> Tensor:
    """Robust reprojection error of ``root (B, L, 3) + pose3d (B, L, 25, 3)`` vs ``kp2d (B, L, 25, 2)``.

    ``joints_used`` restricts it to some joints (e.g. :data:`HIPS`: the root's own pixel,
    nearly free of the relative pose's bone lengths).
    """
    if joints_used is not None:
        j = list(joints_used)
        pose3d, kp2d, jvalid = pose3d[..., j, :], kp2d[..., j, :], jvalid[..., j]
    joints = root[..., None, :] + pose3d
    front = joints[..., 2] > 0.5
    safe = torch.where(front[..., None], joints, torch.ones_like(joints))
    uv = geo.project_camera(safe, K, dist)
    m = jvalid & front & mask[..., None]
    err = torch.linalg.vector_norm(torch.where(m[..., None], uv - kp2d, torch.zeros_like(uv)), dim=-1)
    return masked_mean(cauchy(err, scale_px), m)


def smoothness(root_world: Tensor, mask: Tensor, fps: float, v_max: float = 10.0,
               a_max: float = 15.0) -> Tensor:
    """Speed above ``v_max`` and acceleration above ``a_max`` of the world root ``(B, L, 3)``."""
    v = (root_world[:, 1:] - root_world[:, :-1]) * fps
    mv = mask[:, 1:] & mask[:, :-1]
    a = (v[:, 1:] - v[:, :-1]) * fps
    ma = mv[:, 1:] & mv[:, :-1]
    lv = F.relu(torch.linalg.vector_norm(v, dim=-1) / v_max - 1.0)
    la = F.relu(torch.linalg.vector_norm(a, dim=-1) / a_max - 1.0)
    return masked_mean(lv, mv) + masked_mean(la, ma)


def foot_points(root: Tensor, pose3d: Tensor, joint: Tensor, R: Tensor, t: Tensor) -> Tensor:
    """World positions ``(B, L, 2, 3)`` of the chosen foot joint ``joint (B, L, 2)`` of each side."""
    p = torch.gather(pose3d, -2, joint[..., None].expand(*joint.shape, 3))        # (B, L, 2, 3)
    return to_world(root[..., None, :] + p, R[..., None, :, :], t[..., None, :])


def contact(root: Tensor, pose3d: Tensor, joint: Tensor, at_rest: Tensor, R: Tensor, t: Tensor,
            mask: Tensor, unit_m: float = 0.1) -> Tensor:
    """Feet at rest (``at_rest (B, L, 2)``) on the pitch plane and not sliding."""
    P = foot_points(root, pose3d, joint, R, t)
    m = at_rest & mask[..., None]
    l_z = masked_mean(F.smooth_l1_loss(P[..., 2] / unit_m, torch.zeros_like(P[..., 2]), reduction="none",
                                       beta=0.5), m)
    ms = m[:, 1:] & m[:, :-1] & (joint[:, 1:] == joint[:, :-1])
    slide = torch.linalg.vector_norm(P[:, 1:, :, :2] - P[:, :-1, :, :2], dim=-1) / unit_m
    l_s = masked_mean(F.smooth_l1_loss(slide, torch.zeros_like(slide), reduction="none", beta=0.5), ms)
    return l_z + l_s


def window_consistency(root: Tensor, flat: Tensor, mask: Tensor, unit_m: float = 0.1) -> Tensor:
    """Disagreement of overlapping windows: each position's root vs the mean of all positions on its frame."""
    m = mask.reshape(-1)
    idx = flat.reshape(-1)[m]
    r = root.reshape(-1, 3)[m]
    if idx.numel() == 0:
        return root.sum() * 0.0
    uniq, inv = torch.unique(idx, return_inverse=True)
    cnt = torch.zeros(len(uniq), dtype=r.dtype).index_add_(0, inv, torch.ones_like(r[:, 0]))
    mean = torch.zeros(len(uniq), 3, dtype=r.dtype).index_add_(0, inv, r) / cnt[:, None]
    shared = cnt[inv] > 1
    d = torch.linalg.vector_norm(r - mean[inv], dim=-1) / unit_m
    return masked_mean(d, shared)


def box_ground(root: Tensor, ground: Tensor, gvalid: Tensor, R: Tensor, t: Tensor, mask: Tensor,
               unit_m: float = 1.0) -> Tensor:
    """Horizontal distance of the world root to ``ground (B, L, 3)``, the pitch point under the box's bottom centre.

    Evidence the other terms do not read: the detector's box, not the 2D keypoints or the
    lifted pose. Smooth L1 in units of ``unit_m`` (robust to a box cut by occlusion).
    """
    w = to_world(root, R, t)
    d = torch.linalg.vector_norm(w[..., :2] - ground[..., :2], dim=-1) / unit_m
    return masked_mean(F.smooth_l1_loss(d, torch.zeros_like(d), reduction="none", beta=0.5), gvalid & mask)


def trust_region(root: Tensor, root_source: Tensor, mask: Tensor, radius: float = 0.3) -> Tensor:
    """Squared hinge on how far the root moved from the source model's beyond ``radius`` metres."""
    d = torch.linalg.vector_norm(root - root_source, dim=-1)
    return masked_mean(F.relu(d / radius - 1.0) ** 2, mask)


def l2_sp(params: list[Tensor], source: list[Tensor]) -> Tensor:
    """Sum of squared differences between ``params`` and the ``source`` weights (L2-SP)."""
    return sum(((p - s) ** 2).sum() for p, s in zip(params, source))
