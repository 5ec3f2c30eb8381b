"""``SynthConfig``: every knob of the broadcast simulator, typed, documented and seeded.

Defaults reproduce the statistics of the real FIFA Skeletal Tracking Light clips
(``../shared/data/README.md``) and, on the test split, the paper's ray-ground root error.
Ranges are ``(low, high)`` tuples sampled uniformly unless a field says otherwise.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal, get_args

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, model_validator

from fieldsdk.core.data import MAX_FPS

#: the most frames one simulated clip may have: ~160 KB of memory per frame while a clip is simulated
#: (22 players and a referee), so this many need about 16 GB; simulate a longer match as several clips
MAX_FRAMES = 100_000
#: the image size the camera's pixel settings (focal lengths, principal point) are given for
REFERENCE_SIZE = (1920, 1080)


def _ordered(value: tuple[float, float]) -> tuple[float, float]:
    if value[0] > value[1]:
        raise ValueError(f"expected a range [low, high] with low <= high, got [{value[0]:g}, {value[1]:g}]")
    return value


def Range(**bounds: float):
    """A ``(low, high)`` range: finite ends within ``bounds`` (``gt``, ``ge``, ``le``), ``low <= high``."""
    end = Annotated[float, Field(allow_inf_nan=False, **bounds)]
    return Annotated[tuple[end, end], AfterValidator(_ordered)]


class _Cfg(BaseModel):
    # every number finite (no NaN, no infinity)
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class CameraConfig(_Cfg):
    """The main broadcast camera: behind one touchline, panning, tilting and zooming."""

    image_size: tuple[Annotated[int, Field(ge=16, le=16384)], Annotated[int, Field(ge=16, le=16384)]] = Field(
        (1920, 1080), description="(width, height) pixels; focal_px, focal_per_metre and the principal point, "
        "where not given, are 1920 x 1080's scaled to it")
    height_m: Range(gt=0, le=200) = Field((11.5, 19.5), description="camera centre height per rig")
    distance_m: Range(gt=0, le=1000) = Field((66.0, 89.0), description="|y| of the centre (metres from the long axis)")
    x_sd_m: float = Field(0.3, ge=0, le=100, description="sd of the centre's x (the halfway line is x = 0)")
    focal_px: Range(gt=0, le=1e6) = Field((2400.0, 7100.0), description="hard limits of the zoom")
    focal_per_metre: Range(gt=0, le=1e4) = Field(
        (49.0, 67.0), description="per-clip median focal / camera distance to the long axis, px per m (real: 40-63)")
    zoom_sd_log: float = Field(0.13, ge=0, le=5, description="sd of log focal within a clip")
    zoom_tau_s: float = Field(6.0, gt=0, le=1e4, description="time constant of the zoom process")
    zoom_distance_gain: float = Field(0.85, description="d log f / d log(distance to the play): the operator zooms in on far play")
    zoom_deadband_log: float = Field(0.05, ge=0, description="the operator re-zooms once the wanted log focal is this far off")
    zoom_rate_log: float = Field(0.14, gt=0, le=100, description="fastest zoom, log focal per second")
    kappa1: Range(ge=-10, le=10) = Field((0.30, 0.44), description="k1 = kappa1 (f / 4000)^2 clipped to 0.05-1 (real clips: 0.32-0.41)")
    kappa2: Range(ge=-10, le=10) = Field((0.3, 2.0), description="k2 = kappa2 (f / 4000)^2, clipped to -1.1-3.4")
    principal_x: Range(ge=0, le=16384) = Field((940.0, 1005.0))
    principal_y: Range(ge=0, le=16384) = Field((470.0, 540.0))
    follow_tau_s: float = Field(0.55, gt=0, le=1e4, description="operator lag: critically damped follow of the play")
    lead_s: float = Field(0.3, ge=0, le=60, description="the operator aims this far ahead of the ball's motion")
    jitter_deg: float = Field(0.01, ge=0, le=10, description="hand jitter of pan/tilt (sd, degrees, smoothed)")
    roll_sd_deg: float = Field(0.3, ge=0, le=45, description="per-rig roll of the camera (sd, degrees)")

    @model_validator(mode="after")
    def _follow_image_size(self) -> "CameraConfig":
        """The pixel settings are the 1920 x 1080 broadcast's: left unset, they follow another
        ``image_size`` (the same lenses and framing), so the principal point stays near the centre."""
        sx, sy = self.image_size[0] / REFERENCE_SIZE[0], self.image_size[1] / REFERENCE_SIZE[1]
        if (sx, sy) == (1.0, 1.0):
            return self
        unset = set(type(self).model_fields) - self.model_fields_set
        for name, scale in (("focal_px", sx), ("focal_per_metre", sx), ("principal_x", sx), ("principal_y", sy)):
            if name in unset:
                lo, hi = getattr(self, name)
                setattr(self, name, (lo * scale, hi * scale))
        return self


class PlayersConfig(_Cfg):
    """Who is on the pitch and how the match moves them (procedural match play)."""

    players: int = Field(22, ge=4, le=30, description="players on the pitch (two teams; 1 goalkeeper each)")
    referee: bool = Field(True, description="add the referee as a track")
    height_m: Range(gt=0.5, le=2.5) = Field((1.65, 1.95), description="stature limits (normal, mean 1.80, sd 0.065, clipped)")
    proportion_sd: float = Field(0.0, ge=0, le=0.2, description=(
        "sd of each player's own leg, arm and trunk lengths, relative to the anthropometric "
        "fractions of stature (three independent factors, clipped at 3 sd); 0: every player "
        "has the same proportions (the default; real players' limb-to-stature ratios vary by "
        "about 0.03)"))
    max_speed: Range(gt=0, le=15) = Field((7.6, 9.2), description="per-player top speed, m/s")
    accel: float = Field(4.0, gt=0, le=100, description="max acceleration, m/s^2")
    decel: float = Field(6.0, gt=0, le=100, description="max deceleration, m/s^2")
    possession_s: float = Field(2.2, gt=0, le=1e4, description="mean time on the ball before a pass")
    long_ball_prob: float = Field(0.18, ge=0, le=1, description="share of passes that are lofted")
    header_prob: float = Field(0.75, ge=0, le=1, description="a lofted ball ends in a heading duel")
    turnover_prob: float = Field(0.15, ge=0, le=1, description="a pass is intercepted")
    sprint_rate_per_min: float = Field(0.6, ge=0, le=1000, description="sprints (runs in behind, recovery runs) per outfield player-minute")
    jump_rate_per_min: float = Field(0.25, ge=0, le=1000, description="extra jumps (blocks, challenges) per player-minute")
    jump_height_m: Range(ge=0, le=2) = Field((0.15, 0.5), description="apex clearance of jumps and headers")
    kick_prob: float = Field(1.0, ge=0, le=1, description="a pass starts with a kick motion of the passer")


class MotionConfig(_Cfg):
    """Body motion: procedural gait model (no data files) or DeepMimic motion capture."""

    source: Literal["procedural", "mocap"] = "procedural"
    motions_dir: Path | None = Field(None, description="DeepMimic directory for source='mocap'")
    run_flight_m: tuple[Annotated[float, Field(ge=0, le=1)], Annotated[float, Field(ge=0, le=1)],
                        Annotated[float, Field(ge=0, le=1)]] = Field(
        (0.015, 0.03, 0.045), description="peak foot clearance of the running flight phase at 3.5, 6 and 9 m/s")
    jump_variety: float = Field(0.0, ge=0, le=1, description=(
        "procedural jumps: 0 = one pose program for every jump (crouch, tucked knees, pointed feet, arms "
        "swung up); up to 1 = each jump draws its own crouch length, knee tuck, one-leg bend, feet, "
        "arm swing (one arm or none, as in headers and blocks) and lean, so that a model trained on "
        "them cannot recognise a flight by one pose"))


class VisibilityConfig(_Cfg):
    """When a player counts as in view, and which joints are occluded."""

    min_inside: float = Field(0.6, ge=0, le=1, description="share of the box that must lie inside the image")
    min_track_frames: int = Field(25, ge=1, description="tracks seen in fewer frames (or a quarter of a shorter clip) are dropped")
    occlusion_drop: float = Field(0.7, ge=0, le=1, description="probability that a joint inside a nearer player's box is lost")
    box_top_margin: float = Field(0.065, description="box top above the highest joint (fraction of the joint extent)")
    box_side_margin: float = Field(0.06, description="box sides beyond the joints (fraction of the joint extent)")
    box_bottom_margin: float = Field(0.015, description="box bottom below the lowest joint (fraction)")


ObservationModel = Literal["families", "blind", "blind2"]
#: the simulator's observation models: its error families, or one of the two held-out ones
OBSERVATION_MODELS: tuple[str, ...] = get_args(ObservationModel)


class NoiseConfig(_Cfg):
    """Upstream errors modelled on a monocular body model (SAM 3D Body-like) and a detector.

    2D keypoints: sd ``kp_sigma_px + kp_sigma_rel * box_height`` (so the *relative* error
    grows as players get smaller), times a per-joint factor (feet, wrists worse), as an AR(1)
    process with time constant ``kp_tau_s`` plus a white share; outliers and missing
    episodes (feet most often). 3D relative pose: a per-track scale error with slow drift, a
    slowly varying orientation error about the root, and temporally correlated joint noise,
    larger along the camera's depth axis. Calibration noise (off by default) perturbs the
    *published* cameras only.
    """

    enabled: bool = Field(True, description="False: observations are the exact projections")
    kp_sigma_px: float = Field(0.8, ge=0, le=100, description="sd of the 2D keypoints, pixels")
    kp_sigma_rel: float = Field(0.029, ge=0, le=1, description="sd per pixel of box height")
    kp_foot_factor: float = Field(1.6, ge=0, le=100)
    kp_wrist_factor: float = Field(1.4, ge=0, le=100)
    kp_part_share: float = Field(0.85, ge=0, le=1, description="share of the correlated 2D variance common to a body part (a whole foot errs together)")
    kp_tau_s: float = Field(0.12, gt=0, le=1e4)
    kp_white_share: float = Field(0.35, ge=0, le=1, description="share of the 2D variance that is white")
    outlier_prob: float = Field(0.008, ge=0, le=1)
    foot_outlier_prob: float = Field(0.01, ge=0, le=1)
    outlier_scale_rel: float = Field(0.12, ge=0, le=10, description="sd of an outlier's offset, fraction of box height")
    missing_prob: float = Field(0.015, ge=0, le=1)
    foot_missing_prob: float = Field(0.05, ge=0, le=1)
    missing_mean_frames: float = Field(6.0, ge=1, le=1e6, description="mean length of a missing-joint episode")
    box_jitter_rel: float = Field(0.02, ge=0, le=1, description="sd of box edges, fraction of box height")
    box_tau_s: float = Field(0.15, gt=0, le=1e4)
    pose_scale_sd: float = Field(0.05, ge=0, le=1, description="per-track log scale error of the relative pose")
    pose_scale_drift_sd: float = Field(0.02, ge=0, le=1)
    pose_scale_tau_s: float = Field(3.0, gt=0, le=1e4)
    orient_sd_deg: tuple[Annotated[float, Field(ge=0, le=180)], Annotated[float, Field(ge=0, le=180)],
                         Annotated[float, Field(ge=0, le=180)]] = Field(
        (3.0, 6.0, 3.0), description="sd of the orientation error about camera x, y (vertical), z")
    orient_tau_s: float = Field(1.5, gt=0, le=1e4)
    joint_sd_m: float = Field(0.021, ge=0, le=1, description="per-joint 3D noise sd (x, y image axes)")
    joint_depth_factor: float = Field(1.5, ge=0, le=100, description="joint noise along the camera depth axis")
    joint_limb_factor: float = Field(1.4, ge=0, le=100, description="extra for wrists, ankles and feet")
    joint_tau_s: float = Field(0.2, gt=0, le=1e4)
    calib_focal_sd_rel: float = Field(0.0, ge=0, le=1, description="published focal error (relative sd)")
    calib_rot_sd_deg: float = Field(0.0, ge=0, le=45, description="published rotation error (sd per axis)")
    calib_pos_sd_m: float = Field(0.0, ge=0, le=100, description="published camera-centre error (sd per axis)")
    calib_tau_s: float = Field(2.0, gt=0, le=1e4)
    model: ObservationModel = Field("families", description=(
        "families: the error families below; blind: the held-out model of fieldsdk.synth.blind (written "
        "without reading the families; for test sets only, never for training), which replaces the 2D, 3D "
        "and box families, outliers and missing joints (only the calibration errors stay this config's); "
        "blind2: the second held-out model, fieldsdk.synth.blind2 (a bottom-up pipeline, written without "
        "reading the families or blind), the same way"))
    blind_id_switches: bool = Field(False, description=(
        "blind model: let tracks swap players at close encounters (off: the ground truth follows the track, "
        "so a swap would score the other player)"))
    family2d: Literal["independent", "heatmap", "drift", "randomise"] = Field(
        "independent", description="2D keypoint error family (fieldsdk.synth.families); randomise: one from pool2d per clip")
    family3d: Literal["orient-scale", "depth-scale", "bone-bias", "orientation", "randomise"] = Field(
        "orient-scale", description="relative 3D pose error family; randomise: one from pool3d per clip")
    box: Literal["tight", "padded", "broadcast", "randomise"] = Field(
        "tight", description="box convention; randomise: one from pool_box per clip")
    pool2d: list[Literal["independent", "heatmap", "drift"]] = Field(
        ["independent", "heatmap", "drift"], min_length=1, description="2D families that randomise draws from")
    pool3d: list[Literal["orient-scale", "depth-scale", "bone-bias", "orientation"]] = Field(
        ["orient-scale", "depth-scale", "bone-bias", "orientation"], min_length=1,
        description="3D families that randomise draws from")
    pool_box: list[Literal["tight", "padded", "broadcast"]] = Field(
        ["tight", "padded"], min_length=1, description="box conventions that randomise draws from")
    strength: Range(ge=0, le=100) = Field(
        (0.6, 1.6), description="randomise: per-clip factor on the drawn family's error magnitudes (uniform)")
    strength2d: Range(ge=0, le=100) | None = Field(None, description="randomise: the 2D family's range (unset: strength)")
    strength3d: Range(ge=0, le=100) | None = Field(None, description="randomise: the 3D family's range (unset: strength)")
    strength_box: Range(ge=0, le=100) | None = Field(None, description="randomise: the box's range (unset: strength)")
    bias2d_body_rel: float = Field(0.0, ge=0, le=1, description=(
        "augmentation (training data): sd of a per-track systematic 2D offset of every keypoint, fraction "
        "of box height, times a per-clip factor drawn uniformly in [0, 1]; 0: off"))
    bias2d_part_rel: float = Field(0.0, ge=0, le=1, description="augmentation: the same per track and body part")
    bias2d_ramp_rel: float = Field(0.0, ge=0, le=1, description=(
        "augmentation: sd of a per-track linear change of that offset over 10 s (fraction of box height)"))
    bias_box_rel: float = Field(0.0, ge=0, le=1, description=(
        "augmentation (training data): sd of a systematic offset of each box edge, fraction of box height: "
        "one per clip (the detector's convention: bottom and top edge each, the sides symmetric) plus half "
        "of it per track, times a per-clip factor drawn uniformly in [0, 1], independent of the box jitter; 0: off"))


class SynthConfig(_Cfg):
    """Everything ``generate_sequence`` needs besides the seed.

    Example::

        from fieldsdk.synth import SynthConfig, generate_sequence
        seq = generate_sequence(SynthConfig(frames=300), seed=0, name="clip")
    """

    frames: int = Field(1500, ge=2, le=MAX_FRAMES, description="frames per clip")
    fps: float = Field(50.0, gt=0, le=MAX_FPS)
    camera: CameraConfig = Field(default_factory=CameraConfig)
    players: PlayersConfig = Field(default_factory=PlayersConfig)
    motion: MotionConfig = Field(default_factory=MotionConfig)
    visibility: VisibilityConfig = Field(default_factory=VisibilityConfig)
    noise: NoiseConfig = Field(default_factory=NoiseConfig)
    cameras_dir: Path | None = Field(None, description="real FIFA camera files: keep centre, K and k; synthesise R after frame 0")
    camera_extend: Literal["reflect", "truncate"] = Field(
        "reflect", description="a real camera shorter than `frames`: play its zoom back and forth, or cut the clip")
    pitch_spacing_m: float = Field(1.0, gt=0, le=100, description="spacing of the generated pitch_points")
