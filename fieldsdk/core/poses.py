"""Relative 3D poses as arrays: their root, re-centring on it, and which way they stand up.

Poses are ``(*, 25, 3)`` BODY_25 joints in metres, camera axes (OpenCV: x right, y down,
z forward); the root is the hip midpoint.
"""

from __future__ import annotations

import numpy as np

from fieldsdk.core.joints import JOINT_INDEX, MID_HIP, root_of


#: A pose whose hip midpoint is closer than this to the origin (metres) counts as already
#: centred and is left bit-for-bit untouched (a sub-micrometre shift would only add rounding).
CENTRED_TOL = 1e-6

def pose_root(pose: np.ndarray) -> np.ndarray:
    """Root (hip midpoint) of poses ``(*, 25, 3)`` -> ``(*, 3)``.

    ``(RHip + LHip) / 2`` where both hips are finite, else the MidHip joint (8, which sits at
    the hip midpoint in BODY_25), else NaN.
    """
    hips = root_of(pose)
    ok = np.isfinite(hips).all(-1, keepdims=True)
    return np.where(ok, hips, pose[..., MID_HIP, :])


def recentre_pose(pose: np.ndarray) -> np.ndarray:
    """``pose`` ``(*, 25, 3)`` translated so its root (:func:`pose_root`) is the origin.

    Poses already centred to within :data:`CENTRED_TOL` are returned unchanged, so
    re-centring is idempotent and exact on stored data. Poses without a root become NaN.
    """
    root = pose_root(pose)
    with np.errstate(invalid="ignore"):
        centred = np.abs(root).max(-1) <= CENTRED_TOL
    shift = np.where(centred[..., None], 0.0, root)
    return pose - shift[..., None, :]


def pose_up_axis(pose: np.ndarray, R: np.ndarray, least: int = 10) -> tuple[str, float, int] | None:
    """``(kind, share, n)`` when most of the ``n`` relative poses ``(T, N, 25, 3)`` with a nose and an
    ankle do not stand up in the world seen through their frame's camera ``R`` ``(T, 3, 3)``: the
    body's up direction (feet to nose, camera axes) taken to the world (``R^T``) points down
    (``kind`` "down": a y-up lifter) or lies within 30 degrees of the pitch plane ("sideways":
    world axes, or rotated); None when most stand up, or with fewer than ``least`` such poses."""
    with np.errstate(invalid="ignore"):
        r, l = pose[..., JOINT_INDEX["RAnkle"], :], pose[..., JOINT_INDEX["LAnkle"], :]
        feet = np.where(np.isfinite(r + l), 0.5 * (r + l), np.fmax(r, l))   # both ankles, or the one there is
        up = pose[..., JOINT_INDEX["Nose"], :] - feet                       # (T, N, 3) camera axes
        up_z = np.einsum("tj,tnj->tn", R[:, :, 2], up)                      # world z of R^T up
        norm = np.linalg.norm(up, axis=-1)
        seen = np.isfinite(up_z) & (norm > 0)
        n = int(seen.sum())
        if n < least:
            return None
        elev = up_z[seen] / norm[seen]                                      # sine of the elevation
    down, side = float((elev < -0.5).mean()), float((np.abs(elev) <= 0.5).mean())
    if down > 0.5:
        return "down", down, n
    if side > 0.5:
        return "sideways", side, n
    return None
