"""Camera geometry as pure, batched, differentiable torch functions.

Shapes follow kornia: points ``(*, N, 2)`` or ``(*, N, 3)``, intrinsics ``(*, 3, 3)``,
rotations ``(*, 3, 3)``, translations ``(*, 3)``, radial distortion ``(*, 2)`` = ``(k1, k2)``;
leading dimensions broadcast. Projection goes through kornia; the inverse of the
distortion is an exact Newton solve on the radius (kornia's ``undistort_points`` runs a
fixed number of fixed-point steps that do not converge for k1 near 1), with gradients by
the implicit-function theorem, so ``gradcheck`` holds through it.

Convention: ``X_cam = R X_world + t``, camera axes x right, y down, z forward;
``x_d = x (1 + k1 r^2 + k2 r^4)`` on normalised coordinates.
"""

from __future__ import annotations

import torch
from kornia.geometry.calibration import distort_points as _kornia_distort
from kornia.geometry.camera import project_points as _kornia_project

from .validity import Invalid

Tensor = torch.Tensor

#: ``|d_z|`` below which a world ray counts as parallel to the pitch plane.
PARALLEL_EPS = 1e-9


def _intrinsics(K: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """fx, fy, cx, cy of ``K`` ``(*, 3, 3)``, each ``(*, 1)`` to broadcast over N points."""
    return K[..., 0, 0, None], K[..., 1, 1, None], K[..., 0, 2, None], K[..., 1, 2, None]


def pixels_to_normalized(uv: Tensor, K: Tensor) -> Tensor:
    """Pixels ``(*, N, 2)`` -> normalised image coordinates ``(*, N, 2)`` (distortion untouched)."""
    fx, fy, cx, cy = _intrinsics(K)
    return torch.stack(((uv[..., 0] - cx) / fx, (uv[..., 1] - cy) / fy), dim=-1)


def normalized_to_pixels(xy: Tensor, K: Tensor) -> Tensor:
    """Normalised coordinates ``(*, N, 2)`` -> pixels ``(*, N, 2)``."""
    fx, fy, cx, cy = _intrinsics(K)
    return torch.stack((xy[..., 0] * fx + cx, xy[..., 1] * fy + cy), dim=-1)


def _radial(r2: Tensor, dist: Tensor) -> Tensor:
    k1, k2 = dist[..., 0, None], dist[..., 1, None]
    return 1.0 + k1 * r2 + k2 * r2 * r2


def distort_normalized(xy: Tensor, dist: Tensor) -> Tensor:
    """Apply radial distortion to normalised points ``(*, N, 2)`` with ``dist`` ``(*, 2)``."""
    r2 = (xy * xy).sum(-1)
    return xy * _radial(r2, dist)[..., None]


def _opencv_dist(dist: Tensor) -> Tensor:
    """``(k1, k2)`` -> OpenCV's 5-vector ``(k1, k2, 0, 0, 0)``."""
    zeros = torch.zeros(*dist.shape[:-1], 3, dtype=dist.dtype, device=dist.device)
    return torch.cat((dist, zeros), dim=-1)


def project_camera(X_cam: Tensor, K: Tensor, dist: Tensor) -> Tensor:
    """Project camera-frame points ``(*, N, 3)`` to distorted pixels ``(*, N, 2)`` (kornia).

    Points at or behind the camera (z <= 0) give non-finite or meaningless pixels: check
    ``X_cam[..., 2] > 0`` where it matters.
    """
    uv = _kornia_project(X_cam, K[..., None, :, :])
    return _kornia_distort(uv, K, _opencv_dist(dist))


def project_world(X_world: Tensor, K: Tensor, R: Tensor, t: Tensor, dist: Tensor) -> Tensor:
    """Project world points ``(*, N, 3)`` through ``(K, R, t, dist)`` to pixels ``(*, N, 2)``."""
    return project_camera(world_to_camera(X_world, R, t), K, dist)


def undistort_normalized(
    xy_d: Tensor, dist: Tensor, iters: int = 30, tol: float = 1e-13
) -> tuple[Tensor, Tensor]:
    """Invert radial distortion exactly: ``(*, N, 2)`` distorted -> undistorted, and a bool ok ``(*, N)``.

    Solves ``r (1 + k1 r^2 + k2 r^4) = r_d`` for the undistorted radius by Newton's method
    from ``r = r_d`` (no gradient), then takes one differentiable Newton step from the
    converged root, which carries the exact implicit derivative. ``ok`` is False where
    the solve did not converge or the model folds over (derivative <= 0), i.e. the pixel
    has no unique undistorted preimage.
    """
    k1, k2 = dist[..., 0, None], dist[..., 1, None]
    rd = torch.linalg.vector_norm(xy_d, dim=-1)

    def f_df(r):
        r2 = r * r
        return r * (1 + k1 * r2 + k2 * r2 * r2) - rd, 1 + 3 * k1 * r2 + 5 * k2 * r2 * r2

    with torch.no_grad():
        r = rd.detach().clone()
        for _ in range(iters):
            f, df = f_df(r)
            step = f / torch.where(df.abs() > 1e-12, df, torch.ones_like(df))
            r = r - step
            if bool((step.abs() <= tol * (1 + r.abs())).all()):
                break
        f, df = f_df(r)
        ok = torch.isfinite(r) & (df > 0) & (r >= 0) & (f.abs() <= 1e-9 * (1 + rd))
        r0 = torch.where(ok, r, rd)
    f, df = f_df(r0)
    r = r0 - f / torch.where(ok, df, torch.ones_like(df))
    # scale = r / rd, with its limit 1 at the centre
    small = rd < 1e-12
    scale = torch.where(small, torch.ones_like(rd), r / torch.where(small, torch.ones_like(rd), rd))
    return xy_d * scale[..., None], ok


def undistort_pixels(uv: Tensor, K: Tensor, dist: Tensor) -> tuple[Tensor, Tensor]:
    """Distorted pixels ``(*, N, 2)`` -> undistorted normalised coordinates ``(*, N, 2)``, ok ``(*, N)``."""
    return undistort_normalized(pixels_to_normalized(uv, K), dist)


def pixel_rays(uv: Tensor, K: Tensor, dist: Tensor) -> tuple[Tensor, Tensor]:
    """Camera-frame ray directions ``(*, N, 3)`` with ``z = 1`` through pixels ``uv``, and ok ``(*, N)``."""
    xy, ok = undistort_pixels(uv, K, dist)
    return torch.cat((xy, torch.ones_like(xy[..., :1])), dim=-1), ok


def world_to_camera(X: Tensor, R: Tensor, t: Tensor) -> Tensor:
    """``(*, N, 3)`` world points -> camera frame, ``R X + t``."""
    return X @ R.transpose(-1, -2) + t[..., None, :]


def camera_to_world(X: Tensor, R: Tensor, t: Tensor) -> Tensor:
    """``(*, N, 3)`` camera-frame points -> world, ``R^T (X - t)``."""
    return (X - t[..., None, :]) @ R


def camera_center(R: Tensor, t: Tensor) -> Tensor:
    """Camera centres ``(*, 3)`` in world coordinates, ``C = -R^T t``."""
    return -(R.transpose(-1, -2) @ t[..., None])[..., 0]


def camera_forward(R: Tensor) -> Tensor:
    """Optical axes ``(*, 3)`` in world coordinates (``R^T e_z``, the third row of R)."""
    return R[..., 2, :]


def intersect_ground(
    rays_cam: Tensor, R: Tensor, t: Tensor, height: float | Tensor = 0.0
) -> tuple[Tensor, Tensor, Tensor]:
    """Intersect camera rays with the horizontal plane ``z = height``.

    Args:
        rays_cam: ``(*, N, 3)`` ray directions in camera axes (any length, pointing forward).
        R, t: ``(*, 3, 3)``, ``(*, 3)`` extrinsics.
        height: plane height in metres, scalar or broadcastable to ``(*, N)``.

    Returns:
        ``q_world`` ``(*, N, 3)``, ``q_cam`` ``(*, N, 3)``, and ``code`` ``(*, N)`` uint8 with
        :class:`~fieldsdk.validity.Invalid` ``RAY_PARALLEL`` or ``BEHIND_CAMERA`` where the
        ray has no forward hit (the points there are NaN).
    """
    C = camera_center(R, t)[..., None, :]                      # (*, 1, 3)
    d_world = rays_cam @ R                                     # R^T d, (*, N, 3)
    dz = d_world[..., 2]
    parallel = dz.abs() < PARALLEL_EPS
    lam = (height - C[..., 2]) / torch.where(parallel, torch.ones_like(dz), dz)
    behind = ~parallel & ~(lam > 0)
    code = torch.zeros(lam.shape, dtype=torch.uint8, device=lam.device)
    code = torch.where(parallel, torch.tensor(int(Invalid.RAY_PARALLEL), dtype=torch.uint8), code)
    code = torch.where(behind, torch.tensor(int(Invalid.BEHIND_CAMERA), dtype=torch.uint8), code)
    lam = torch.where(code == 0, lam, torch.full_like(lam, float("nan")))
    q_world = C + lam[..., None] * d_world
    q_cam = lam[..., None] * rays_cam
    return q_world, q_cam, code
