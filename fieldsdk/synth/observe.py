"""World skeletons + cameras -> what an upstream detector, lifter and tracker report about them.

The second half of a simulated clip (:func:`fieldsdk.synth.scene.simulate` calls
:func:`observe` after it has made the play, the bodies and the camera path). It is its own
function so that any world motion can be seen through any cameras with the simulator's
observation models: ``fieldsdk adapt --method simulate --set motion=clips`` re-simulates a
user's clips from the pipeline's own estimate of their players
(:mod:`fieldsdk.training.resimulation`).

Random streams: ``rngs["visibility"]`` (occlusions) and ``rngs["noise"]`` (the observation
model), drawn in this order, as :func:`~fieldsdk.synth.scene.rng_streams` makes them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from fieldsdk.core.data import Cameras, Observations
from fieldsdk.core.joints import NUM_JOINTS, root_of
from fieldsdk.synth.blind import blind_observations
from fieldsdk.synth.blind2 import blind2_observations
from fieldsdk.synth.cameras import project_numpy
from fieldsdk.synth.config import NoiseConfig, VisibilityConfig
from fieldsdk.synth.families import apply_boxes, apply_keypoints, apply_pose, draw_families
from fieldsdk.synth.noise import calibration_noise
from fieldsdk.synth.processes import ar1, norm_ppf
from fieldsdk.synth.skeleton import HEAD_TOP


@dataclass
class Observed:
    """What :func:`observe` returns (tracks filtered to those seen long enough: ``idx``).

    Attributes:
        observations: the noisy observations, NaN where a player or joint is not seen.
        cameras: the published cameras (calibration noise applied when the model has it).
        idx: ``(N',)`` indices of the kept tracks in the input's player axis.
        joints: ``(T, N', 25, 3)`` the input world joints of the kept tracks.
        present: ``(T, N')`` player-frames in the image long enough to be reported.
        keypoints_clean, pose_clean, boxes_clean: the noise-free projections, root-relative poses
            in camera axes and boxes of the kept tracks; occluded ``(T, N', 25)``.
        families: the observation-model families used (``randomise`` resolved), None without noise.
    """

    observations: Observations
    cameras: Cameras
    idx: np.ndarray
    joints: np.ndarray
    present: np.ndarray
    keypoints_clean: np.ndarray
    pose_clean: np.ndarray
    boxes_clean: np.ndarray
    occluded: np.ndarray
    families: dict | None


def boxes_from_joints(uv: np.ndarray, cfg: VisibilityConfig) -> np.ndarray:
    """XYXY boxes ``(T, N, 4)`` around projected joints ``(T, N, 25, 2)`` with body margins."""
    lo, hi = uv.min(axis=2), uv.max(axis=2)
    ext = hi[..., 1] - lo[..., 1]
    # the head top is ~6 % of stature above the eyes and ears: scale by the joint extent
    top = lo[..., 1] - max(cfg.box_top_margin, HEAD_TOP) * ext
    return np.stack((lo[..., 0] - cfg.box_side_margin * ext, top, hi[..., 0] + cfg.box_side_margin * ext,
                     hi[..., 1] + cfg.box_bottom_margin * ext), -1)


def inside_fraction(boxes: np.ndarray, W: int, H: int) -> np.ndarray:
    """Share ``(T, N)`` of each box's area inside the ``W × H`` image (NaN boxes: NaN)."""
    w = boxes[..., 2] - boxes[..., 0]
    h = boxes[..., 3] - boxes[..., 1]
    iw = np.clip(np.minimum(boxes[..., 2], W) - np.maximum(boxes[..., 0], 0), 0, None)
    ih = np.clip(np.minimum(boxes[..., 3], H) - np.maximum(boxes[..., 1], 0), 0, None)
    return iw * ih / np.maximum(w * h, 1e-9)


def occlusions(uv: np.ndarray, boxes: np.ndarray, depth: np.ndarray, present: np.ndarray,
               prob: float, rng: np.random.Generator, fps: float, chunk: int = 256) -> np.ndarray:
    """Joints ``(T, N, 25)`` of a player that fall inside the box of a nearer visible player.

    Each such joint is lost with probability ``prob`` (a per-player, slowly varying draw,
    so an occlusion persists rather than flickering).
    """
    T, N = present.shape
    covered = np.zeros((T, N, NUM_JOINTS), dtype=bool)
    for s in range(0, T, chunk):
        sl = slice(s, min(s + chunk, T))
        u, v = uv[sl, :, None, :, 0], uv[sl, :, None, :, 1]                 # (t, i, 1, J)
        b = boxes[sl, None, :, None, :]                                       # (t, 1, j, 1, 4)
        inside = (u >= b[..., 0]) & (u <= b[..., 2]) & (v >= b[..., 1]) & (v <= b[..., 3])
        nearer = (depth[sl, None, :] < depth[sl, :, None]) & present[sl, None, :]   # (t, i, j)
        nearer &= ~np.eye(N, dtype=bool)[None]
        covered[sl] = (inside & nearer[..., None]).any(axis=2)
    # a unit-normal AR(1) per player-joint thresholded at quantile `prob`: persistent drops
    z = ar1(rng, (T, N, NUM_JOINTS), 0.3 * fps)
    lost = z < norm_ppf(np.clip(np.array(prob), 1e-9, 1 - 1e-9))
    return covered & lost


def observe(joints: np.ndarray, cameras: Cameras, visibility: VisibilityConfig, noise: NoiseConfig,
            fps: float, rngs: dict[str, np.random.Generator], *, seen: np.ndarray | None = None) -> Observed:
    """The observations of world joints ``(T, N, 25, 3)`` through ``cameras`` (the true ones).

    A player-frame is reported where its box lies at least ``visibility.min_inside`` in the
    image, every joint is in front of the camera and (if given) ``seen`` ``(T, N)`` holds; a
    track is kept if it is reported in at least ``visibility.min_track_frames`` frames (a
    quarter of a shorter clip). NaN joints make their player-frame unreported.
    """
    T, N0 = joints.shape[:2]
    K, R, t, dist = cameras.K, cameras.R, cameras.t, cameras.dist
    W, H = cameras.image_size
    with np.errstate(invalid="ignore"):
        uv, z = project_numpy(joints.reshape(T, N0 * NUM_JOINTS, 3), K, R, t, dist)
        uv, z = uv.reshape(T, N0, NUM_JOINTS, 2), z.reshape(T, N0, NUM_JOINTS)
        boxes = boxes_from_joints(uv, visibility)
        present = (inside_fraction(boxes, W, H) >= visibility.min_inside) & (z > 0.5).all(-1)
    if seen is not None:
        present &= seen
    keep = present.sum(0) >= min(visibility.min_track_frames, max(T // 4, 1))
    idx = np.nonzero(keep)[0]
    joints, uv, z, boxes, present = joints[:, idx], uv[:, idx], z[:, idx], boxes[:, idx], present[:, idx]
    # exact relative poses in the true camera's axes
    Xc = np.einsum("tij,tnkj->tnki", R, joints) + t[:, None, None, :]
    pose_clean = Xc - root_of(Xc)[..., None, :]
    depth = root_of(Xc)[..., 2]
    occluded = occlusions(uv, boxes, depth, present, visibility.occlusion_drop, rngs["visibility"], fps)
    nz = noise
    if nz.enabled:
        bh = np.where(present, boxes[..., 3] - boxes[..., 1], np.nan)
        if nz.model == "blind":
            families = {"model": "blind"}
            kp, missing, pose, obs_boxes = blind_observations(uv, boxes, pose_clean, present, fps, rngs["noise"],
                                                              id_switches=nz.blind_id_switches)
        elif nz.model == "blind2":
            families = {"model": "blind2"}
            kp, missing, pose, obs_boxes = blind2_observations(uv, boxes, pose_clean, present, fps, rngs["noise"])
        else:
            fam = draw_families(nz, rngs["noise"])
            families = asdict(fam)
            kp, missing = apply_keypoints(uv, bh, nz, fam, fps, rngs["noise"])
            pose = apply_pose(pose_clean, nz, fam, fps, rngs["noise"])
            obs_boxes = apply_boxes(boxes, nz, fam, fps, rngs["noise"])
        Kp, Rp, tp = calibration_noise(K, R, t, nz, fps, rngs["noise"])
    else:
        families = None
        kp, pose, obs_boxes = uv.copy(), pose_clean.copy(), boxes.copy()
        missing = np.zeros(uv.shape[:3], dtype=bool)
        Kp, Rp, tp = K, R, t
    obs_boxes = np.stack((np.clip(obs_boxes[..., 0], 0, W), np.clip(obs_boxes[..., 1], 0, H),
                          np.clip(obs_boxes[..., 2], 0, W), np.clip(obs_boxes[..., 3], 0, H)), -1)
    in_image = (kp[..., 0] >= 0) & (kp[..., 0] < W) & (kp[..., 1] >= 0) & (kp[..., 1] < H)
    valid = present[..., None] & ~missing & ~occluded & in_image
    nan = np.nan
    obs = Observations(
        boxes=np.where(present[..., None], obs_boxes, nan),
        keypoints_2d=np.where(valid[..., None], kp, nan),
        pose_3d=np.where(valid[..., None], pose, nan),
        joint_valid=valid)
    return Observed(observations=obs, cameras=Cameras(K=Kp, R=Rp, t=tp, dist=dist, image_size=(W, H)),
                    idx=idx, joints=joints, present=present, keypoints_clean=uv, pose_clean=pose_clean,
                    boxes_clean=boxes, occluded=occluded, families=families)
