"""The mirror image of a clip: the pitch reflected across its halfway line, the camera with it.

Reflecting the world ``x -> -x`` (the pitch is symmetric about its halfway line) and the
camera's own ``x`` axis with it gives another physically valid broadcast scene: the same
camera height and side of the pitch, the image flipped left-right about the principal
point (``u -> 2 c_x - u``; the radial distortion is symmetric), and every left joint a right
one. A refiner that has learned the problem rather than one handedness of it should give
the mirrored answer on the mirrored clip; averaging the two answers (mirror test-time
augmentation, :meth:`fieldsdk.refiners.model.RefinerModel.refine` ``mirror=True``) cancels
the part of its error that is not symmetric.

With ``S = diag(-1, 1, 1)`` in both frames: ``X' = S X``, ``X_cam' = S X_cam``, so
``R' = S R S``, ``t' = S t``; ``K`` and the distortion are unchanged. Mirroring twice is the
identity (tested).
"""

from __future__ import annotations

import numpy as np

from fieldsdk.core.data import Cameras, Observations, Sequence

#: BODY_25 joint of the mirror image: left and right swapped (shoulders, elbows, wrists, hips,
#: knees, ankles, eyes, ears, toes, heels); nose, neck and mid-hip stay.
MIRROR_JOINTS = np.array([0, 1, 5, 6, 7, 2, 3, 4, 8, 12, 13, 14, 9, 10, 11, 16, 15, 18, 17,
                          22, 23, 24, 19, 20, 21])
#: ``x -> -x``: the reflection, as a factor on ``(..., 3)`` points of either frame
FLIP_X = np.array([-1.0, 1.0, 1.0])


def mirror_points(points: np.ndarray) -> np.ndarray:
    """``(*, 3)`` points (world or camera axes) of the mirror image: ``x -> -x``."""
    return np.asarray(points) * FLIP_X


def mirror_cameras(cameras: Cameras) -> Cameras:
    """The cameras of the mirror image: ``R' = S R S``, ``t' = S t``, ``K`` and distortion unchanged."""
    S = np.diag(FLIP_X)
    return Cameras(K=cameras.K, R=S @ cameras.R @ S, t=cameras.t * FLIP_X, dist=cameras.dist,
                   image_size=cameras.image_size)


def mirror_observations(observations: Observations, cx: np.ndarray) -> Observations:
    """Observations of the mirror image; ``cx`` ``(T,)`` each frame's principal point ``u``.

    Keypoints ``u -> 2 cx - u`` with left and right swapped, the relative pose ``x -> -x``
    (swapped), boxes ``[2 cx - u2, v1, 2 cx - u1, v2]``; validity flags swapped, the
    per-player-frame invalid codes kept. Built without re-validation (``model_construct``):
    the input was checked, and a mirrored box may reach past the image where the principal
    point is off-centre, which must not make it invalid here when it was not there.
    """
    o = observations
    c2 = 2.0 * np.asarray(cx, dtype=np.float64)
    kp = o.keypoints_2d[:, :, MIRROR_JOINTS].copy()
    kp[..., 0] = c2[:, None, None] - kp[..., 0]
    pose = o.pose_3d[:, :, MIRROR_JOINTS] * FLIP_X
    boxes = o.boxes.copy()
    boxes[..., 0] = c2[:, None] - o.boxes[..., 2]
    boxes[..., 2] = c2[:, None] - o.boxes[..., 0]
    return Observations.model_construct(boxes=boxes, keypoints_2d=kp, pose_3d=pose,
                                        joint_valid=o.joint_valid[:, :, MIRROR_JOINTS], invalid=o.invalid.copy())


def mirror_sequence(seq: Sequence) -> Sequence:
    """The whole clip mirrored (cameras, observations, pitch points, ground truth); not re-validated."""
    gt = None if seq.joints_world_gt is None else mirror_points(seq.joints_world_gt[:, :, MIRROR_JOINTS])
    pitch = None if seq.pitch_points is None else mirror_points(seq.pitch_points)
    return Sequence.model_construct(
        name=seq.name, fps=seq.fps, cameras=mirror_cameras(seq.cameras),
        observations=mirror_observations(seq.observations, seq.cameras.K[:, 0, 2]),
        joints_world_gt=gt, pitch_points=pitch, player_ids=seq.player_ids, source=seq.source)


__all__ = ["MIRROR_JOINTS", "FLIP_X", "mirror_points", "mirror_cameras", "mirror_observations",
           "mirror_sequence"]
