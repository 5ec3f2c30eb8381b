"""One simulated broadcast clip: match play -> bodies -> camera -> observations with upstream errors.

:func:`simulate` returns a :class:`SynthClip` (the :class:`~fieldsdk.core.data.Sequence` plus
the exact, noise-free quantities the tests and the report need; the observations are made by
:func:`fieldsdk.synth.observe.observe`);
:func:`generate_sequence` returns just the sequence.

Seeding: one ``numpy.random.SeedSequence(seed)`` is split into independent streams for
the rig, the play, the bodies, the camera operator, the visibility and the noise (and,
with ``players.proportion_sd``, the players' own limb proportions), so changing the noise
settings leaves the motion and the cameras of a seed unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fieldsdk.core.data import Cameras, Sequence
from fieldsdk.core.errors import InputError
from fieldsdk.core.joints import foot_clearance, scale_bones
from fieldsdk.core.pitch import pitch_points
from fieldsdk.synth.cameras import (CameraRig, broadcast_cameras, extend_real_camera, first_view_aim, load_real_camera,
                      real_rig, sample_rig)
from fieldsdk.synth.config import SynthConfig
from fieldsdk.synth.motion import BodyMotion, procedural_motion
from fieldsdk.synth.observe import observe
from fieldsdk.synth.play import ROLE_GOALKEEPER, ROLE_REFEREE, PlayState, simulate_play
from fieldsdk.synth.skeleton import place_in_world
from fieldsdk.synth.mocap import mocap_motion

#: Appended streams leave the earlier ones as they were (SeedSequence children are keyed by index).
STREAMS = ("rig", "play", "body", "camera", "visibility", "noise", "proportions")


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


def _proportions(n: int, sd: float, rng: np.random.Generator) -> np.ndarray:
    """``(3, n)`` factors of each player's legs, arms and trunk (1 + normal, clipped at 3 sd)."""
    return 1.0 + np.clip(rng.normal(0.0, sd, (3, n)), -3 * sd, 3 * sd)


def _motion(cfg: SynthConfig, play: PlayState, heights: np.ndarray, rng: np.random.Generator,
            leg_scale: np.ndarray | None = None) -> BodyMotion:
    if cfg.motion.source == "mocap":
        if cfg.motion.motions_dir is None:
            raise InputError("motion source 'mocap' needs motions_dir (a DeepMimic directory)",
                             field="motion.motions_dir")
        return mocap_motion(play, heights, cfg.fps, cfg.motion, rng)
    return procedural_motion(play, heights, cfg.fps, cfg.motion, rng, leg_scale)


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
    sd = cfg.players.proportion_sd
    props = _proportions(N0, sd, rngs["proportions"]) if sd > 0 else None    # legs, arms, trunk
    motion = _motion(cfg, play, heights, rngs["body"], None if props is None else props[0])
    body = motion.body_joints(heights)
    if props is not None:               # the motion on the player's own segments
        body = scale_bones(body, *props)
    joints, _ = place_in_world(body, motion.headings(), play.pos, motion.clearance)   # (T, N, 25, 3)
    K, R, t, dist = broadcast_cameras(rig, play.ball, play.pos, fps, cfg.camera, rngs["camera"])
    W, H = cfg.camera.image_size
    true_cameras = Cameras(K=K, R=R, t=t, dist=dist, image_size=(W, H))
    seen = observe(joints, true_cameras, cfg.visibility, cfg.noise, fps, rngs)
    idx, joints = seen.idx, seen.joints
    heights = heights[idx]
    ids = _player_ids(play, idx)
    seq = Sequence(
        name=name, fps=fps,
        cameras=seen.cameras,
        observations=seen.observations,
        joints_world_gt=np.where(seen.present[..., None, None], joints, np.nan),
        pitch_points=pitch_points(cfg.pitch_spacing_m), player_ids=ids,
        source=f"fieldsdk.synth (simulated; seed {seed}; rig {rig.name})")
    sel = (slice(None), idx)
    return SynthClip(
        sequence=seq, keypoints_clean=seen.keypoints_clean, pose_clean=seen.pose_clean,
        boxes_clean=seen.boxes_clean, true_cameras=true_cameras,
        clearance=foot_clearance(joints), airborne=motion.airborne[sel],
        activity=motion.activity[sel], kicking=motion.kicking[sel], jumping=motion.jumping[sel],
        heights=heights, occluded=seen.occluded, rig=rig, ball=play.ball, families=seen.families)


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
