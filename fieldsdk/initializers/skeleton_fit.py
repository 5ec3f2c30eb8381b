"""Ground-constrained skeleton fit: the root from every observed joint, not from one foot.

Ray–ground (the paper's) casts one ray, through the foot keypoint lowest in the image, and
takes that maximum of up to eight noisy ``v`` at face value: the maximum of noisy values sits
below the true one, so the root comes out nearer the camera by an amount that follows the 2D
detector's noise (``benchmarks/foot_selection.py``), and a learned residual then learns to undo
the bias of the detectors it was trained on. This initializer places the whole relative
skeleton instead:

* every joint ``j`` observed in 2D and 3D gives a ray ``d_j`` (undistorted, unit, camera axes);
  the joint sits at ``r + s p_j`` (``r`` the root, ``p_j`` its relative 3D offset, ``s`` a scale
  of the relative pose, which lifters get wrong by a few percent), and its distance from its ray
  is ``|(I - d_j d_j^T)(r + s p_j)|`` metres;
* the ground constraint: the feet the pose puts lowest (within ``foot_band_m`` of its lowest
  foot; their mean height) touch the pitch, ``n . (r + s p_low) = n . t`` with ``n`` the
  pitch's vertical in camera axes — a linear equality;
* minimise the sum of squared ray distances, Cauchy-reweighted (``robust_scale_m``) so that a
  left/right swap or an outlying keypoint counts little, plus ``scale_prior (s - 1)^2``: a
  linear least-squares problem with one equality, a 5 x 5 system per player-frame, solved
  batched (:func:`fit_roots`).

By default (``track_scale``) that fit runs twice: first with the scale free in every frame,
then with it held at the median of the track's free scales within ``scale_half_window`` frames
either side (:func:`track_median`; a player's size does not change along a track).

No maximum over noisy values, and the 2D noise of ~25 joints averages; the scale absorbs most
of a lifter's size error. Where a player-frame has fewer than ``min_joints`` joints, or the fit
is singular, non-finite, behind the camera or its scale implausible, the root is ray–ground's
(``foot = pose-band``) and the frame is counted in ``extras['fallback']``; frames ray–ground
marks invalid stay invalid with its codes.

Shapes: ``T`` frames, ``N`` players, 25 BODY_25 joints; ``M`` flat player-frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from fieldsdk.core import geometry as geo
from fieldsdk.core.data import Sequence
from fieldsdk.core.joints import FOOT_JOINTS, NUM_JOINTS
from fieldsdk.initializers.common import foot_heights, frame_chunks
from fieldsdk.initializers.ray_ground import FOOT_BAND_M, ray_ground_sequence
from fieldsdk.stages import ProgressCallback, RootEstimate

__all__ = ["fit_roots", "skeleton_fit_sequence", "track_median"]

_FEET = np.asarray(FOOT_JOINTS)
#: scales of the relative pose outside this range mean the fit found no sensible skeleton: fall back
SCALE_RANGE = (0.5, 2.0)
#: ``track_scale``: frames either side whose free scales give a frame its held scale (3 s at 50 fps)
SCALE_HALF_WINDOW = 150
#: the prior weight (m^2) that holds the scale at the track's median (the data term's is ~1)
HELD_SCALE_PRIOR = 1e4
#: player-frames per chunk (the fit's temporaries are per joint: x 25)
CHUNK_PLAYER_FRAMES_FIT = 1 << 12


def fit_roots(rays: np.ndarray, valid: np.ndarray, pose: np.ndarray, normal: np.ndarray, plane: np.ndarray,
              low: np.ndarray, scale_prior: float = 1.0, robust_scale_m: float = 0.15,
              iterations: int = 5, scale_mean: np.ndarray | float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The ground-constrained skeleton fit of ``M`` player-frames (numpy, float64).

    Args:
        rays: ``(M, J, 3)`` unit ray directions of the joints' 2D keypoints, camera axes.
        valid: ``(M, J)`` bool, the joints to fit (rays and offsets finite).
        pose: ``(M, J, 3)`` relative 3D pose, camera axes, root-centred.
        normal: ``(M, 3)`` the pitch's vertical in camera axes (``R[:, 2]``).
        plane: ``(M,)`` ``normal . t``: the pitch is ``normal . X = plane``.
        low: ``(M,)`` ``normal . p_low``, the lowest feet's offset along ``normal``.
        scale_prior: weight (m^2) of ``(s - scale_mean)^2`` beside the summed squared ray distances.
        robust_scale_m: the Cauchy weights' scale (ray distance, metres).
        iterations: weighted solves (the first unweighted).
        scale_mean: ``(M,)`` or a scalar, the scale the prior pulls toward.

    Returns:
        ``root`` ``(M, 3)`` camera axes and the pose ``scale`` ``(M,)``; NaN where the system
        is singular or a value not finite.
    """
    M = len(rays)
    d = np.where(valid[..., None], rays, 0.0)
    p = np.where(valid[..., None], pose, 0.0)
    dp = (d * p).sum(-1)                                         # (M, J)
    Pp = p - d * dp[..., None]                                   # (I - d d^T) p
    pPp = (p * Pp).sum(-1)
    pp = (p * p).sum(-1)
    a = np.concatenate((normal, low[:, None]), axis=1)           # the constraint's row over (r, s)
    w = valid.astype(np.float64)
    eye = np.eye(3)
    A = np.zeros((M, 5, 5))
    A[:, :4, 4] = a
    A[:, 4, :4] = a
    rhs = np.zeros((M, 5))
    rhs[:, 3] = scale_prior * np.asarray(scale_mean, np.float64)
    rhs[:, 4] = plane
    finite = np.isfinite(A).all((1, 2)) & np.isfinite(rhs).all(1)
    for _ in range(max(1, iterations)):
        wd = w[..., None] * d
        A[:, :3, :3] = w.sum(-1)[:, None, None] * eye - np.matmul(wd.transpose(0, 2, 1), d)
        A[:, :3, 3] = np.matmul(w[:, None, :], Pp)[:, 0]
        A[:, 3, :3] = A[:, :3, 3]
        A[:, 3, 3] = (w * pPp).sum(-1) + scale_prior
        ok = finite & np.isfinite(A[:, :4, :4]).all((1, 2))
        Ai = np.where(ok[:, None, None], A, np.eye(5))
        try:
            sol = np.linalg.solve(Ai, np.where(ok[:, None], rhs, 0.0)[..., None])[..., 0]
        except np.linalg.LinAlgError:                            # a singular row: solve row by row
            sol = np.full((M, 5), np.nan)
            for i in np.flatnonzero(ok):
                try:
                    sol[i] = np.linalg.solve(Ai[i], rhs[i])
                except np.linalg.LinAlgError:
                    ok[i] = False
        root = np.where(ok[:, None], sol[:, :3], np.nan)
        scale = np.where(ok, sol[:, 3], np.nan)
        # squared ray distance of x = r + s p from its unit ray: |x|^2 - (d . x)^2
        dx = np.matmul(d, root[:, :, None])[..., 0] + scale[:, None] * dp
        px = np.matmul(p, root[:, :, None])[..., 0]
        xx = (root * root).sum(-1)[:, None] + 2 * scale[:, None] * px + (scale * scale)[:, None] * pp
        e2 = np.maximum(xx - dx * dx, 0.0)
        w = np.where(valid & np.isfinite(e2), 1.0 / (1.0 + e2 / robust_scale_m ** 2), 0.0)
    return root, scale


def skeleton_fit_sequence(seq: Sequence, foot_band_m: float = FOOT_BAND_M, scale_prior: float = 1.0,
                          robust_scale_m: float = 0.15, iterations: int = 5, min_joints: int = 4,
                          chunk: int | None = CHUNK_PLAYER_FRAMES_FIT, track_scale: bool = True,
                          scale_half_window: int = SCALE_HALF_WINDOW,
                          progress: ProgressCallback | None = None) -> RootEstimate:
    """Roots of a :class:`~fieldsdk.core.data.Sequence` by the ground-constrained skeleton fit.

    ``track_scale`` (default): first fit every frame with the scale free, then fit again with the
    scale held at the median of the track's free scales within ``scale_half_window`` frames either
    side (:func:`track_median`): a player's size does not change along a track, so the lifter's
    size error is measured over many frames instead of guessed from one; ``scale_prior`` is then
    unused. Off: one fit per frame with ``scale_prior``.

    Returns the estimate with extras ``ground_cam`` ``(T, N, 3)`` (``root + p_foot``: the chosen
    lowest foot's position, so that ``root = ground_cam - pose_3d[foot_joint]`` as with
    ray–ground), ``foot_joint`` ``(T, N)`` (the pose's lowest valid foot), ``scale`` ``(T, N)``
    (the fitted scale of the relative pose; NaN where not fitted) and ``fallback`` ``(T, N)``
    bool (valid frames whose root is ray–ground's, ``foot = pose-band``).
    """
    rg = ray_ground_sequence(seq, foot="pose-band", foot_band_m=foot_band_m)
    o = seq.observations
    T, N = o.shape
    parts = _fit_inputs(seq, rg, foot_band_m, min_joints, chunk)
    fit = dict(robust_scale_m=robust_scale_m, iterations=iterations)
    if track_scale:
        free = np.full((T, N), np.nan)
        for q in parts:
            with np.errstate(all="ignore"):
                _, sc = fit_roots(q.rays, q.valid, q.pose, q.normal, q.plane, q.low, scale_prior=0.0, **fit)
            free[q.t, q.n] = sc
        free = np.where((free >= SCALE_RANGE[0]) & (free <= SCALE_RANGE[1]), free, np.nan)
        held = track_median(free, scale_half_window)
        prior, mean = HELD_SCALE_PRIOR, np.where(np.isfinite(held), held, 1.0)
    else:
        prior, mean = scale_prior, np.ones((T, N))
    root = np.array(rg.root_cam, dtype=np.float64, copy=True)
    scale = np.full((T, N), np.nan)
    fitted = np.zeros((T, N), dtype=bool)
    foot_joint = np.array(rg.extras["foot_joint"], copy=True)
    for q in parts:
        with np.errstate(all="ignore"):
            r, sc = fit_roots(q.rays, q.valid, q.pose, q.normal, q.plane, q.low, scale_prior=prior,
                              scale_mean=mean[q.t, q.n], **fit)
            good = np.isfinite(r).all(-1) & (sc >= SCALE_RANGE[0]) & (sc <= SCALE_RANGE[1]) & (r[:, 2] > 0)
        t, n = q.t[good], q.n[good]
        root[t, n], scale[t, n], fitted[t, n], foot_joint[t, n] = r[good], sc[good], True, q.foot[good]
        if progress is not None:
            progress(int(q.t[-1]) + 1, T)                              # parts run in frame order
    offset = np.take_along_axis(np.asarray(o.pose_3d, np.float64), foot_joint[..., None, None], axis=2)[:, :, 0]
    ground = np.where(fitted[..., None], root + offset, rg.extras["ground_cam"])
    root = np.where(rg.valid[..., None], root, np.nan)
    ground = np.where(rg.valid[..., None], ground, np.nan)
    extras = {"ground_cam": ground, "foot_joint": foot_joint, "scale": scale, "fallback": rg.valid & ~fitted}
    if progress is not None:
        progress(T, T)
    return RootEstimate(root, rg.code, extras)


def track_median(values: np.ndarray, half_window: int) -> np.ndarray:
    """Each frame's median of its track's finite ``values`` within ``half_window`` frames either side.

    ``values`` ``(T, N)`` with NaN where a frame has none; the result ``(T, N)``, NaN where the
    window holds no finite value. Each window is sorted once (NaN last) and its middle finite
    value(s) taken: the same numbers as ``np.nanmedian`` over the windows, five times faster. Exact over any chunk that carries ``half_window`` frames of
    context on each side (the plugin declares them as its ``context_frames``).
    """
    T, N = values.shape
    out = np.full((T, N), np.nan)
    w = 2 * half_window + 1
    pad = np.full(half_window, np.nan)
    for n in range(N):
        col = np.concatenate((pad, values[:, n], pad))
        col[~np.isfinite(col)] = np.nan                            # +-inf count as missing
        seen = np.concatenate(([0], np.cumsum(np.isfinite(col))))
        k = seen[w:] - seen[:-w]                                   # (T,) finite values per window
        has = k > 0
        if not has.any():
            continue
        windows = np.sort(np.lib.stride_tricks.sliding_window_view(col, w)[has], axis=-1)   # NaN sort last
        k = k[has][:, None]
        lo = np.take_along_axis(windows, (k - 1) // 2, axis=1)[:, 0]
        hi = np.take_along_axis(windows, k // 2, axis=1)[:, 0]
        out[has, n] = (lo + hi) / 2
    return out


@dataclass
class _FitRows:
    """The fit's inputs for the player-frames of a chunk it can fit (frame ``t``, player ``n``)."""

    t: np.ndarray
    n: np.ndarray
    rays: np.ndarray            # (M, 25, 3) unit, camera axes
    valid: np.ndarray           # (M, 25)
    pose: np.ndarray            # (M, 25, 3)
    normal: np.ndarray          # (M, 3)
    plane: np.ndarray           # (M,)
    low: np.ndarray             # (M,) normal . the lowest feet's mean offset
    foot: np.ndarray            # (M,) the pose's lowest valid foot joint


def _fit_inputs(seq: Sequence, rg: RootEstimate, foot_band_m: float, min_joints: int,
                chunk: int | None) -> list[_FitRows]:
    """Rays, offsets and the ground constraint of every player-frame that ray-ground ``rg`` finds valid
    and that has a valid foot and ``min_joints`` joints, a chunk of frames at a time."""
    o, c = seq.observations, seq.cameras
    T, N = o.shape
    normal_all = np.asarray(c.R, np.float64)[:, :, 2]                 # (T, 3) pitch z of a camera-axes vector
    plane_all = np.einsum("ti,ti->t", normal_all, np.asarray(c.t, np.float64))
    K, dist = torch.from_numpy(np.asarray(c.K, np.float64)), torch.from_numpy(np.asarray(c.dist, np.float64))
    parts = []
    for f in frame_chunks(T, N, chunk):
        F = f.stop - f.start
        if not rg.valid[f].any():
            continue
        uv = torch.from_numpy(np.asarray(o.keypoints_2d[f], np.float64).reshape(F, N * NUM_JOINTS, 2))
        with np.errstate(all="ignore"):
            rays, ok = geo.pixel_rays(uv, K[f], dist[f])
            rays = rays.numpy().reshape(F, N, NUM_JOINTS, 3)
            rays = rays / np.linalg.norm(rays, axis=-1, keepdims=True)
            pose = np.asarray(o.pose_3d[f], np.float64)
            valid = (o.joint_valid[f] & ok.numpy().reshape(F, N, NUM_JOINTS)
                     & np.isfinite(rays).all(-1) & np.isfinite(pose).all(-1))
            n = normal_all[f]
            height, up = foot_heights(valid, pose, c.R[f], c.t[f])
            band = np.isfinite(height) & (height <= height.min(-1, keepdims=True) + foot_band_m)
            low = up[:, None] * np.where(band, height, 0.0).sum(-1) / np.maximum(band.sum(-1), 1)
            rows = rg.valid[f] & band.any(-1) & (valid.sum(-1) >= min_joints)
        ti, ni = np.nonzero(rows)
        if ti.size:
            parts.append(_FitRows(ti + f.start, ni, rays[ti, ni], valid[ti, ni], pose[ti, ni], n[ti],
                                  plane_all[f][ti], low[ti, ni], _FEET[np.argmin(height[ti, ni], axis=-1)]))
    return parts
