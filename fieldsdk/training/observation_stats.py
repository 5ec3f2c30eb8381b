"""Label-free statistics of a clip's observations: what its detector, lifter and boxes get wrong.

Every statistic reads only the observations (boxes, 2D keypoints, relative 3D poses), never
ground truth, so it can be computed on a user's unlabeled clips and on simulated ones alike;
:mod:`fieldsdk.training.simulated_adaptation` matches the simulator's observation model to a
user's clips by them. 2D quantities are in units of each track's median 2D body extent (head
to lowest foot, in pixels), so that they do not depend on the box convention; 3D ones in
metres or as ratios.

``sf`` is a structure function: the root mean square of the change of a series over a lag
of L frames, taken after removing each track's mean. White noise gives the same value at
every lag; slow (temporally correlated) error grows with the lag; true motion adds the same
in real and simulated clips. ``jitter`` is the root mean square second difference, which
smooth motion hardly moves: it measures frame-to-frame noise of the boxes alone.

Each statistic belongs to the kind of upstream output it mostly describes (:data:`GROUPS`).
"""

from __future__ import annotations

import warnings

import numpy as np

from fieldsdk.core.data import Sequence
from fieldsdk.core.joints import FOOT_JOINTS, HEAD_JOINTS, L_HIP, MID_HIP, R_HIP

LIMB_ENDS = (4, 7, 11, 14)
LEG_BONES = ((R_HIP, 10), (10, 11), (L_HIP, 13), (13, 14))
ARM_BONES = ((2, 3), (3, 4), (5, 6), (6, 7))
LAGS_2D = (1, 5, 25, 75)

#: the statistics of each kind of upstream output. Lags beyond a frame are read only on the 2D
#: keypoints' residual against the lifted pose (``kp_fit``), where the players' motion, seen by
#: both, cancels: a simulator's motion is never a user's, and longer-lag changes of the
#: keypoints themselves are mostly motion.
GROUPS: dict[str, tuple[str, ...]] = {
    "family2d": ("kp_feet_sf1", "kp_limbs_sf1", "kp_limbs_jitter", "kp_body_sf1")
    + tuple(f"kp_fit_sf{L}" for L in LAGS_2D),
    "family3d": ("p3_leg_torso", "p3_leg_torso_sd", "p3_arm_torso_sd", "p3_leg_cv", "p3_depth_ratio", "p3_fit",
                 "p3_sf1", "p3_jitter"),
    "box": ("box_foot_gap", "box_head_gap", "box_width", "box_height", "box_height_jitter", "box_bottom_jitter",
            "box_centre_jitter", "box_foot_gap_sf25"),
}
STATISTICS: tuple[str, ...] = tuple(k for g in GROUPS.values() for k in g)


def _sf(x: np.ndarray, lag: int) -> float:
    """Structure function of ``x`` ``(T, ...)`` at ``lag`` frames (each track's mean removed first)."""
    if len(x) <= lag:
        return float("nan")
    x = x - np.nanmean(x, 0, keepdims=True)
    d = x[lag:] - x[:-lag]
    return float(np.sqrt(np.nanmean(d ** 2)))


def _jitter(x: np.ndarray) -> float:
    """Root mean square second difference of ``x`` ``(T, ...)`` along frames."""
    if len(x) < 3:
        return float("nan")
    return float(np.sqrt(np.nanmean((x[2:] - 2 * x[1:-1] + x[:-2]) ** 2)))


def _norm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a - b, axis=-1)


def clip_statistics(seq: Sequence) -> dict[str, float]:
    """The statistics of one clip (:data:`STATISTICS`; NaN where the clip has too little to say)."""
    with warnings.catch_warnings(), np.errstate(invalid="ignore", divide="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        return _statistics(seq)


def _statistics(seq: Sequence) -> dict[str, float]:
    o = seq.observations
    b = np.asarray(o.boxes, dtype=float)
    kp = np.where(o.joint_valid[..., None], o.keypoints_2d, np.nan).astype(float)
    P = np.where(o.joint_valid[..., None], o.pose_3d, np.nan).astype(float)
    s: dict[str, float] = {}
    foot_v = np.nanmax(kp[..., list(FOOT_JOINTS), 1], -1)
    head_v = np.nanmin(kp[..., list(HEAD_JOINTS), 1], -1)
    ext = np.nanmedian(foot_v - head_v, 0)                       # (N,) each track's 2D body extent, px
    ext = np.where(ext > 1.0, ext, np.nan)[None]                 # (1, N)
    # --- 2D keypoints, in body extents ---
    hip = kp[..., MID_HIP, :]
    feet = (foot_v - hip[..., 1]) / ext
    limbs = (kp[..., list(LIMB_ENDS), :] - hip[..., None, :]) / ext[..., None, None]
    s["kp_feet_sf1"], s["kp_limbs_sf1"], s["kp_limbs_jitter"] = _sf(feet, 1), _sf(limbs, 1), _jitter(limbs)
    centre = np.stack((0.5 * (b[..., 0] + b[..., 2]), 0.5 * (b[..., 1] + b[..., 3])), -1)
    body = (np.nanmean(kp, -2) - centre) / ext[..., None]
    s["kp_body_sf1"] = _sf(body, 1)
    # --- boxes against the keypoints ---
    h, w = b[..., 3] - b[..., 1], b[..., 2] - b[..., 0]
    gap = (b[..., 3] - foot_v) / ext
    s["box_foot_gap"] = float(np.nanmedian(gap))
    s["box_head_gap"] = float(np.nanmedian((head_v - b[..., 1]) / ext))
    s["box_width"] = float(np.nanmedian((np.nanmax(kp[..., 0], -1) - np.nanmin(kp[..., 0], -1)) / w))
    s["box_height"] = float(np.nanmedian(h / ext))
    s["box_height_jitter"] = _jitter(np.log(np.where(h > 0, h, np.nan)))
    s["box_bottom_jitter"] = _jitter(b[..., 3] / ext)
    s["box_centre_jitter"] = _jitter(centre[..., 0] / ext)
    s["box_foot_gap_sf25"] = _sf(gap, 25)
    # --- relative 3D pose ---
    leg = sum(_norm(P[..., i, :], P[..., j, :]) for i, j in LEG_BONES) / 2
    arm = sum(_norm(P[..., i, :], P[..., j, :]) for i, j in ARM_BONES) / 2
    torso = _norm(P[..., 1, :], P[..., MID_HIP, :])
    t_leg, t_arm, t_torso = (np.nanmedian(x, 0) for x in (leg, arm, torso))
    s["p3_leg_torso"] = float(np.nanmedian(t_leg / t_torso))
    s["p3_leg_torso_sd"] = float(np.nanstd(np.log(t_leg / t_torso)))
    s["p3_arm_torso_sd"] = float(np.nanstd(np.log(t_arm / t_torso)))
    s["p3_leg_cv"] = float(np.nanmedian(np.nanstd(leg, 0) / t_leg))
    s["p3_depth_ratio"] = float(np.nanmedian(np.nanstd(P[..., 2], -1) / np.nanstd(P[..., 0], -1)))
    ends = P[..., list(LIMB_ENDS), :]
    s["p3_sf1"], s["p3_jitter"] = _sf(ends, 1), _jitter(ends)
    # 2D against 3D: the residual of a weak-perspective fit (scale only) of the pose's x, y to the keypoints
    q = kp - hip[..., None, :]
    X = P[..., :2] - P[..., MID_HIP, None, :2]
    scale = np.nansum(q * X, (-1, -2)) / np.nansum(X * X, (-1, -2))
    r = (q - scale[..., None, None] * X) / ext[..., None, None]                 # (T, N, 25, 2) body extents
    s["p3_fit"] = float(np.nanmedian(np.sqrt(np.nanmean(r ** 2, (-1, -2)))))
    for L in LAGS_2D:
        s[f"kp_fit_sf{L}"] = _sf(r, L)
    return s


def observation_statistics(seqs: list[Sequence]) -> dict[str, float]:
    """The statistics of several clips: each one's mean over the clips (weighted by player-frames)."""
    return statistics_with_errors(seqs)[0]


def statistics_with_errors(seqs: list[Sequence]) -> tuple[dict[str, float], dict[str, float]]:
    """The clips' statistics (weighted mean over clips) and their standard errors (from the spread
    between clips; NaN with a single clip)."""
    if not seqs:
        raise ValueError("observation_statistics needs at least one clip")
    rows = [clip_statistics(s) for s in seqs]
    wts = np.array([max(int(np.asarray(s.observations.present).sum()), 1) for s in seqs], dtype=float)
    mean, err = {}, {}
    for k in STATISTICS:
        v = np.array([r[k] for r in rows])
        ok = np.isfinite(v)
        if not ok.any():
            mean[k] = err[k] = float("nan")
            continue
        m = float(np.average(v[ok], weights=wts[ok]))
        mean[k] = m
        n = int(ok.sum())
        err[k] = float(np.sqrt(np.average((v[ok] - m) ** 2, weights=wts[ok]) / (n - 1))) if n > 1 else float("nan")
    return mean, err
