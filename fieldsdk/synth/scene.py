"""One simulated broadcast clip: match play -> bodies -> camera -> observations with upstream errors.

:func:`simulate` returns a :class:`SynthClip` (the :class:`~fieldsdk.core.data.Sequence` plus
the exact, noise-free quantities the tests and the report need);
:func:`generate_sequence` returns just the sequence.

Seeding: one ``numpy.random.SeedSequence(seed)`` is split into independent streams for
the rig, the play, the bodies, the camera operator, the visibility and the noise, so
changing the noise settings leaves the motion and the cameras of a seed unchanged.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from fieldsdk.core.data import Cameras, Observations, Sequence
from fieldsdk.core.errors import InputError
from fieldsdk.core.joints import NUM_JOINTS, foot_clearance, root_of
from fieldsdk.core.pitch import pitch_points
from fieldsdk.synth.blind import blind_observations
from fieldsdk.synth.blind2 import blind2_observations
from fieldsdk.synth.cameras import (CameraRig, broadcast_cameras, extend_real_camera, first_view_aim, load_real_camera,
                      project_numpy, real_rig, sample_rig)
from fieldsdk.synth.config import SynthConfig
from fieldsdk.synth.motion import BodyMotion, procedural_motion
from fieldsdk.synth.families import apply_boxes, apply_keypoints, apply_pose, draw_families
from fieldsdk.synth.noise import calibration_noise
from fieldsdk.synth.play import ROLE_GOALKEEPER, ROLE_REFEREE, PlayState, simulate_play
from fieldsdk.synth.processes import ar1, norm_ppf
from fieldsdk.synth.skeleton import HEAD_TOP, place_in_world
from fieldsdk.synth.mocap import mocap_motion

STREAMS = ("rig", "play", "body", "camera", "visibility", "noise")


@dataclass
class SynthClip:
    """A simulated clip and its exact internals (tracks already filtered to those seen).

    Attributes:
        sequence: what a user gets (noisy observations, published cameras, ground truth).
        keypoints_clean: ``(T, N, 25, 2)`` exact projections of the ground truth (true cameras).
        pose_clean: ``(T, N, 25, 3)`` exact root-relative poses in camera axes.
        boxes_clean: ``(T, N, 4)`` noise-free boxes (before clipping to the image).
        true_cameras: the cameras the images were made with (published ones may be perturbed).
        clearance: ``(T, N)`` height of the lowest joint above the pitch; airborne ``(T, N)`` bool.
        activity, kicking, jumping: ``(T, N)`` labels of the motion; heights ``(N,)`` statures.
        occluded: ``(T, N, 25)`` joints hidden by a nearer player; rig: the stadium camera.
    """

    sequence: Sequence
    keypoints_clean: np.ndarray
    pose_clean: np.ndarray
    boxes_clean: np.ndarray
    true_cameras: Cameras
    clearance: np.ndarray
    airborne: np.ndarray
    activity: np.ndarray
    kicking: np.ndarray
    jumping: np.ndarray
    heights: np.ndarray
    occluded: np.ndarray
    rig: CameraRig
    ball: np.ndarray
    #: the observation-model families the clip used (``randomise`` resolved), None without noise
    families: dict | None = None


def rng_streams(seed: int) -> dict[str, np.random.Generator]:
    """Independent generators for each part of the simulation, from one integer seed."""
    children = np.random.SeedSequence(int(seed)).spawn(len(STREAMS))
    return {name: np.random.default_rng(s) for name, s in zip(STREAMS, children)}


def list_real_cameras(cameras_dir: Path) -> list[Path]:
    files = sorted(Path(cameras_dir).glob("*.npz"))
    if not files:
        raise InputError("no camera files (*.npz) found; expected real FIFA cameras/{seq}.npz",
                         file=str(cameras_dir))
    return files


def _statures(n: int, lo: float, hi: float, rng: np.random.Generator) -> np.ndarray:
    return np.clip(rng.normal(1.80, 0.065, n), lo, hi)


def _boxes_from_joints(uv: np.ndarray, cfg) -> np.ndarray:
    """XYXY boxes ``(T, N, 4)`` around projected joints ``(T, N, 25, 2)`` with body margins."""
    lo, hi = uv.min(axis=2), uv.max(axis=2)
    ext = hi[..., 1] - lo[..., 1]
    # the head top is ~6 % of stature above the eyes and ears: scale by the joint extent
    top = lo[..., 1] - max(cfg.box_top_margin, HEAD_TOP) * ext
    return np.stack((lo[..., 0] - cfg.box_side_margin * ext, top, hi[..., 0] + cfg.box_side_margin * ext,
                     hi[..., 1] + cfg.box_bottom_margin * ext), -1)


def _inside_fraction(boxes: np.ndarray, W: int, H: int) -> np.ndarray:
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


def _motion(cfg: SynthConfig, play: PlayState, heights: np.ndarray, rng: np.random.Generator) -> BodyMotion:
    if cfg.motion.source == "mocap":
        if cfg.motion.motions_dir is None:
            raise InputError("motion source 'mocap' needs motions_dir (a DeepMimic directory)",
                             field="motion.motions_dir")
        return mocap_motion(play, heights, cfg.fps, cfg.motion, rng)
    return procedural_motion(play, heights, cfg.fps, cfg.motion, rng)


def simulate(config: SynthConfig | None = None, seed: int = 0, name: str = "synth",
             rig: CameraRig | None = None) -> SynthClip:
    """Simulate one clip (see the module docstring). ``rig`` defaults to one drawn from the seed
    (or, with ``config.cameras_dir``, a real camera file picked by the seed)."""
    cfg = config or SynthConfig()
    rngs = rng_streams(seed)
    fps, T = cfg.fps, cfg.frames
    if rig is None:
        if cfg.cameras_dir is not None:
            files = list_real_cameras(cfg.cameras_dir)
            path = files[int(rngs["rig"].integers(len(files)))]
            rig = real_rig(load_real_camera(path), name=path.stem)
        else:
            rig = sample_rig(cfg.camera, rngs["rig"], name=f"rig-{seed}")
    if rig.real is not None:
        cam, T = extend_real_camera(rig.real, T, cfg.camera_extend)
        rig = CameraRig(rig.name, rig.center, rig.principal, rig.kappa1, rig.kappa2, rig.roll, real=cam)
    # with a real camera the play starts where its first view looks
    start = None if rig.real is None else first_view_aim(rig.real)
    play = simulate_play(cfg.players, T, fps, rngs["play"], ball_start=start)
    N0 = len(play.team)
    heights = _statures(N0, *cfg.players.height_m, rngs["body"])
    motion = _motion(cfg, play, heights, rngs["body"])
    body = motion.body_joints(heights)
    joints, _ = place_in_world(body, motion.headings(), play.pos, motion.clearance)   # (T, N, 25, 3)
    K, R, t, dist = broadcast_cameras(rig, play.ball, play.pos, fps, cfg.camera, rngs["camera"])
    W, H = cfg.camera.image_size
    uv, z = project_numpy(joints.reshape(T, N0 * NUM_JOINTS, 3), K, R, t, dist)
    uv, z = uv.reshape(T, N0, NUM_JOINTS, 2), z.reshape(T, N0, NUM_JOINTS)
    boxes = _boxes_from_joints(uv, cfg.visibility)
    present = (_inside_fraction(boxes, W, H) >= cfg.visibility.min_inside) & (z > 0.5).all(-1)
    keep = present.sum(0) >= min(cfg.visibility.min_track_frames, max(T // 4, 1))
    idx = np.nonzero(keep)[0]
    joints, uv, z, boxes, present = joints[:, idx], uv[:, idx], z[:, idx], boxes[:, idx], present[:, idx]
    heights = heights[idx]
    # exact relative poses in the true camera's axes
    Xc = np.einsum("tij,tnkj->tnki", R, joints) + t[:, None, None, :]
    pose_clean = Xc - root_of(Xc)[..., None, :]
    depth = root_of(Xc)[..., 2]
    occluded = occlusions(uv, boxes, depth, present, cfg.visibility.occlusion_drop, rngs["visibility"], fps)
    nz = cfg.noise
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
    ids = _player_ids(play, idx)
    seq = Sequence(
        name=name, fps=fps,
        cameras=Cameras(K=Kp, R=Rp, t=tp, dist=dist, image_size=(W, H)),
        observations=obs,
        joints_world_gt=np.where(present[..., None, None], joints, nan),
        pitch_points=pitch_points(cfg.pitch_spacing_m), player_ids=ids,
        source=f"fieldsdk.synth (simulated; seed {seed}; rig {rig.name})")
    sel = (slice(None), idx)
    return SynthClip(
        sequence=seq, keypoints_clean=uv, pose_clean=pose_clean, boxes_clean=boxes,
        true_cameras=Cameras(K=K, R=R, t=t, dist=dist, image_size=(W, H)),
        clearance=foot_clearance(joints), airborne=motion.airborne[sel],
        activity=motion.activity[sel], kicking=motion.kicking[sel], jumping=motion.jumping[sel],
        heights=heights, occluded=occluded, rig=rig, ball=play.ball, families=families)


def _player_ids(play: PlayState, idx: np.ndarray) -> list[str]:
    ids, count = [], {0: 0, 1: 0}
    for p in range(len(play.team)):
        if play.role[p] == ROLE_REFEREE:
            ids.append("REF")
            continue
        tm = int(play.team[p])
        count[tm] += 1
        ids.append(f"{'AB'[tm]}{count[tm]:02d}{'GK' if play.role[p] == ROLE_GOALKEEPER else ''}")
    return [ids[i] for i in idx]


def generate_sequence(config: SynthConfig | None = None, seed: int = 0, name: str = "synth",
                      rig: CameraRig | None = None) -> Sequence:
    """A simulated :class:`~fieldsdk.core.data.Sequence` with ``joints_world_gt``, per-frame R, t and pitch points."""
    return simulate(config, seed, name, rig).sequence
