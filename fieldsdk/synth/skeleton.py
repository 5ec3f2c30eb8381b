"""The simulator's body model: anthropometric BODY_25 skeletons and their forward kinematics.

Segment lengths are fractions of stature (Drillis & Contini / Winter's anthropometric
tables), so every bone of a player keeps one length for the whole clip whatever the pose.
Poses are joint angles, batched over any leading shape ``(*,)`` (usually ``(T, N)``):

* ``yaw`` heading in the world, ``lean`` trunk pitch forward, ``roll`` trunk roll to the right;
* per leg (index 0 right, 1 left): ``hip_flex`` (thigh forward), ``hip_abd`` (outward),
  ``knee`` flexion (>= 0), ``ankle`` (foot pitch up, dorsiflexion);
* per arm: ``sh_flex`` (forward), ``sh_abd`` (outward), ``elbow`` flexion (>= 0);
* ``head`` pitch (down is positive).

Body frame: x forward, y left, z up, origin at the hip midpoint (the BODY_25 root).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

# Fractions of stature H.
HIP_HEIGHT = 0.530       # hip joint centre above the sole when standing straight
HIP_HALF_WIDTH = 0.052
THIGH = 0.245
SHANK = 0.246
ANKLE_HEIGHT = 0.039     # ankle centre above the sole
HEEL_BACK = 0.040
TOE_FORWARD = 0.112
SMALL_TOE_FORWARD = 0.090
SMALL_TOE_OUT = 0.030
TRUNK = 0.288            # hip midpoint -> neck (C7 / shoulder level)
SHOULDER_HALF_WIDTH = 0.115
SHOULDER_DROP = 0.012
UPPER_ARM = 0.186
FOREARM = 0.146
# head points in the trunk frame, relative to the neck: (forward, left, up)
_HEAD = {
    0: (0.055, 0.0, 0.095),     # nose
    15: (0.045, -0.018, 0.112),  # right eye
    16: (0.045, 0.018, 0.112),   # left eye
    17: (-0.005, -0.042, 0.104),  # right ear
    18: (-0.005, 0.042, 0.104),   # left ear
}
#: Top of the head above the eyes (fraction of H), for boxes.
HEAD_TOP = 0.06


@dataclass
class Pose:
    """Joint angles (radians) batched over a leading shape ``S``; leg/arm arrays are ``(*S, 2)``."""

    yaw: np.ndarray
    lean: np.ndarray
    roll: np.ndarray
    head: np.ndarray
    hip_flex: np.ndarray
    hip_abd: np.ndarray
    knee: np.ndarray
    ankle: np.ndarray
    sh_flex: np.ndarray
    sh_abd: np.ndarray
    elbow: np.ndarray

    @classmethod
    def zeros(cls, shape: tuple[int, ...]) -> "Pose":
        kw = {}
        for f in fields(cls):
            kw[f.name] = np.zeros(shape + ((2,) if f.name in _LIMB_FIELDS else ()))
        return cls(**kw)


_LIMB_FIELDS = ("hip_flex", "hip_abd", "knee", "ankle", "sh_flex", "sh_abd", "elbow")


def _limb_dir(flex: np.ndarray, abd: np.ndarray, side: np.ndarray) -> np.ndarray:
    """Unit direction ``(*, 3)`` of a segment hanging down, flexed forward and abducted outward.

    ``side`` is -1 for right (outward = -y) and +1 for left.
    """
    ca = np.cos(abd)
    return np.stack((np.sin(flex) * ca, side * np.sin(abd), -np.cos(flex) * ca), -1)


def _rot_trunk(lean: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """Trunk rotation ``(*, 3, 3)``: pitch forward by ``lean`` (about y), then roll right (about x)."""
    cl, sl, cr, sr = np.cos(lean), np.sin(lean), np.cos(roll), np.sin(roll)
    z, o = np.zeros_like(lean), np.ones_like(lean)
    # pitch: rotation about +y that takes up (0,0,1) to (sin l, 0, cos l)
    Ry = np.stack((np.stack((cl, z, sl), -1), np.stack((z, o, z), -1), np.stack((-sl, z, cl), -1)), -2)
    # roll: rotation about +x that takes up (0,0,1) to (0, -sin r, cos r)
    Rx = np.stack((np.stack((o, z, z), -1), np.stack((z, cr, -sr), -1), np.stack((z, sr, cr), -1)), -2)
    return Rx @ Ry


def body_joints(pose: Pose, height: np.ndarray) -> np.ndarray:
    """BODY_25 joints ``(*S, 25, 3)`` in the body frame (root at the origin, not yet yawed).

    ``height`` (stature, metres) broadcasts against the pose shape ``S``.
    """
    H = np.broadcast_to(np.asarray(height, dtype=np.float64), pose.yaw.shape)[..., None]
    S = pose.yaw.shape
    J = np.zeros(S + (25, 3))
    side = np.array([-1.0, 1.0])
    # legs
    hip = np.zeros(S + (2, 3))
    hip[..., 1] = side * HIP_HALF_WIDTH * H
    d_thigh = _limb_dir(pose.hip_flex, pose.hip_abd, side)
    knee = hip + THIGH * H[..., None] * d_thigh
    shank_angle = pose.hip_flex - pose.knee
    d_shank = _limb_dir(shank_angle, pose.hip_abd, side)
    ankle = knee + SHANK * H[..., None] * d_shank
    phi = shank_angle + pose.ankle                       # foot pitch (0: flat when shank vertical)
    fwd = np.stack((np.cos(phi), np.zeros_like(phi), np.sin(phi)), -1)
    up = np.stack((-np.sin(phi), np.zeros_like(phi), np.cos(phi)), -1)
    lat = np.zeros(S + (2, 3))
    lat[..., 1] = side
    Hl = H[..., None]
    heel = ankle - Hl * (HEEL_BACK * fwd + ANKLE_HEIGHT * up)
    big = ankle + Hl * (TOE_FORWARD * fwd - ANKLE_HEIGHT * up)
    small = ankle + Hl * (SMALL_TOE_FORWARD * fwd - ANKLE_HEIGHT * up + SMALL_TOE_OUT * lat)
    for k, (h, kn, an, hl, bt, st) in enumerate(((9, 10, 11, 24, 22, 23), (12, 13, 14, 21, 19, 20))):
        J[..., h, :], J[..., kn, :], J[..., an, :] = hip[..., k, :], knee[..., k, :], ankle[..., k, :]
        J[..., hl, :], J[..., bt, :], J[..., st, :] = heel[..., k, :], big[..., k, :], small[..., k, :]
    # trunk, arms, head
    Rt = _rot_trunk(pose.lean, pose.roll)                 # (*S, 3, 3)
    neck = TRUNK * H * Rt[..., :, 2]
    J[..., 1, :] = neck
    sh_local = np.zeros(S + (2, 3))
    sh_local[..., 1] = side * SHOULDER_HALF_WIDTH * H
    sh_local[..., 2] = -SHOULDER_DROP * H
    shoulder = neck[..., None, :] + np.einsum("...ij,...kj->...ki", Rt, sh_local)
    d_up = np.einsum("...ij,...kj->...ki", Rt, _limb_dir(pose.sh_flex, pose.sh_abd, side))
    elbow = shoulder + UPPER_ARM * Hl * d_up
    d_lo = np.einsum("...ij,...kj->...ki", Rt, _limb_dir(pose.sh_flex + pose.elbow, pose.sh_abd, side))
    wrist = elbow + FOREARM * Hl * d_lo
    for k, (s, e, w) in enumerate(((2, 3, 4), (5, 6, 7))):
        J[..., s, :], J[..., e, :], J[..., w, :] = shoulder[..., k, :], elbow[..., k, :], wrist[..., k, :]
    Rh = Rt @ _rot_trunk(pose.head, np.zeros_like(pose.head))
    for j, off in _HEAD.items():
        J[..., j, :] = neck + H * np.einsum("...ij,j->...i", Rh, np.asarray(off))
    return J


def yaw_matrix(yaw: np.ndarray) -> np.ndarray:
    """Rotations ``(*, 3, 3)`` about world z by ``yaw`` (body x -> world heading)."""
    c, s = np.cos(yaw), np.sin(yaw)
    z, o = np.zeros_like(yaw), np.ones_like(yaw)
    return np.stack((np.stack((c, -s, z), -1), np.stack((s, c, z), -1), np.stack((z, z, o), -1)), -2)


def place_in_world(body: np.ndarray, yaw: np.ndarray, root_xy: np.ndarray,
                   clearance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Yaw the body-frame joints ``(*S, 25, 3)``, put them at ``root_xy`` ``(*S, 2)`` and on the pitch.

    The root height is chosen so the lowest joint sits exactly ``clearance`` ``(*S,)``
    (>= 0; 0 in stance) above the plane z = 0, so feet never penetrate the ground and the
    stance foot touches it. Returns world joints ``(*S, 25, 3)`` and the root height ``(*S,)``.
    """
    J = np.einsum("...ij,...kj->...ki", yaw_matrix(yaw), body)
    root_z = -J[..., 2].min(-1) + clearance
    J[..., 0] += root_xy[..., None, 0]
    J[..., 1] += root_xy[..., None, 1]
    J[..., 2] += root_z[..., None]
    return J, root_z
