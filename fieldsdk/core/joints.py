"""The OpenPose BODY_25 joint convention used everywhere in fieldsdk.

The root is the hip midpoint ``(RHip + LHip) / 2`` (BODY_25 indices 9 and 12), which is
also where the MidHip joint (8) sits. Relative 3D poses are always re-centred on it.
"""

from __future__ import annotations

import numpy as np

NUM_JOINTS = 25

BODY25_NAMES: tuple[str, ...] = (
    "Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist",
    "MidHip", "RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye",
    "REar", "LEar", "LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel",
)
JOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(BODY25_NAMES)}

R_HIP, L_HIP, MID_HIP = 9, 12, 8
ROOT_PAIR: tuple[int, int] = (R_HIP, L_HIP)

#: Lower-limb keypoints that may touch the ground: ankles, heels, toes.
FOOT_JOINTS: tuple[int, ...] = (11, 14, 19, 20, 21, 22, 23, 24)
#: Head keypoints: nose, eyes, ears.
HEAD_JOINTS: tuple[int, ...] = (0, 15, 16, 17, 18)

#: The FIFA Skeletal Tracking Light challenge's 15-joint subset of BODY_25.
FIFA15_INDICES: tuple[int, ...] = (0, 2, 5, 3, 6, 4, 7, 9, 12, 10, 13, 11, 14, 22, 19)

#: Kinematic tree as (child, parent) pairs; every joint but MidHip has one parent.
BONES: tuple[tuple[int, int], ...] = (
    (1, 8), (0, 1), (15, 0), (16, 0), (17, 15), (18, 16),
    (2, 1), (3, 2), (4, 3), (5, 1), (6, 5), (7, 6),
    (9, 8), (10, 9), (11, 10), (24, 11), (22, 11), (23, 22),
    (12, 8), (13, 12), (14, 13), (21, 14), (19, 14), (20, 19),
)
#: The bones of the legs below the hips (thighs, shanks, feet) and of the arms (upper arms,
#: forearms); every other bone of :data:`BONES` is the trunk's (hips, shoulders, neck, head).
LEG_BONES = frozenset({(10, 9), (11, 10), (24, 11), (22, 11), (23, 22), (13, 12), (14, 13), (21, 14),
                       (19, 14), (20, 19)})
ARM_BONES = frozenset({(3, 2), (4, 3), (6, 5), (7, 6)})


def scale_bones(joints: np.ndarray, legs: np.ndarray, arms: np.ndarray, trunk: np.ndarray) -> np.ndarray:
    """Joints ``(*, N, 25, 3)`` with each track's leg, arm and trunk bones scaled, directions kept.

    ``legs``, ``arms``, ``trunk``: ``(N,)`` factors (1: unchanged). The skeleton is rebuilt from
    MidHip outwards along :data:`BONES`, so a scaled bone moves every joint below it; the hip
    midpoint stays where it was.
    """
    legs, arms, trunk = (np.asarray(v, dtype=np.float64) for v in (legs, arms, trunk))
    out = joints.copy()
    for c, p in BONES:
        f = legs if (c, p) in LEG_BONES else arms if (c, p) in ARM_BONES else trunk
        out[..., c, :] = out[..., p, :] + f[:, None] * (joints[..., c, :] - joints[..., p, :])
    return out


def root_of(joints: np.ndarray) -> np.ndarray:
    """Hip midpoint of ``joints`` with shape ``(*, 25, D)`` -> ``(*, D)``."""
    return 0.5 * (joints[..., R_HIP, :] + joints[..., L_HIP, :])


#: a player-frame is airborne when its lowest true foot joint is higher than this (metres)
AIRBORNE_M = 0.20


def foot_clearance(joints_world: np.ndarray) -> np.ndarray:
    """Height above the pitch of the lowest foot joint of world joints ``(*, 25, 3)`` -> ``(*)``."""
    return joints_world[..., list(FOOT_JOINTS), 2].min(-1)


def recentre_on_root(joints: np.ndarray) -> np.ndarray:
    """Return ``joints`` ``(*, 25, 3)`` translated so the hip midpoint is the origin."""
    return joints - root_of(joints)[..., None, :]
