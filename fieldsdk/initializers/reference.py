"""A slow per-player-frame reference of ray-ground in plain Python (``math`` only).

It exists to cross-check the vectorised :func:`~fieldsdk.initializers.ray_ground.ray_ground_sequence`
(tests) and to give the throughput benchmark its baseline; do not use it for work.
"""

from __future__ import annotations

import math

import numpy as np

from fieldsdk.core import geometry as geo
from fieldsdk.core.data import Sequence
from fieldsdk.core.joints import FOOT_JOINTS
from fieldsdk.core.validity import Invalid
from fieldsdk.initializers.common import with_observation_codes
from fieldsdk.stages import RootEstimate

__all__ = ["ray_ground_loop"]


def _radial_model(k1: float, k2: float) -> tuple[float, float, float]:
    """A frame's distortion ``k1, k2`` as what :func:`_undistort_radius_scalar` needs of it (once per frame).

    ``fold`` (:func:`fieldsdk.core.geometry.distortion_fold_radius`, ``inf`` if never), the
    largest invertible ``rd`` (the model at the fold; ``inf`` if never) and ``m``, a lower
    bound of ``rd / r`` that brackets the root where there is no fold.
    """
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
        return fold, fold * (1 + k1 * s + k2 * s * s), 1.0
    return fold, math.inf, (1 - k1 * k1 / (4 * k2) if (k1 < 0 and k2 > 0) else 1.0)


def _undistort_radius_scalar(rd: float, k1: float, k2: float, model: tuple[float, float, float],
                             iters: int = 60) -> float | None:
    """Scalar twin of :func:`fieldsdk.core.geometry.undistort_normalized` on the radius (None: no preimage).

    ``model``: the frame's :func:`_radial_model`.
    """
    fold, rd_max, m = model
    if math.isfinite(fold):
        if rd > rd_max:
            return None
        hi = fold
    else:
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
    Like the vectorised form it works out each frame's camera quantities once (the camera
    centre, the distortion's fold) and returns the same estimate: roots, codes (with the
    observation's own first), the ground hit ``ground_cam`` and the ``foot_joint`` used
    (``FOOT_JOINTS[0]`` where none was found).
    """
    o, c = seq.observations, seq.cameras
    T, N = o.shape
    kp, jv, pose, present = o.keypoints_2d, o.joint_valid, o.pose_3d, o.present
    root = np.full((T, N, 3), np.nan)
    ground = np.full((T, N, 3), np.nan)
    joint = np.full((T, N), FOOT_JOINTS[0], dtype=np.int64)
    code = np.zeros((T, N), dtype=np.uint8)
    for t in range(T):
        (fx, _, cx), (_, fy, cy), _ = c.K[t].tolist()
        k1, k2 = c.dist[t].tolist()
        model = _radial_model(k1, k2)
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
            if best < 0:              # flagged feet that hold NaN/inf are NON_FINITE, as in the torch form
                code[t, n] = Invalid.NON_FINITE if any(jv[t, n, j] for j in FOOT_JOINTS) else Invalid.NO_FOOT
                continue
            joint[t, n] = best
            u, v = kp[t, n, best].tolist()
            xd, yd = (u - cx) / fx, (v - cy) / fy
            rd = math.hypot(xd, yd)
            r = _undistort_radius_scalar(rd, k1, k2, model)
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
            if not lam > 0 or lam * math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2) < geo.MIN_GROUND_DISTANCE_M:
                code[t, n] = Invalid.BEHIND_CAMERA
                continue
            if lam * math.hypot(d[0], d[1]) > geo.MAX_GROUND_DISTANCE_M:      # a grazing ray
                code[t, n] = Invalid.RAY_PARALLEL
                continue
            off = pose[t, n, best].tolist()
            if not all(math.isfinite(x) for x in off):
                code[t, n] = Invalid.NON_FINITE
                continue
            q = (lam * ray[0], lam * ray[1], lam * ray[2])
            root[t, n] = (q[0] - off[0], q[1] - off[1], q[2] - off[2])
            ground[t, n] = q
    return RootEstimate(root, with_observation_codes(seq, code), {"ground_cam": ground, "foot_joint": joint})
