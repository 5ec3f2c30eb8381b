"""Procedural body motion: gait, turning, kicks and jumps as joint angles (no data files).

The gait is a phase oscillator per player whose stride frequency, duty factor and joint
amplitudes follow the running speed (tables below, from sports-biomechanics norms:
cadence ~110 steps/min walking to ~4.5 steps/s sprinting; each foot on the ground ~62 % of
the cycle walking, 22 % sprinting; swing knee flexion ~60 deg to ~115 deg). The hip angles
are solved so that the stance foot does not slide (:func:`gait`), which also sets the hip
range. Running has a flight phase between one
foot's toe-off and the other's strike. Kicks (backswing, strike, follow-through) and jumps
(crouch, ballistic flight with both feet off the ground, landing) are episodes blended
over the gait; blending joint *angles* keeps every bone length constant.

Everything is vectorised over ``(T, N)``; the only loop over frames is the turn-rate
limited heading filter, vectorised over players.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fieldsdk.synth.config import MotionConfig
from fieldsdk.synth.play import ROLE_REFEREE, PlayState
from fieldsdk.synth import skeleton as sk
from fieldsdk.synth.skeleton import Pose, body_joints

G = 9.81
#: speed knots (m/s) of the gait tables
V_KNOTS = np.array([0.0, 0.4, 1.5, 3.5, 6.0, 9.0])
STRIDE_HZ = np.array([0.0, 0.6, 0.92, 1.38, 1.55, 2.2])      # leg cycles per second
HIP_BIAS = np.array([0.0, 0.0, 0.04, 0.12, 0.20, 0.28])       # forward bias of the thigh
KNEE_SWING = np.array([0.05, 0.25, 1.0, 1.45, 1.8, 2.0])      # peak swing knee flexion
KNEE_STANCE = np.array([0.05, 0.08, 0.2, 0.45, 0.5, 0.5])     # stance knee flexion (loading)
LEAN = np.array([0.02, 0.03, 0.05, 0.10, 0.15, 0.24])
ARM_AMP = np.array([0.0, 0.05, 0.3, 0.5, 0.7, 0.9])
ELBOW = np.array([0.15, 0.2, 0.35, 1.3, 1.5, 1.6])
DUTY = np.array([0.65, 0.65, 0.62, 0.40, 0.30, 0.22])         # stance share of a cycle per foot
#: activity labels by speed
ACTIVITY_NAMES = ("stand", "walk", "jog", "run", "sprint")
ACTIVITY_EDGES = np.array([0.5, 2.0, 4.0, 6.5])


@dataclass
class BodyMotion:
    """Joint angles ``pose`` over ``(T, N)`` (or body-frame joints ``body`` and ``yaw``), plus
    what the motion is doing.

    Attributes:
        clearance: ``(T, N)`` height of the lowest joint above the pitch (0 in stance).
        airborne: ``(T, N)`` bool, both feet off the ground (jump or running flight).
        activity: ``(T, N)`` int index into ACTIVITY_NAMES; kicking ``(T, N)``, jumping ``(T, N)`` bool.
    """

    pose: Pose | None
    clearance: np.ndarray
    airborne: np.ndarray
    activity: np.ndarray
    kicking: np.ndarray
    jumping: np.ndarray
    yaw: np.ndarray | None = None
    body: np.ndarray | None = None

    def body_joints(self, heights: np.ndarray) -> np.ndarray:
        """Body-frame joints ``(T, N, 25, 3)`` (from the joint angles, or given directly by mocap)."""
        return self.body if self.body is not None else body_joints(self.pose, heights[None, :])

    def headings(self) -> np.ndarray:
        return self.yaw if self.yaw is not None else self.pose.yaw


def headings(play: PlayState, fps: float, max_rate: float = 7.0) -> np.ndarray:
    """Body yaw ``(T, N)``: along the velocity when moving, towards the ball when slow; turn rate limited."""
    vel, pos, ball = play.vel, play.pos, play.ball
    T, N = vel.shape[:2]
    speed = np.linalg.norm(vel, axis=-1)
    to_ball = ball[:, None, :] - pos
    want_move = np.arctan2(vel[..., 1], vel[..., 0])
    want_ball = np.arctan2(to_ball[..., 1], to_ball[..., 0])
    w = np.clip((speed - 0.3) / 0.5, 0, 1)
    # blend on the circle
    want = np.arctan2(w * np.sin(want_move) + (1 - w) * np.sin(want_ball),
                      w * np.cos(want_move) + (1 - w) * np.cos(want_ball))
    yaw = np.empty((T, N))
    y = want[0].copy()
    step = max_rate / fps
    for f in range(T):
        d = (want[f] - y + np.pi) % (2 * np.pi) - np.pi
        y = y + np.clip(d, -step, step)
        yaw[f] = y
    return yaw


def duty_factor(speed: np.ndarray) -> np.ndarray:
    """Share of a gait cycle each foot is on the ground: ~0.62 walking (double support), 0.22 sprinting."""
    return np.interp(speed, V_KNOTS, DUTY)


def _foot_pitch(us: np.ndarray, sw: np.ndarray, stance: np.ndarray, push: np.ndarray,
                fl: np.ndarray | float = 0.0) -> np.ndarray:
    """Foot pitch (up positive): heel strike, flat foot, heel rise to toe-off, toes up in the swing.

    ``fl`` in [0, 1] (0 walking, 1 sprinting): the heel rises from earlier in the stance (60 % to 25 %)
    and more evenly, so the short stances of a sprint (5 frames at 50 fps) do not pitch the foot by
    most of its push in the frame of toe-off (a hip rise of 11 cm in one frame)."""
    u0 = 0.6 - 0.35 * fl
    st = 0.2 * np.clip(1 - us / 0.15, 0, 1) - 0.6 * push * np.clip((us - u0) / (1 - u0), 0, 1) ** (2 - fl)
    swing = -0.6 * push * (1 - sw) ** 2 + 0.2 * sw ** 2
    return np.where(stance, st, swing)


def _pivot_offset(phi: np.ndarray, H: np.ndarray) -> np.ndarray:
    """Ankle reach minus contact reach that keeps the heel (phi > 0) or the toe (phi < 0) still."""
    heel = H * (sk.HEEL_BACK * (np.cos(phi) - 1) - sk.ANKLE_HEIGHT * np.sin(phi))
    toe = H * (sk.TOE_FORWARD * (1 - np.cos(phi)) - sk.ANKLE_HEIGHT * np.sin(phi))
    return np.where(phi > 0, heel, toe)


def gait(speed: np.ndarray, hz: np.ndarray, phase: np.ndarray, heights: np.ndarray,
         interp: dict[str, np.ndarray], dt: float) -> dict[str, np.ndarray]:
    """Leg angles ``(T, N, 2)`` (right, left) of a no-slip gait.

    Each leg's cycle starts at foot strike: during stance (a ``duty_factor`` share of the
    cycle) the contact point (heel at strike, the flat foot, the toe in the heel rise) moves
    back relative to the hip by exactly the distance travelled since foot strike, so it
    stays put on the pitch even while the player speeds up or brakes;
    the swing brings the ankle forward along a C1 cubic (Hermite) path. The hip angle
    solves the two-segment leg (thigh, shank with the knee bent) for the ankle's reach;
    knees bend in stance (loading) and, more, in the swing; the foot pitches from heel
    strike to toe-off. Returns hip, knee, ankle angles, the reach in [-1, 1] ("reach").
    """
    cyc = phase[..., None] / (2 * np.pi) + np.array([0.0, 0.5])                 # (T, N, 2)
    u = np.mod(cyc, 1.0)
    beta = duty_factor(speed)[..., None]
    f = np.maximum(hz, 1e-3)[..., None]
    v = speed[..., None]
    H = heights[None, :, None] * np.ones_like(u)
    X = np.minimum(v * beta / (2 * f), 0.35 * H)              # half the distance covered in stance
    stance = u < beta
    us = np.clip(u / beta, 0, 1)                              # stance progress
    sw = np.clip((u - beta) / (1 - beta), 0, 1)               # swing progress
    push = np.clip(speed / 3.0, 0, 1)[..., None] * np.ones_like(u)
    fl = np.clip(np.maximum(0.5 - beta, 0) / 0.28, 0, 1) * np.ones_like(u)   # 0 walking, 1 sprinting
    phi = _foot_pitch(us, sw, stance, push, fl)
    # ankle reach: the contact point moves back at the speed; the swing joins the ends smoothly
    # in stance the contact point moves back by exactly the distance the body has travelled
    # since foot strike (so it stays put even while the player speeds up or brakes)
    T = len(u)
    t_idx = np.arange(T)[:, None, None] * np.ones(u.shape, dtype=int)
    strike = np.ones(u.shape, dtype=bool)
    strike[1:] = np.floor(cyc[1:]) > np.floor(cyc[:-1])
    toe_off = np.zeros(u.shape, dtype=bool)
    toe_off[1:] = (u[1:] >= beta[1:]) & ((u[:-1] < beta[:-1]) | strike[1:])
    last_strike = np.maximum.accumulate(np.where(strike, t_idx, 0), axis=0)
    last_toe = np.maximum.accumulate(np.where(toe_off, t_idx, 0), axis=0)
    D = np.cumsum(speed * dt, axis=0)[..., None] * np.ones(u.shape)          # distance travelled
    x_contact = (np.take_along_axis(X, last_strike, axis=0)
                 - (D - np.take_along_axis(D, last_strike, axis=0)))
    p_end = np.take_along_axis(x_contact, np.maximum(last_toe - 1, 0), axis=0) + _pivot_offset(
        _foot_pitch(np.ones_like(us), sw, np.ones_like(stance), push, fl), H)
    p_start = X + _pivot_offset(_foot_pitch(np.zeros_like(us), sw, np.ones_like(stance), push, fl), H)
    m = -v * (1 - beta) / f                                   # swing tangents: the stance velocity
    h00, h10 = 2 * sw**3 - 3 * sw**2 + 1, sw**3 - 2 * sw**2 + sw
    h01, h11 = -2 * sw**3 + 3 * sw**2, sw**3 - sw**2
    # the swing stays between its ends (the Hermite path overshot them by a quarter at low duty
    # factors, and with the swing knee bent the leg was thrown to the 72 deg limit of the arcsin)
    xs = np.clip(h00 * p_end + h10 * m + h01 * p_start + h11 * m, np.minimum(p_end, p_start),
                 np.maximum(p_end, p_start))
    # running: the stance window sits a fifth of its half length behind the hip, where the toe-off's
    # heel rise lengthens the leg, so the hip is about as high at foot strike as at toe-off
    behind = 0.2 * np.clip((speed[..., None] - 2.0) / 2.0, 0, 1) * X
    x = np.where(stance, x_contact + _pivot_offset(phi, H), xs) - behind
    # the swing knee bends between the running flights, not in them: in a flight the lowest foot is the
    # one just off or about to strike (both knees were bent ~80 deg there, the hip fell with the feet)
    e = np.maximum(0.5 - beta, 0) / (1 - beta)               # flight share of the swing at each end
    bump_st = np.sin(np.pi * us) * stance
    bump_sw = np.sin(np.pi * np.clip((sw - e) / np.maximum(1 - 2 * e, 1e-3), 0, 1)) * ~stance
    knee = 0.05 + interp["kstance"][..., None] * bump_st + interp["kswing"][..., None] * bump_sw
    # two-segment leg: THIGH sin(t) + SHANK sin(t - knee) = x  ->  t = d + asin(x / R)
    a, b = sk.THIGH * H, sk.SHANK * H
    ck, sk_ = a + b * np.cos(knee), b * np.sin(knee)
    R = np.hypot(ck, sk_)
    hip = np.arctan2(sk_, ck) + np.arcsin(np.clip(x / R, -0.95, 0.95))
    hip = hip + 2 * interp["bias"][..., None] * bump_sw * (1 - np.cos(np.pi * sw)) / 2
    ankle = phi - (hip - knee)                                # foot pitch = shank angle + ankle
    reach = np.clip(x / np.maximum(X, 1e-6), -1.2, 1.2) * (X > 1e-4)
    return {"hip": hip, "knee": knee, "ankle": ankle, "reach": reach, "stance": stance,
            "swing_bump": bump_sw}


def running_flight(speed: np.ndarray, phase: np.ndarray, cfg: MotionConfig) -> np.ndarray:
    """Clearance ``(T, N)`` of the running flight: both feet off the ground between one foot's
    toe-off and the other's strike (when the duty factor is below 0.5), peaking at
    ``cfg.run_flight_m`` at 3.5 / 6 / 9 m/s."""
    knots = np.array([0.0, 2.6, 3.5, 6.0, 9.0])
    h_flight = np.interp(speed, knots, np.concatenate(([0.0, 0.0], cfg.run_flight_m)))
    beta = duty_factor(speed)
    q = np.maximum(0.5 - beta, 0.0)                            # flight share of each half cycle
    u = np.mod(phase / (2 * np.pi), 0.5)
    x = np.clip((u - beta) / np.maximum(q, 1e-6), 0, 1) * (q > 1e-3)
    return h_flight * 4 * x * (1 - x)


def _episode_weight(u: np.ndarray, ramp: float = 0.15) -> np.ndarray:
    """Blend weight in [0, 1] over an episode's progress ``u`` in [0, 1] (raised-cosine ramps)."""
    w = np.clip(np.minimum(u, 1 - u) / ramp, 0, 1)
    return 0.5 - 0.5 * np.cos(np.pi * w)


def _episode_frames(length: float) -> int:
    """Whole frames of an episode ``length`` frames long (its progress ``u`` runs over them)."""
    return max(int(length), 2)


def _episode_spans(T: int, events, length_fn):
    """``(index, event, start, player, length, frames)`` of each event ``(start_frame, player, ...)``
    whose episode reaches into ``[0, T)`` (``frames``: the part inside).

    An episode that overlaps an earlier one of the same player is left out whole: painting only its
    frames after the earlier episode would start it in its middle (a jump's tail began in mid-air,
    the hip rising tens of centimetres in one frame)."""
    busy: dict[int, list[tuple[int, int]]] = {}
    for i, ev in enumerate(events):
        f0, p = int(ev[0]), int(ev[1])
        n = _episode_frames(length_fn(ev))
        f1 = min(f0 + n, T)
        if f1 > max(f0, 0):
            if any(a < f0 + n and f0 < b for a, b in busy.get(p, ())):
                continue
            busy.setdefault(p, []).append((f0, f0 + n))
            yield i, ev, f0, p, n, np.arange(max(f0, 0), f1)


def _paint(T: int, N: int, events, length_fn) -> tuple[np.ndarray, np.ndarray, list]:
    """Progress ``u`` ``(T, N)`` (NaN outside episodes) for events ``(start_frame, player, ...)``."""
    u = np.full((T, N), np.nan)
    extra = np.zeros((T, N))
    for _, ev, f0, p, n, fs in _episode_spans(T, events, length_fn):
        free = np.isnan(u[fs, p])
        u[fs[free], p] = (fs[free] - f0) / (n - 1)
        extra[fs[free], p] = ev[2] if len(ev) > 2 else 0.0
    return u, extra, events


#: a jump's pose program with ``jump_variety = 0`` (the values every jump then shares)
JUMP_STYLE_DEFAULTS = {"crouch": 1.0, "tuck": 0.35, "one_leg": 0.0, "side": 0.0, "feet": -0.55, "arms": 2.2,
                       "one_arm": 0.0, "arm_side": 0.0, "lean": 0.0}


def _jump_styles(jumps: list[tuple[int, int, float]], variety: float) -> dict[str, np.ndarray]:
    """Per-jump pose parameters ``(n,)`` each: the fixed program at ``variety = 0``, spread around it
    as ``variety`` grows to 1. Drawn from a generator seeded by the jumps themselves, not from the
    clip's stream, so every frame outside the jumps is the same whatever the variety."""
    n = len(jumps)
    out = {k: np.full(n, v) for k, v in JUMP_STYLE_DEFAULTS.items()}
    if variety <= 0 or n == 0:
        return out
    r = np.random.default_rng([int(f) % 2 ** 31 for f, _, _ in jumps] + [int(p) for _, p, _ in jumps])
    v = variety
    out["crouch"] = 1.0 + v * r.uniform(-0.6, 0.4, n)                  # 0.1-0.35 s
    out["tuck"] = 0.35 + v * r.uniform(-0.35, 0.65, n)                 # straight legs to a deep tuck
    out["one_leg"] = v * r.uniform(0.0, 0.8, n) * (r.random(n) < 0.5)
    out["side"] = r.random(n)
    out["feet"] = -0.55 + v * r.uniform(-0.2, 0.7, n)                  # pointed to flat
    out["arms"] = 2.2 * (1.0 + v * r.uniform(-0.95, 0.2, n))           # arms swung up to hanging
    out["one_arm"] = (r.random(n) < 0.4 * v).astype(float)
    out["arm_side"] = r.random(n)
    out["lean"] = v * r.uniform(-0.2, 0.3, n)
    return out


def _paint_values(T: int, N: int, events, length_fn, values: np.ndarray, fill: float) -> np.ndarray:
    """``(T, N)``: each event's value over the frames :func:`_paint` gives it (first event wins), ``fill`` elsewhere."""
    out = np.full((T, N), fill, dtype=np.float64)
    taken = np.zeros((T, N), dtype=bool)
    for i, _, _, p, _, fs in _episode_spans(T, events, length_fn):
        free = ~taken[fs, p]
        out[fs[free], p] = values[i]
        taken[fs[free], p] = True
    return out


def _episode_lengths(T: int, N: int, events, length_fn) -> np.ndarray:
    """``(T, N)``: the whole frames of the episode each frame is painted with (:func:`_episode_frames`,
    over which its progress ``u`` runs), 2 elsewhere."""
    return _paint_values(T, N, events, length_fn, np.array([_episode_frames(length_fn(e)) for e in events]), 2.0)


# Kick keyframes over progress u (contact at u = 0.5): kicking leg hip flexion and knee.
_KICK_U = np.array([0.0, 0.2, 0.38, 0.5, 0.62, 0.8, 1.0])
_KICK_HIP = np.array([0.1, -0.15, -0.55, 0.35, 1.05, 0.5, 0.1])
_KICK_KNEE = np.array([0.3, 0.6, 1.55, 0.35, 0.15, 0.45, 0.3])


def procedural_motion(play: PlayState, heights: np.ndarray, fps: float, cfg: MotionConfig,
                      rng: np.random.Generator, leg_scale: np.ndarray | None = None) -> BodyMotion:
    """Joint angles for every player-frame of ``play``.

    ``leg_scale`` ``(N,)``: each player's leg length over the anthropometric one, when the legs
    are scaled afterwards (:func:`fieldsdk.core.joints.scale_bones`); the gait then solves the
    hip angles for those legs, so the stance foot still stays put.
    """
    T, N = play.vel.shape[:2]
    dt = 1.0 / fps
    speed = np.linalg.norm(play.vel, axis=-1)
    yaw = headings(play, fps)
    # gait phase: integrate the stride frequency (taller players take slightly longer strides)
    hz = np.interp(speed, V_KNOTS, STRIDE_HZ) * (1.80 / heights)[None, :] ** 0.5
    phase = 2 * np.pi * np.cumsum(hz * dt, axis=0) + rng.uniform(0, 2 * np.pi, N)
    interp = {name: np.interp(speed, V_KNOTS, tab) for name, tab in (
        ("bias", HIP_BIAS), ("kswing", KNEE_SWING), ("kstance", KNEE_STANCE),
        ("lean", LEAN), ("arm", ARM_AMP), ("elbow", ELBOW))}
    pose = Pose.zeros((T, N))
    pose.yaw = yaw
    g = gait(speed, hz, phase, heights if leg_scale is None else heights * leg_scale, interp, dt)
    pose.hip_flex, pose.knee, pose.ankle = g["hip"], g["knee"], g["ankle"]
    pose.hip_abd = 0.04 + 0.03 * g["swing_bump"]              # constant in stance: no sideways slip
    # arms swing against the legs: right arm back while the right foot is ahead
    pose.sh_flex = -interp["arm"][..., None] * g["reach"] + 0.05
    pose.elbow = interp["elbow"][..., None] + 0.2 * interp["arm"][..., None] * g["reach"]
    pose.sh_abd = np.full((T, N, 2), 0.12)
    accel = np.gradient(speed, dt, axis=0)
    pose.lean = interp["lean"] + np.clip(0.03 * accel, -0.1, 0.15)
    yaw_rate = np.gradient(np.unwrap(yaw, axis=0), dt, axis=0)
    pose.roll = np.clip(-np.arctan(speed * yaw_rate / G) * 0.6, -0.35, 0.35)
    pose.head = 0.12 + 0.05 * np.sin(2 * phase)
    clearance = running_flight(speed, phase, cfg)
    # kicks: 0.7 s episodes with contact in the middle, mostly with the right foot
    kick_len = int(0.7 * fps)
    kev = [(f - kick_len // 2, p, float(rng.random() < 0.25)) for f, p in play.kicks]
    ku, kside, _ = _paint(T, N, kev, lambda ev: kick_len)
    kicking = np.isfinite(ku)
    if kicking.any():
        u = np.nan_to_num(ku)
        w = np.where(kicking, _episode_weight(u, 0.2), 0.0)
        kh, kk = np.interp(u, _KICK_U, _KICK_HIP), np.interp(u, _KICK_U, _KICK_KNEE)
        left = kside > 0.5                                            # the kicking leg index
        kick_leg = np.stack((~left, left), -1)
        hip_t = np.where(kick_leg, kh[..., None], 0.12)
        knee_t = np.where(kick_leg, kk[..., None], 0.35)
        ww = w[..., None]
        pose.hip_flex = (1 - ww) * pose.hip_flex + ww * hip_t
        pose.knee = (1 - ww) * pose.knee + ww * knee_t
        pose.ankle = (1 - ww) * pose.ankle + ww * np.where(kick_leg, -0.5, 0.05)
        pose.sh_abd = (1 - ww) * pose.sh_abd + ww * 0.6
        pose.lean = (1 - w) * pose.lean + w * (0.05 + 0.15 * np.sin(np.pi * u))
        clearance = clearance * (1 - w)
    # jumps: crouch 0.25 s, ballistic flight, landing 0.25 s (each its own with cfg.jump_variety)
    style = _jump_styles(play.jumps, cfg.jump_variety)
    crouch_of = 0.25 * fps * style["crouch"]                          # per jump

    def jump_len(ev):
        return 2 * ev[3] + 2 * np.sqrt(2 * ev[2] / G) * fps

    jev = [(f - int(c), p, a, c) for (f, p, a), c in zip(play.jumps, crouch_of)]
    ju, apex, _ = _paint(T, N, jev, jump_len)
    jumping = np.isfinite(ju)
    if jumping.any():
        sty = {k: _paint_values(T, N, jev, jump_len, v, JUMP_STYLE_DEFAULTS[k]) for k, v in style.items()}
        crouch = sty["crouch"] * 0.25 * fps
        u = np.nan_to_num(ju)
        tof = 2 * np.sqrt(2 * np.maximum(apex, 1e-3) / G) * fps
        # frames into the episode: u runs over the episode's whole frames (its length rounded down),
        # so scale by that length, not the exact one, or the flight runs fast and falls at g > 9.81
        frames = _episode_lengths(T, N, jev, jump_len)
        tf = u * (frames - 1)
        fly = (tf >= crouch) & (tf <= crouch + tof) & jumping
        s = np.clip((tf - crouch) / np.maximum(tof, 1e-6), 0, 1)      # flight progress
        ballistic = np.where(fly, 4 * apex * s * (1 - s), 0.0)
        # knee bend: down into the crouch, up again to the flight's tuck at take-off (and back after
        # the landing), continuous, so the body does not change shape between two frames at take-off
        # or landing (it did: straight from the deepest crouch to the tuck, the hip 25 cm up in a frame)
        x = np.where(tf < crouch, tf / crouch, np.where(fly, 0.5, 1 - (tf - crouch - tof) / crouch))
        x = np.clip(x, 0.0, 1.0)                                      # 0 standing, 0.5 deepest, 1 in the air
        dip = np.sin(np.pi * x) ** 2
        bend = np.where(x < 0.5, dip, np.where(fly, sty["tuck"], sty["tuck"] + (1 - sty["tuck"]) * dip))
        air = np.where(fly, 1.0, np.where(x > 0.5, 1 - dip, 0.0))     # the flight pose blended in
        bend = np.where(jumping, bend, 0.0)
        w = np.where(jumping, _episode_weight(u, 0.12), 0.0)
        ww = w[..., None]
        # one leg bent further in flight (a one-footed take-off), the side drawn per jump
        side = np.stack((sty["side"] < 0.5, sty["side"] >= 0.5), axis=-1)
        leg = bend[..., None] + np.where(side, (air * sty["one_leg"])[..., None], 0.0)
        pose.knee = (1 - ww) * pose.knee + ww * (0.15 + 1.1 * leg)
        pose.hip_flex = (1 - ww) * pose.hip_flex + ww * (0.05 + 0.7 * leg)
        pose.ankle = (1 - ww) * pose.ankle + ww * (air * sty["feet"] + (1 - air) * 0.25 * bend)[..., None]
        arms = np.where(fly, sty["arms"] * np.sin(np.pi * s) + 0.3, 0.4 - 0.6 * bend)
        # one arm only (the other hanging) for some styles
        one_arm = np.stack((sty["arm_side"] < 0.5, sty["arm_side"] >= 0.5), axis=-1) & (sty["one_arm"] > 0.5)[..., None]
        arm_pose = np.where(one_arm & fly[..., None], 0.3, arms[..., None])
        pose.sh_flex = (1 - ww) * pose.sh_flex + ww * arm_pose
        pose.elbow = (1 - ww) * pose.elbow + ww * 0.6
        pose.lean = (1 - w) * pose.lean + w * (0.45 * bend + 0.05 + sty["lean"])
        pose.head = (1 - w) * pose.head + w * np.where(fly, 0.35 * np.sin(np.pi * s) ** 4, 0.1)
        clearance = np.where(jumping, (1 - w) * clearance + ballistic, clearance)
    # the referee neither kicks nor jumps
    ref = play.role == ROLE_REFEREE
    kicking[:, ref], jumping[:, ref] = False, False
    activity = np.digitize(speed, ACTIVITY_EDGES)
    airborne = clearance > 1e-9
    return BodyMotion(pose=pose, clearance=clearance, airborne=airborne, activity=activity,
                      kicking=kicking, jumping=jumping, yaw=yaw)
