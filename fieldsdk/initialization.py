"""Geometric root initialisation, vectorised over all players and frames.

``ray_ground`` is the paper's initialisation: the lowest valid lower-limb keypoint (max
image v among ankles, heels, toes) is undistorted, cast as a ray, intersected with the
pitch plane z = 0, and the root is the hit minus that joint's offset in the relative pose.

``box_height`` needs no ground contact: it picks the depth at which the relative
skeleton, placed on the ray through the observed root (or box centre), projects with the
observed 2D spread of its keypoints (or the box height), so it still answers in the air.

Shapes: ``T`` frames, ``N`` players, 25 BODY_25 joints. Arrays in and out are numpy
(float64); the maths runs in torch via :mod:`fieldsdk.geometry`.
"""

from __future__ import annotations

import numpy as np
import torch

from . import geometry as geo
from .data import Sequence
from .joints import FOOT_JOINTS, L_HIP, R_HIP
from .stages import RootEstimate
from .validity import Invalid, combine

_FOOT = torch.tensor(FOOT_JOINTS)


def _cams(seq: Sequence, dtype=torch.float64):
    c = seq.cameras
    return tuple(torch.as_tensor(a, dtype=dtype) for a in (c.K, c.R, c.t, c.dist))


def lowest_foot_joint(keypoints_2d: torch.Tensor, joint_valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Index (BODY_25) of the lowest valid foot keypoint per player-frame.

    Args:
        keypoints_2d: ``(*, 25, 2)`` pixels.
        joint_valid: ``(*, 25)`` bool.

    Returns:
        ``joint`` ``(*,)`` long (BODY_25 index) and ``found`` ``(*,)`` bool.
    """
    v = keypoints_2d[..., _FOOT, 1]
    ok = joint_valid[..., _FOOT] & torch.isfinite(v)
    v = torch.where(ok, v, torch.full_like(v, -float("inf")))
    best = v.argmax(dim=-1)
    return _FOOT[best], ok.any(dim=-1)


def ray_ground(
    keypoints_2d: torch.Tensor, joint_valid: torch.Tensor, pose_3d: torch.Tensor,
    K: torch.Tensor, R: torch.Tensor, t: torch.Tensor, dist: torch.Tensor,
    present: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The paper's ray–ground root initialisation, batched.

    Args:
        keypoints_2d: ``(T, N, 25, 2)``; joint_valid ``(T, N, 25)``; pose_3d ``(T, N, 25, 3)``
            root-centred, camera axes.
        K, R, t, dist: ``(T, 3, 3)``, ``(T, 3, 3)``, ``(T, 3)``, ``(T, 2)`` (one camera per frame,
            broadcast over the N players).
        present: ``(T, N)`` bool, False where the player is absent.

    Returns:
        ``root_cam`` ``(T, N, 3)``, ``ground_cam`` ``(T, N, 3)`` (the pitch hit of the ray),
        ``joint`` ``(T, N)`` (the foot joint used) and ``code`` ``(T, N)`` uint8.
    """
    joint, found = lowest_foot_joint(keypoints_2d, joint_valid)
    uv = torch.gather(keypoints_2d, -2, joint[..., None, None].expand(*joint.shape, 1, 2))[..., 0, :]
    uv = torch.where(found[..., None], uv, torch.zeros_like(uv))
    rays, ok = geo.pixel_rays(uv, K, dist)                       # (T, N, 3)
    _, q_cam, hit_code = geo.intersect_ground(rays, R, t)
    offset = torch.gather(pose_3d, -2, joint[..., None, None].expand(*joint.shape, 1, 3))[..., 0, :]
    root = q_cam - offset
    T, N = joint.shape
    absent = torch.zeros((T, N), dtype=torch.bool) if present is None else ~present
    code = combine(
        np.where(absent.numpy(), int(Invalid.ABSENT), 0).astype(np.uint8),
        np.where(found.numpy(), 0, int(Invalid.NO_FOOT)).astype(np.uint8),
        np.where(ok.numpy(), 0, int(Invalid.UNDISTORT_FAILED)).astype(np.uint8),
        hit_code.numpy(),
        np.where(torch.isfinite(root).all(-1).numpy(), 0, int(Invalid.NON_FINITE)).astype(np.uint8),
    )
    bad = torch.from_numpy(code != 0)
    nan = torch.full_like(root, float("nan"))
    return (torch.where(bad[..., None], nan, root), torch.where(bad[..., None], nan, q_cam),
            joint, torch.from_numpy(code))


def ray_ground_sequence(seq: Sequence, dtype=torch.float64) -> RootEstimate:
    """:func:`ray_ground` on a :class:`~fieldsdk.data.Sequence`."""
    o = seq.observations
    K, R, t, dist = _cams(seq, dtype)
    T, N = o.shape
    root, ground, joint, code = ray_ground(
        torch.as_tensor(o.keypoints_2d, dtype=dtype), torch.as_tensor(o.joint_valid),
        torch.as_tensor(o.pose_3d, dtype=dtype), K, R, t, dist, torch.as_tensor(o.present))
    return RootEstimate(root.numpy(), code.numpy(),
                        {"ground_cam": ground.numpy(), "foot_joint": joint.numpy()})


def _spread(xy: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """RMS distance of the masked points ``(*, J, 2)`` to their masked centroid -> ``(*,)``."""
    w = mask.to(xy.dtype)[..., None]
    n = w.sum(-2).clamp(min=1)
    xy0 = torch.where(mask[..., None], xy, torch.zeros_like(xy))
    c = (xy0 * w).sum(-2) / n
    return (((xy0 - c[..., None, :]) ** 2 * w).sum((-2, -1)) / n[..., 0]).sqrt()


def box_height(
    keypoints_2d: torch.Tensor, joint_valid: torch.Tensor, pose_3d: torch.Tensor,
    boxes: torch.Tensor, K: torch.Tensor, dist: torch.Tensor, *,
    reference: str = "keypoints", box_margin: float = 1.12, min_joints: int = 6,
    iters: int = 8, present: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Depth from apparent size, batched over ``(T, N)``.

    The root is placed on the ray through the observed 2D root (hip midpoint keypoints;
    box centre when hips are missing) at the depth ``Z`` where the relative skeleton,
    projected through the (undistorted) pinhole, has the observed 2D spread: the RMS
    spread of the valid keypoints (``reference="keypoints"``) or the box height divided by
    ``box_margin`` against the skeleton's vertical extent (``reference="box"``).
    ``Z`` is found by fixed-point iteration ``Z <- Z * s(Z) / s_obs`` (``s`` ∝ 1/Z).

    Args:
        keypoints_2d ``(T, N, 25, 2)``, joint_valid ``(T, N, 25)``, pose_3d ``(T, N, 25, 3)``,
        boxes ``(T, N, 4)``, K ``(T, 1, 3, 3)``, dist ``(T, 1, 2)``.

    Returns:
        ``root_cam`` ``(T, N, 3)`` and ``code`` ``(T, N)`` uint8.
    """
    xy, ok_und = geo.undistort_pixels(keypoints_2d, K, dist)         # (T, N, 25, 2)
    mask = joint_valid & ok_und & torch.isfinite(xy).all(-1)
    # observed size, and the 2D anchor the root ray passes through
    box_c = torch.stack(((boxes[..., 0] + boxes[..., 2]) / 2, (boxes[..., 1] + boxes[..., 3]) / 2), -1)
    box_xy, ok_box = geo.undistort_pixels(box_c[..., None, :], K, dist)
    hips = mask[..., R_HIP] & mask[..., L_HIP]
    root_xy = torch.where(hips[..., None], 0.5 * (xy[..., R_HIP, :] + xy[..., L_HIP, :]), box_xy[..., 0, :])
    if reference == "keypoints":
        s_obs = _spread(xy, mask)
        enough = mask.sum(-1) >= min_joints
    elif reference == "box":
        # top and bottom of the box, undistorted, in normalised coordinates
        cx = box_c[..., 0]
        tb = torch.stack((torch.stack((cx, boxes[..., 1]), -1), torch.stack((cx, boxes[..., 3]), -1)), -2)
        tb_xy, ok_tb = geo.undistort_pixels(tb, K, dist)
        s_obs = (tb_xy[..., 1, 1] - tb_xy[..., 0, 1]) / box_margin
        enough = ok_tb.all(-1)
    else:
        raise ValueError(f"reference must be 'keypoints' or 'box', got {reference!r}")
    pose_ok = torch.isfinite(pose_3d).all(-1)
    size_mask = (mask if reference == "keypoints" else torch.ones_like(mask)) & pose_ok
    ray = torch.cat((root_xy, torch.ones_like(root_xy[..., :1])), -1)      # (T, N, 3)
    # initial guess from the skeleton's vertical extent and the pinhole scale
    rel = torch.where(pose_ok[..., None], pose_3d, torch.zeros_like(pose_3d))
    extent = (rel[..., 1].masked_fill(~pose_ok, -1e9).amax(-1) - rel[..., 1].masked_fill(~pose_ok, 1e9).amin(-1))
    Z = (extent / s_obs.clamp(min=1e-9)).clamp(1.0, 1e4)
    if reference == "keypoints":
        Z = Z * 0.35  # spread is ~1/3 of the height; only the start of the iteration
    for _ in range(iters):
        P = Z[..., None, None] * ray[..., None, :] + rel                       # (T, N, 25, 3)
        proj = P[..., :2] / P[..., 2:3].clamp(min=1e-6)
        if reference == "keypoints":
            s = _spread(proj, size_mask)
        else:
            s = (proj[..., 1].masked_fill(~size_mask, -1e9).amax(-1)
                 - proj[..., 1].masked_fill(~size_mask, 1e9).amin(-1))
        Z = (Z * s / s_obs.clamp(min=1e-12)).clamp(0.5, 1e4)
    root = Z[..., None] * ray
    T, N = root.shape[:2]
    absent = torch.zeros((T, N), dtype=torch.bool) if present is None else ~present
    good_obs = enough & (s_obs > 0) & torch.isfinite(s_obs)
    code = combine(
        np.where(absent.numpy(), int(Invalid.ABSENT), 0).astype(np.uint8),
        np.where(hips.numpy() | ok_box[..., 0].numpy(), 0, int(Invalid.UNDISTORT_FAILED)).astype(np.uint8),
        np.where(good_obs.numpy(), 0, int(Invalid.NO_SCALE)).astype(np.uint8),
        np.where(torch.isfinite(root).all(-1).numpy(), 0, int(Invalid.NON_FINITE)).astype(np.uint8),
    )
    bad = torch.from_numpy(code != 0)
    return torch.where(bad[..., None], torch.full_like(root, float("nan")), root), torch.from_numpy(code)


def box_height_sequence(seq: Sequence, dtype=torch.float64, **kw) -> RootEstimate:
    """:func:`box_height` on a :class:`~fieldsdk.data.Sequence`."""
    o = seq.observations
    K, _, _, dist = _cams(seq, dtype)
    root, code = box_height(
        torch.as_tensor(o.keypoints_2d, dtype=dtype), torch.as_tensor(o.joint_valid),
        torch.as_tensor(o.pose_3d, dtype=dtype), torch.as_tensor(o.boxes, dtype=dtype),
        K[:, None], dist[:, None], present=torch.as_tensor(o.present), **kw)
    return RootEstimate(root.numpy(), code.numpy())
