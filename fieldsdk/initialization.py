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

import math

import numpy as np
import torch

from . import geometry as geo
from .data import Sequence
from .joints import FOOT_JOINTS, L_HIP, R_HIP
from .stages import RootEstimate
from .validity import Invalid

_FOOT = torch.tensor(FOOT_JOINTS)


def _runs(indices) -> list[tuple[int, int]]:
    """Contiguous ``[start, stop)`` runs of sorted ``indices``."""
    runs: list[list[int]] = []
    for i in indices:
        if runs and runs[-1][1] == i:
            runs[-1][1] = i + 1
        else:
            runs.append([i, i + 1])
    return [tuple(r) for r in runs]


_FOOT_RUNS = _runs(FOOT_JOINTS) if list(FOOT_JOINTS) == sorted(FOOT_JOINTS) else None


def _take_feet(x: torch.Tensor, dim: int) -> torch.Tensor:
    """``x`` at the foot joints along ``dim`` (a concatenation of slices: faster than fancy indexing)."""
    if _FOOT_RUNS is None:
        return x.index_select(dim, _FOOT.to(x.device))
    d = dim % x.dim()
    return torch.cat([x[(slice(None),) * d + (slice(a, b),)] for a, b in _FOOT_RUNS], dim=dim)

#: default chunk of :func:`ray_ground_sequence`, in player-frames: bounds peak memory, and
#: temporaries that stay in cache run faster (measured: 2**14 to 2**15 best on CPU).
CHUNK_PLAYER_FRAMES = 1 << 14
#: the same for :func:`box_height_sequence`, whose temporaries are per joint (x 25).
CHUNK_PLAYER_FRAMES_BOX = 1 << 12


def _cams(seq: Sequence, dtype=torch.float64):
    c = seq.cameras
    return tuple(torch.as_tensor(a, dtype=dtype) for a in (c.K, c.R, c.t, c.dist))


def _mark(mask: torch.Tensor, reason: Invalid) -> torch.Tensor:
    """``uint8`` code tensor: ``reason`` where ``mask``, else OK."""
    return mask.to(torch.uint8) * int(reason)


def _combine(*codes: torch.Tensor) -> torch.Tensor:
    """First non-OK code per element, in argument order (torch twin of :func:`validity.combine`)."""
    out = codes[0]
    for c in codes[1:]:
        out = torch.where(out == 0, c, out)
    return out


def _frame_chunks(T: int, N: int, chunk: int | None):
    """Frame slices holding about ``chunk`` player-frames each (all frames when ``chunk`` is None)."""
    step = T if not chunk else max(1, int(chunk) // max(N, 1))
    for a in range(0, max(T, 1), max(step, 1)):
        yield slice(a, min(a + step, T))


def lowest_foot_joint(keypoints_2d: torch.Tensor, joint_valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Index (BODY_25) of the lowest valid foot keypoint per player-frame.

    The lowest keypoint in the image is the one with the largest ``v`` among the valid
    (flagged and finite) ankles, heels and toes.

    Args:
        keypoints_2d: ``(*, 25, 2)`` pixels.
        joint_valid: ``(*, 25)`` bool.

    Returns:
        ``joint`` ``(*,)`` long (BODY_25 index) and ``found`` ``(*,)`` bool.
    """
    foot = _FOOT.to(keypoints_2d.device)
    return _lowest_of(_take_feet(keypoints_2d, -2), _take_feet(joint_valid, -1), foot)


def _lowest_of(uv: torch.Tensor, valid: torch.Tensor, joints: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Max-``v`` valid candidate among ``uv`` ``(*, J, 2)`` -> (``joints[best]``, found)."""
    ok = valid & geo.finite_rows(uv)
    best = torch.where(ok, uv[..., 1], -float("inf")).argmax(dim=-1)
    return joints[best], ok.any(dim=-1)


def ray_ground(
    keypoints_2d: torch.Tensor, joint_valid: torch.Tensor, pose_3d: torch.Tensor,
    K: torch.Tensor, R: torch.Tensor, t: torch.Tensor, dist: torch.Tensor,
    present: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The paper's ray–ground root initialisation, batched.

    Per player-frame: the lowest valid foot keypoint ``j`` (max image ``v`` among the ankles,
    heels and toes flagged in ``joint_valid`` with finite 2D) is undistorted, its ray meets
    the pitch plane z = 0 at ``q_cam`` (camera axes), and ``root_cam = q_cam - pose_3d[j]``.
    (:class:`~fieldsdk.data.Observations` flags only joints with finite 2D and 3D.)

    Args:
        keypoints_2d: ``(T, N, 25, 2)``; joint_valid ``(T, N, 25)``; pose_3d ``(T, N, 25, 3)``
            root-centred, camera axes.
        K, R, t, dist: ``(T, 3, 3)``, ``(T, 3, 3)``, ``(T, 3)``, ``(T, 2)`` (one camera per frame,
            broadcast over the N players).
        present: ``(T, N)`` bool, False where the player is absent.

    Returns:
        ``root_cam`` ``(T, N, 3)``, ``ground_cam`` ``(T, N, 3)`` (the pitch hit of the ray),
        ``joint`` ``(T, N)`` (the foot joint used) and ``code`` ``(T, N)`` uint8
        (:class:`~fieldsdk.validity.Invalid`: ``ABSENT``; ``NON_FINITE`` where feet are
        flagged valid but hold NaN/inf (2D, or 3D of the chosen joint); ``NO_FOOT``;
        ``UNDISTORT_FAILED``; ``RAY_PARALLEL``; ``BEHIND_CAMERA``). Invalid player-frames
        are NaN.
    """
    foot = _FOOT.to(keypoints_2d.device)
    uv_feet, valid_feet = _take_feet(keypoints_2d, -2), _take_feet(joint_valid, -1)
    best, found = _lowest_of(uv_feet, valid_feet, torch.arange(len(FOOT_JOINTS), device=foot.device))
    joint = foot[best]
    flagged = valid_feet.any(-1)
    uv = torch.gather(uv_feet, -2, best[..., None, None].expand(*best.shape, 1, 2))[..., 0, :]
    uv = torch.where(found[..., None], uv, 0.0)
    rays, ok = geo.pixel_rays(uv, K, dist)                       # (T, N, 3)
    _, q_cam, hit_code = geo.intersect_ground(rays, R, t)
    offset = torch.gather(pose_3d, -2, joint[..., None, None].expand(*joint.shape, 1, 3))[..., 0, :]
    offset = torch.where(found[..., None], offset, 0.0)
    root = q_cam - offset
    absent = torch.zeros_like(found) if present is None else ~present.to(torch.bool)
    code = _combine(
        _mark(absent, Invalid.ABSENT),
        _mark(~found & flagged, Invalid.NON_FINITE),
        _mark(~found, Invalid.NO_FOOT),
        _mark(~ok, Invalid.UNDISTORT_FAILED),
        hit_code,
        _mark(~geo.finite_rows(root), Invalid.NON_FINITE),
    )
    bad = (code != 0)[..., None]
    nan = torch.full_like(root, float("nan"))
    return torch.where(bad, nan, root), torch.where(bad, nan, q_cam), joint, code


def ray_ground_sequence(seq: Sequence, dtype=torch.float64, chunk: int | None = CHUNK_PLAYER_FRAMES) -> RootEstimate:
    """:func:`ray_ground` on a :class:`~fieldsdk.data.Sequence`, ``chunk`` player-frames at a time."""
    o = seq.observations
    K, R, t, dist = _cams(seq, dtype)
    T, N = o.shape
    kp, jv, pose = (torch.as_tensor(o.keypoints_2d), torch.as_tensor(o.joint_valid), torch.as_tensor(o.pose_3d))
    present = torch.as_tensor(o.present)
    root = np.full((T, N, 3), np.nan)
    ground = np.full((T, N, 3), np.nan)
    joint = np.zeros((T, N), dtype=np.int64)
    code = np.zeros((T, N), dtype=np.uint8)
    for f in _frame_chunks(T, N, chunk):
        r, g, j, c = ray_ground(kp[f].to(dtype), jv[f], pose[f].to(dtype), K[f], R[f], t[f], dist[f], present[f])
        root[f], ground[f], joint[f], code[f] = r.numpy(), g.numpy(), j.numpy(), c.numpy()
    return RootEstimate(root, code, {"ground_cam": ground, "foot_joint": joint})


def _variance(u: torch.Tensor, w: torch.Tensor, n: torch.Tensor) -> torch.Tensor:
    """Variance of ``u`` ``(*, J)`` over the joints weighted by ``w`` (0/1), ``n = w.sum(-1)`` -> ``(*,)``."""
    du = u - (u * w).sum(-1, keepdim=True) / n[..., None]
    return (du * du * w).sum(-1) / n


def _spread(u: torch.Tensor, v: torch.Tensor, w: torch.Tensor, n: torch.Tensor,
            fu: torch.Tensor | float = 1.0, fv: torch.Tensor | float = 1.0) -> torch.Tensor:
    """RMS distance of the points ``(fu u, fv v)`` (``u, v`` ``(*, J)``, weights ``w`` (0/1),
    ``n = w.sum(-1)`` clamped >= 1, finite where ``w`` is 0) to their centroid -> ``(*,)``."""
    return (fu * fu * _variance(u, w, n) + fv * fv * _variance(v, w, n)).sqrt()


def _extent(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``max - min`` of the masked ``values`` ``(*, J)`` -> ``(*,)`` (negative where none)."""
    return values.masked_fill(~mask, -1e30).amax(-1) - values.masked_fill(~mask, 1e30).amin(-1)


def box_height(
    keypoints_2d: torch.Tensor, joint_valid: torch.Tensor, pose_3d: torch.Tensor,
    boxes: torch.Tensor, K: torch.Tensor, dist: torch.Tensor, *,
    reference: str = "keypoints", box_margin: float = 1.12, min_joints: int = 6,
    iters: int = 8, present: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Depth from apparent size, batched over ``(T, N)``.

    The root is placed on the ray through the observed 2D root (the hips' keypoints; the
    box centre when hips are missing) at the depth ``Z`` where the relative skeleton
    placed there, projected with the camera's distortion, has the observed size in pixels:

    * ``reference="keypoints"``: the RMS spread of the valid keypoints about their centroid;
    * ``reference="box"``: the box height divided by ``box_margin`` (box height / joint
      extent), against the skeleton's vertical pixel extent.

    ``Z`` is found by the fixed-point iteration ``Z <- Z * s(Z) / s_obs`` (``s`` ∝ 1/Z, at
    most ``iters`` steps, stopping once converged), and with hips visible the ray is
    re-aimed at each step so that the placed skeleton's hips project onto the observed
    ones (the 2D midpoint of two hips is not the image of their 3D midpoint). Sizes are
    compared in distorted pixels, so only the 3 anchor points per player-frame are
    undistorted. Needs no ground contact, so it answers for airborne players.

    Args:
        keypoints_2d ``(T, N, 25, 2)``, joint_valid ``(T, N, 25)``, pose_3d ``(T, N, 25, 3)``,
        boxes ``(T, N, 4)``, K ``(T, 1, 3, 3)``, dist ``(T, 1, 2)``.

    Returns:
        ``root_cam`` ``(T, N, 3)`` and ``code`` ``(T, N)`` uint8 (``ABSENT``,
        ``UNDISTORT_FAILED`` where neither hips nor box centre give a ray, ``NO_SCALE`` where
        the size cannot be measured, ``NON_FINITE``); invalid player-frames are NaN.
    """
    if reference not in ("keypoints", "box"):
        raise ValueError(f"reference must be 'keypoints' or 'box', got {reference!r}")
    pose_ok = geo.finite_rows(pose_3d)
    mask = joint_valid & geo.finite_rows(keypoints_2d) & pose_ok   # same joints on both sides
    rel = torch.where(pose_ok[..., None], pose_3d, 0.0)
    rel_x, rel_y, rel_z = rel[..., 0], rel[..., 1], rel[..., 2]
    # the anchors of the root ray, undistorted: both hips and the box centre
    box_c = torch.stack(((boxes[..., 0] + boxes[..., 2]) / 2, (boxes[..., 1] + boxes[..., 3]) / 2), -1)
    anchors = torch.stack((keypoints_2d[..., R_HIP, :], keypoints_2d[..., L_HIP, :], box_c), -2)
    a_xy, a_ok = geo.undistort_pixels(anchors, K, dist)                  # (T, N, 3, 2)
    hips = mask[..., R_HIP] & mask[..., L_HIP] & a_ok[..., 0] & a_ok[..., 1]
    ok_box = a_ok[..., 2]
    hip_mid = torch.where(hips[..., None], 0.5 * (a_xy[..., 0, :] + a_xy[..., 1, :]), 0.0)
    root_xy = torch.where(hips[..., None], hip_mid, torch.where(ok_box[..., None], a_xy[..., 2, :], 0.0))
    fx, fy = K[..., 0, 0], K[..., 1, 1]                                    # (T, 1)
    # per-camera coefficients materialised to the joints' shape: torch's CPU kernels are
    # many times slower on small broadcast dims
    k1 = dist[..., 0, None].expand(rel_z.shape).contiguous()
    k2 = dist[..., 1, None].expand(rel_z.shape).contiguous()
    if reference == "keypoints":
        w = mask.to(rel.dtype)
        n = w.sum(-1).clamp(min=1)
        obs = torch.where(mask[..., None], keypoints_2d, 0.0)
        s_obs = _spread(obs[..., 0], obs[..., 1], w, n)                      # pixels
        enough = mask.sum(-1) >= min_joints
    else:
        s_obs = (boxes[..., 3] - boxes[..., 1]) / box_margin                 # pixels
        enough = torch.isfinite(s_obs)
    good_obs = enough & (s_obs > 0) & torch.isfinite(s_obs)
    s_safe = torch.where(good_obs, s_obs, 1.0)
    # initial guess from the skeleton's vertical extent and the pinhole scale
    Z = (fy * _extent(rel_y, pose_ok).clamp(min=0.1) / s_safe).clamp(1.0, 1e4)
    if reference == "keypoints":
        Z = Z * 0.35  # spread is ~1/3 of the height; only the start of the iteration
    live = good_obs & (hips | ok_box)
    for _ in range(iters):
        den = (Z[..., None] + rel_z).clamp(min=1e-6)                        # (T, N, 25)
        x = (Z[..., None] * root_xy[..., 0, None] + rel_x) / den
        y = (Z[..., None] * root_xy[..., 1, None] + rel_y) / den
        r2 = x * x + y * y
        rad = 1 + r2 * (k1 + k2 * r2)
        if reference == "keypoints":
            s = _spread(x * rad, y * rad, w, n, fx, fy)
        else:
            s = fy * _extent(y * rad, pose_ok)
        Z_new = (Z * s / s_safe).clamp(0.5, 1e4)
        # re-aim the ray: the placed hips' projected midpoint onto the observed one
        mid = 0.5 * torch.stack((x[..., R_HIP] + x[..., L_HIP], y[..., R_HIP] + y[..., L_HIP]), -1)
        shift = torch.where(hips[..., None], hip_mid - mid, 0.0)
        change = torch.maximum((Z_new - Z).abs() / Z, torch.maximum(shift[..., 0].abs(), shift[..., 1].abs()))
        Z, root_xy = Z_new, root_xy + shift
        if not bool((change[live] > 1e-14).any()):
            break
    root = Z[..., None] * torch.cat((root_xy, torch.ones_like(root_xy[..., :1])), -1)
    absent = torch.zeros_like(hips) if present is None else ~present.to(torch.bool)
    code = _combine(
        _mark(absent, Invalid.ABSENT),
        _mark(~(hips | ok_box), Invalid.UNDISTORT_FAILED),
        _mark(~good_obs, Invalid.NO_SCALE),
        _mark(~geo.finite_rows(root), Invalid.NON_FINITE),
    )
    return torch.where((code != 0)[..., None], float("nan"), root), code


def box_height_sequence(seq: Sequence, dtype=torch.float64, chunk: int | None = CHUNK_PLAYER_FRAMES_BOX,
                        **kw) -> RootEstimate:
    """:func:`box_height` on a :class:`~fieldsdk.data.Sequence`, ``chunk`` player-frames at a time."""
    o = seq.observations
    K, _, _, dist = _cams(seq, dtype)
    T, N = o.shape
    kp, jv, pose, boxes = (torch.as_tensor(o.keypoints_2d), torch.as_tensor(o.joint_valid),
                           torch.as_tensor(o.pose_3d), torch.as_tensor(o.boxes))
    present = torch.as_tensor(o.present)
    root = np.full((T, N, 3), np.nan)
    code = np.zeros((T, N), dtype=np.uint8)
    for f in _frame_chunks(T, N, chunk):
        r, c = box_height(kp[f].to(dtype), jv[f], pose[f].to(dtype), boxes[f].to(dtype),
                          K[f, None], dist[f, None], present=present[f], **kw)
        root[f], code[f] = r.numpy(), c.numpy()
    return RootEstimate(root, code)


def _undistort_radius_scalar(rd: float, k1: float, k2: float, iters: int = 60) -> float | None:
    """Scalar twin of :func:`fieldsdk.geometry.undistort_normalized` on the radius (None: no preimage)."""
    a, b = 5.0 * k2, 3.0 * k1
    disc = b * b - 4.0 * a
    fold = math.inf
    if disc >= 0:
        sq = math.sqrt(disc)
        q = -0.5 * (b + (-sq if b < 0 else sq))
        for s in ((q / a) if a != 0 else math.inf, (1.0 / q) if q != 0 else math.inf):
            if 0 < s < fold ** 2:
                fold = math.sqrt(s)
    if math.isfinite(fold):
        s = fold * fold
        if rd > fold * (1 + k1 * s + k2 * s * s):
            return None
        hi = fold
    else:
        m = 1 - k1 * k1 / (4 * k2) if (k1 < 0 and k2 > 0) else 1.0
        hi = rd / max(m, 1e-12) * (1 + 1e-12) + 1e-300
    lo, r = 0.0, (rd if rd <= hi else 0.5 * hi)
    for _ in range(iters):
        r2 = r * r
        f, df = r * (1 + k1 * r2 + k2 * r2 * r2) - rd, 1 + 3 * k1 * r2 + 5 * k2 * r2 * r2
        if f < 0:
            lo = r
        elif f > 0:
            hi = r
        newton = r - f / df if df > 0 else math.nan
        r_new = newton if (df > 0 and lo <= newton <= hi) else 0.5 * (lo + hi)
        step, r = abs(r_new - r), r_new
        if step <= 1e-13 * (1 + r) or hi - lo <= 1e-13 * (1 + r):
            break
    r2 = r * r
    return r if 1 + 3 * k1 * r2 + 5 * k2 * r2 * r2 > 0 else None


def ray_ground_loop(seq: Sequence) -> RootEstimate:
    """The same maths as :func:`ray_ground_sequence`, one player-frame at a time in plain Python.

    A slow reference for tests and for the throughput benchmark; do not use it for work.
    """
    o, c = seq.observations, seq.cameras
    T, N = o.shape
    kp, jv, pose, present = o.keypoints_2d, o.joint_valid, o.pose_3d, o.present
    root = np.full((T, N, 3), np.nan)
    code = np.zeros((T, N), dtype=np.uint8)
    for t in range(T):
        (fx, _, cx), (_, fy, cy), _ = c.K[t].tolist()
        k1, k2 = c.dist[t].tolist()
        R, tt = c.R[t].tolist(), c.t[t].tolist()
        C = [-(R[0][i] * tt[0] + R[1][i] * tt[1] + R[2][i] * tt[2]) for i in range(3)]
        for n in range(N):
            if not present[t, n]:
                code[t, n] = Invalid.ABSENT
                continue
            best, v_best = -1, -math.inf
            for j in FOOT_JOINTS:
                u, v = kp[t, n, j].tolist()
                if jv[t, n, j] and math.isfinite(u) and math.isfinite(v) and v > v_best:
                    best, v_best = j, v
            if best < 0:
                code[t, n] = Invalid.NO_FOOT
                continue
            u, v = kp[t, n, best].tolist()
            xd, yd = (u - cx) / fx, (v - cy) / fy
            rd = math.hypot(xd, yd)
            r = _undistort_radius_scalar(rd, k1, k2)
            if r is None:
                code[t, n] = Invalid.UNDISTORT_FAILED
                continue
            scale = r / rd if rd > 0 else 1.0
            ray = (xd * scale, yd * scale, 1.0)
            d = [R[0][i] * ray[0] + R[1][i] * ray[1] + R[2][i] * ray[2] for i in range(3)]
            if abs(d[2]) < geo.PARALLEL_EPS * math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2):
                code[t, n] = Invalid.RAY_PARALLEL
                continue
            lam = -C[2] / d[2]
            if not lam > 0:
                code[t, n] = Invalid.BEHIND_CAMERA
                continue
            off = pose[t, n, best].tolist()
            if not all(math.isfinite(x) for x in off):
                code[t, n] = Invalid.NON_FINITE
                continue
            root[t, n] = (lam * ray[0] - off[0], lam * ray[1] - off[1], lam * ray[2] - off[2])
    return RootEstimate(root, code)
