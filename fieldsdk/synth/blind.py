"""Held-out observation model: box, 2D keypoint and 3D lifter errors, written blind.

HELD-OUT. This module was written without reading the simulator's own observation-noise
families (``fieldsdk/synth/families.py``, ``noise.py``, ``processes.py``, ``config.py``,
``scene.py``) or the documents and benchmarks derived from them; its mechanisms and constants
come from general knowledge of real broadcast pipelines (YOLO-like box detectors with a
ByteTrack-like tracker, top-down HRNet/ViTPose-like 2D detectors, VideoPose3D/MotionBERT-like
lifters). It exists only to test whether learned models generalise to an error model they
were not designed around. NEVER train, tune, select checkpoints or choose hyper-parameters
on data it produces, or it stops being held out.

Shapes: ``T`` frames, ``N`` tracks, ``J = 25`` BODY_25 joints. All noise is drawn from the
``rng`` passed in, so the output is a deterministic function of the inputs and its state.
"""

from __future__ import annotations

import numpy as np

from fieldsdk.core.joints import BONES, NUM_JOINTS, root_of

IMAGE_W, IMAGE_H = 1920.0, 1080.0  # broadcast frame; keypoints outside it are not reported

# --- box detector and tracker ---------------------------------------------------------------
BOX_PAD_W = (0.07, 0.02)    # detector convention: extra width (mean, per-clip sd), loose training labels
BOX_PAD_H = (0.035, 0.015)  # extra height, split over top and bottom
BOX_DROP = (0.012, 0.006)   # box bottom sits below the feet (fraction of h): shadows, label margins
BOX_TRACK_SD = 0.012        # per-track spread of the convention (kit contrast, typical posture)
BOX_JIT_C = (0.012, 0.008)  # centre jitter sd (x, y) as fraction of h: NMS / anchor regression noise
BOX_JIT_LOG = (0.035, 0.02)  # log-width, log-height jitter sd: limbs included or cut from frame to frame
BOX_JIT_PX = 0.6            # absolute jitter floor in px: stride-8 feature grid on small players
BOX_JIT_TAU = 0.03          # s: jitter is almost white, appearance persists ~1-2 frames
TRACK_TAU = 0.03            # s: Kalman update blends prediction and detection -> ~1.5 frame lag
MISS_RATE = (0.06, 4.0)     # /s onsets of detector misses: isolated (x(1 + min(H_REF/h, 2))), extra if occluded
MISS_DUR = (0.04, 0.40)     # s: length of a miss; the tracker coasts the box, no pose is run
COAST_DAMP = 0.7            # fraction of the last velocity the coasting Kalman keeps
SWAP_IOU, SWAP_P, SWAP_DUR = 0.35, 0.08, (0.5, 2.5)  # ID switch: chance per close encounter, until re-ID
# --- top-down 2D keypoint detector ----------------------------------------------------------
KP_BASE, KP_SMALL, KP_H_REF = 0.011, 0.02, 60.0  # sd/h = BASE + SMALL*sqrt(min(H_REF/h, 2)): low-res crops
JOINT_SCALE = np.array([  # per-joint difficulty: face easy, hips ambiguous, wrists and feet hard
    0.8, 0.9, 0.9, 1.15, 1.5, 0.9, 1.15, 1.5, 1.1, 1.25, 1.1, 1.4, 1.25, 1.1, 1.4,
    0.7, 0.7, 0.9, 0.9, 1.9, 2.1, 1.8, 1.9, 2.1, 1.8])
KP_SLOW_FRAC, KP_SLOW_TAU = 0.6, 0.25  # variance share and time constant of appearance-driven error
KP_BURST_SD, KP_BURST_TAU = 0.45, 0.5  # log-sd of "hard frame" bursts (blur, odd pose): heavy tails
T_EXPOSURE, BLUR_FRAC = 0.008, 0.3     # s shutter; heatmap peak lands anywhere along the motion streak
CROP_SCALE, HEATMAP_BINS = 1.25, 256   # crop = 1.25 x box; 64-row heatmap at quarter-cell resolution
CROP_FOLLOW, CROP_SCALE_FOLLOW = 0.2, 0.3  # keypoints partly follow a shifted / rescaled crop
LR_PAIRS = ((2, 5), (3, 6), (4, 7), (9, 12), (10, 13), (11, 14), (15, 16), (17, 18), (22, 19),
            (23, 20), (24, 21))
LEG_PAIRS, ARM_PAIRS = (4, 5, 8, 9, 10), (1, 2)  # indices into LR_PAIRS (knees..feet; elbows, wrists)
LR_RATE = (0.05, 0.03, 0.01)  # /s onsets of left/right confusion: legs, arms, whole body (back view)
LR_CROSS_GAIN, LR_CROSS_D = 8.0, 0.06  # leg-swap hazard x(1+GAIN) as ankles cross (distance / h)
LR_DUR = (0.06, 0.5)          # s
MISS_BASE = np.where(JOINT_SCALE >= 1.8, 0.06, np.where(JOINT_SCALE >= 1.4, 0.03, 0.008))  # low score
MISS_SMALL_GAIN, MISS_TAU = 1.0, 0.15  # more low-score joints on small players; drop-outs persist
OCC_IOA, OCC_MISS_P, OCC_TAU = 0.12, 0.35, 0.2  # occluded joints: extra drop-out chance, persistence
OCC_HIJACK_P, OCC_HIJACK_W, OCC_NOISE = 0.25, 0.4, 1.8  # drawn towards the occluder's joint, or noisier
# --- monocular 3D lifter ----------------------------------------------------------------------
BONE_SD, SCALE_SD = 0.05, 0.04  # per-track symmetric bone-length and overall-size errors (proportions)
PRIOR_W, PRIOR_D = 0.5, (0.15, 0.45)  # pull towards the track's typical pose when unusual (RMS m)
BODY_M, PROP_2D = 1.75, 0.5  # 2D errors (in body heights) reach the 3D x, y half-damped
NOISE3_SD, NOISE3_TAU = (0.015, 0.015, 0.05), 0.3  # m per camera axis: depth is the weak one
FLIP_RATE, FLIP_DUR = 0.04, (0.2, 1.0)  # /s per limb: limb depth reflected (forward/backward ambiguity)
LIMBS = ((2, (3, 4)), (5, (6, 7)), (9, (10, 11, 22, 23, 24)), (12, (13, 14, 19, 20, 21)))
YAW_SD, YAW_TAU = np.radians(6.0), 1.0  # body-axis rotation error, slowly varying
PITCH_BIAS_SD, PITCH_SD, PITCH_TAU = np.radians(3.0), np.radians(2.0), 2.0  # lean from unseen camera tilt
LIFT_TAU = 0.05  # s: temporal-window smoothing -> latency and damped fast limbs (kicks)


def _conv(x: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Causal convolution of ``x`` ``(L, ...)`` with kernel ``k`` ``(K,)`` along axis 0 -> ``(L, ...)``."""
    nf = 1 << int(np.ceil(np.log2(x.shape[0] + k.size)))
    kf = np.fft.rfft(k, nf).reshape((-1,) + (1,) * (x.ndim - 1))
    return np.fft.irfft(np.fft.rfft(x, nf, axis=0) * kf, nf, axis=0)[: x.shape[0]]


def _smooth(rng: np.random.Generator, shape: tuple[int, ...], tau: float, fps: float) -> np.ndarray:
    """Stationary unit-variance noise ``shape`` (axis 0 = frames), autocorrelation ``exp(-lag / tau)``."""
    lag = tau * fps
    if lag < 0.2:
        return rng.standard_normal(shape)
    n = int(np.ceil(5 * lag))
    k = np.exp(-np.arange(n + 1) / lag)
    return _conv(rng.standard_normal((shape[0] + n,) + shape[1:]), k / np.sqrt((k * k).sum()))[n:]


def _lag(x: np.ndarray, tau: float, fps: float) -> np.ndarray:
    """Exponential causal smoothing of ``x`` ``(T, ...)`` (unit gain, warm-started on frame 0)."""
    lag = tau * fps
    if lag < 0.2 or x.shape[0] < 2:
        return x
    n = int(np.ceil(6 * lag))
    k = np.exp(-np.arange(n + 1) / lag)
    return _conv(np.concatenate([np.repeat(x[:1], n, axis=0), x]), k / k.sum())[n:]


def _episodes(rng: np.random.Generator, hazard: np.ndarray, dur: tuple[float, float], fps: float) -> np.ndarray:
    """Bool ``(T, ...)``: episodes starting with per-frame probability ``hazard`` ``(T, ...)``, lasting U(dur) s."""
    T = hazard.shape[0]
    on = rng.random(hazard.shape) < hazard
    d = np.maximum(1, np.round(rng.uniform(dur[0], dur[1], hazard.shape) * fps)).astype(int)
    delta = np.zeros((T + 1,) + hazard.shape[1:], dtype=int)
    idx = np.nonzero(on)
    np.add.at(delta, idx, 1)
    np.add.at(delta, (np.minimum(idx[0] + d[on], T),) + idx[1:], -1)
    return np.cumsum(delta, axis=0)[:T] > 0


def _phi(x: np.ndarray) -> np.ndarray:
    """Standard normal CDF (Abramowitz-Stegun 7.1.26, error < 2e-7)."""
    z = np.abs(x) / np.sqrt(2.0)
    t = 1.0 / (1.0 + 0.3275911 * z)
    poly = ((((1.061405429 * t - 1.453152027) * t + 1.421413741) * t - 0.284496736) * t + 0.254829592) * t
    return 0.5 * (1.0 + np.sign(x) * (1.0 - poly * np.exp(-z * z)))


def _fill_index(ok: np.ndarray) -> np.ndarray:
    """``(T, N)`` index of the last frame where ``ok`` ``(T, N)`` holds (the first later one before any)."""
    T = ok.shape[0]
    t = np.arange(T)[:, None]
    fwd = np.maximum.accumulate(np.where(ok, t, -1), axis=0)
    bwd = np.minimum.accumulate(np.where(ok, t, T)[::-1], axis=0)[::-1]
    return np.where(fwd >= 0, fwd, np.minimum(bwd, T - 1))


def _take(x: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``x`` ``(T, N, ...)`` read at frame ``idx[t, n]`` ``(T, N)`` for each track -> ``(T, N, ...)``."""
    return x[idx, np.arange(x.shape[1])[None, :]]


def _kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotations ``(*, 3, 3)`` best mapping centred point sets ``a`` onto ``b`` (both ``(*, J, 3)``)."""
    u, _, vt = np.linalg.svd(np.einsum("...ji,...jk->...ik", a, b))
    d = np.sign(np.linalg.det(np.einsum("...ij,...jk->...ik", u, vt)))
    vt[..., 2, :] *= np.where(d == 0, 1.0, d)[..., None]
    return np.einsum("...ji,...kj->...ik", vt, u)  # R = V diag(1, 1, d) U^T


def _rotate(p: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Points ``p`` ``(*, J, 3)`` rotated by ``r`` ``(*, 3, 3)``."""
    return np.einsum("...ij,...kj->...ki", r, p)


def _axis_angle(axis: np.ndarray, ang: np.ndarray) -> np.ndarray:
    """Rodrigues rotations ``(*, 3, 3)`` about unit ``axis`` ``(*, 3)`` by ``ang`` ``(*)`` radians."""
    x, y, z = np.moveaxis(axis, -1, 0)
    o = np.zeros_like(x)
    k = np.stack([np.stack([o, -z, y], -1), np.stack([z, o, -x], -1), np.stack([-y, x, o], -1)], -2)
    s, c = np.sin(ang)[..., None, None], np.cos(ang)[..., None, None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def _overlap(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pairwise intersection areas ``(T, N, N)`` and areas ``(T, N)`` of boxes ``b`` ``(T, N, 4)``."""
    ix = np.minimum(b[:, :, None, 2], b[:, None, :, 2]) - np.maximum(b[:, :, None, 0], b[:, None, :, 0])
    iy = np.minimum(b[:, :, None, 3], b[:, None, :, 3]) - np.maximum(b[:, :, None, 1], b[:, None, :, 1])
    return np.clip(ix, 0, None) * np.clip(iy, 0, None), (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1])


def _id_switches(rng: np.random.Generator, b: np.ndarray, present: np.ndarray, fps: float) -> np.ndarray:
    """``(T, N)`` index of the player each track actually observes: tracks swap at close encounters."""
    T, N = present.shape
    perm = np.tile(np.arange(N), (T, 1))
    if N < 2:
        return perm
    inter, area = _overlap(b)
    iou = inter / np.maximum(area[:, :, None] + area[:, None, :] - inter, 1e-9)
    close = (iou > SWAP_IOU) & present[:, :, None] & present[:, None, :] & np.triu(np.ones((N, N), bool), 1)
    start = close & ~np.concatenate([np.zeros_like(close[:1]), close[:-1]])
    for t0, i, j in zip(*np.nonzero(start & (rng.random(close.shape) < SWAP_P))):
        seg = slice(t0, min(T, t0 + int(rng.uniform(*SWAP_DUR) * fps)))
        ok = present[seg, i] & present[seg, j] & (perm[seg, i] == i) & (perm[seg, j] == j)
        perm[seg, i], perm[seg, j] = np.where(ok, j, i), np.where(ok, i, j)
    return perm


def blind_observations(uv: np.ndarray, boxes: np.ndarray, pose: np.ndarray, present: np.ndarray,
                       fps: float, rng: np.random.Generator, *, id_switches: bool = True,
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Corrupt exact observations with the held-out detector / tracker / 2D / lifter error model.

    Args:
        uv: ``(T, N, 25, 2)`` exact BODY_25 keypoints in pixels.
        boxes: ``(T, N, 4)`` exact tight boxes ``x0, y0, x1, y1`` in pixels.
        pose: ``(T, N, 25, 3)`` exact relative pose in camera axes (metres, hip midpoint at 0).
        present: ``(T, N)`` bool; inputs may hold NaN where False.
        fps: frames per second.
        rng: the only source of randomness.
        id_switches: let tracks swap at close encounters (False: every track keeps its player).

    Returns:
        ``keypoints_2d (T, N, 25, 2)``, ``missing (T, N, 25)`` bool (joints not reported, True where
        absent), ``pose_3d (T, N, 25, 3)`` root-relative, ``boxes (T, N, 4)`` with x0 < x1, y0 < y1.
        Finite where present (``keypoints_2d`` also at missing joints), NaN where absent.
    """
    uv, boxes, pose = (np.asarray(a, dtype=float) for a in (uv, boxes, pose))
    present = np.asarray(present, dtype=bool)
    T, N = present.shape
    fps = float(fps)
    tt = np.arange(T)[:, None]
    # fill absent / non-finite player-frames from the nearest good frame so every filter sees finite data
    good = present & np.isfinite(uv).all((-1, -2)) & np.isfinite(boxes).all(-1) & np.isfinite(pose).all((-1, -2))
    fi = _fill_index(good)
    uv0, box0, pose0 = (np.nan_to_num(_take(a, fi)) for a in (uv, boxes, pose))
    box0[..., 2:] = np.maximum(box0[..., 2:], box0[..., :2] + 1.0)
    # which player each track really sees (the draw is made either way, so the other errors do not change)
    perm = _id_switches(rng, box0, present, fps)
    if not id_switches:
        perm = np.tile(np.arange(N), (T, 1))
    uv0, box0, pose0 = uv0[tt, perm], box0[tt, perm], pose0[tt, perm]
    pose0 = pose0 - root_of(pose0)[..., None, :]
    h = np.maximum(box0[..., 3] - box0[..., 1], 4.0)  # (T, N) true height in px
    small = np.minimum(KP_H_REF / h, 2.0)  # (T, N) low-resolution factor

    # ---- boxes: convention, jitter, tracker lag ----
    pad_w = rng.normal(*BOX_PAD_W) + BOX_TRACK_SD * rng.standard_normal(N)
    pad_h = rng.normal(*BOX_PAD_H) + BOX_TRACK_SD * rng.standard_normal(N)
    drop = rng.normal(*BOX_DROP) + 0.5 * BOX_TRACK_SD * rng.standard_normal(N)
    ref_c = np.stack([0.5 * (box0[..., 0] + box0[..., 2]), 0.5 * (box0[..., 1] + box0[..., 3]) + drop * h], -1)
    ref_w = (box0[..., 2] - box0[..., 0]) * (1 + pad_w)
    ref_h = h * (1 + pad_h)
    jit = _smooth(rng, (T, N, 4), BOX_JIT_TAU, fps)
    c_sd = np.hypot(np.array(BOX_JIT_C) * h[..., None], BOX_JIT_PX)
    det_c = _lag(ref_c + c_sd * jit[..., :2], TRACK_TAU, fps)
    det_wh = _lag(np.stack([ref_w, ref_h], -1) * np.exp(np.array(BOX_JIT_LOG) * jit[..., 2:])
                  + BOX_JIT_PX * jit[..., 2:], TRACK_TAU, fps)
    det_wh = np.maximum(det_wh, 2.0)
    det = np.concatenate([det_c - det_wh / 2, det_c + det_wh / 2], -1)

    # ---- occlusion by the player in front (lower box bottom = nearer the camera) ----
    inter, area = _overlap(box0)
    front = (box0[:, None, :, 3] > box0[:, :, None, 3]) & present[:, None, :] & ~np.eye(N, dtype=bool)
    ioa = np.where(front, inter / np.maximum(area[:, :, None], 1e-9), 0.0)
    occ_j, occ_a = ioa.argmax(-1), ioa.max(-1)  # (T, N)
    ob = box0[tt, occ_j]
    inside = ((uv0 >= ob[:, :, None, :2]) & (uv0 <= ob[:, :, None, 2:])).all(-1) & (occ_a > OCC_IOA)[..., None]

    # ---- detector misses: the tracker coasts the box at damped velocity ----
    miss_h = (MISS_RATE[0] * (1 + small) + MISS_RATE[1] * np.clip(occ_a, 0, 1) ** 2) / fps
    coast = _episodes(rng, miss_h, MISS_DUR, fps) & present
    li = _fill_index(~coast)
    vel = (_take(det, li) - _take(det, np.maximum(li - 4, 0))) / 4.0
    det = np.where(coast[..., None], _take(det, li) + COAST_DAMP * vel * (tt - li)[..., None], det)
    dc, dwh = 0.5 * (det[..., :2] + det[..., 2:]), np.maximum(det[..., 2:] - det[..., :2], 2.0)
    det = np.concatenate([dc - dwh / 2, dc + dwh / 2], -1)

    # ---- 2D keypoints ----
    sd = (KP_BASE + KP_SMALL * np.sqrt(small))[..., None] * h[..., None] * JOINT_SCALE
    burst = np.exp(KP_BURST_SD * _smooth(rng, (T, N, NUM_JOINTS), KP_BURST_TAU, fps) - KP_BURST_SD ** 2 / 2)
    hijack = inside & (_phi(_smooth(rng, (T, N, NUM_JOINTS), OCC_TAU, fps)) < OCC_HIJACK_P)
    sd = sd * burst * np.where(inside & ~hijack, OCC_NOISE, 1.0)
    white = (np.sqrt(KP_SLOW_FRAC) * _smooth(rng, uv0.shape, KP_SLOW_TAU, fps)
             + np.sqrt(1 - KP_SLOW_FRAC) * rng.standard_normal(uv0.shape))
    err = sd[..., None] * white
    err += CROP_FOLLOW * (dc - ref_c)[:, :, None] \
        + CROP_SCALE_FOLLOW * np.log(dwh[..., 1] / ref_h)[..., None, None] * (uv0 - ref_c[:, :, None])
    vel2 = np.gradient(uv0, axis=0) * fps if T > 1 else np.zeros_like(uv0)
    speed = np.linalg.norm(vel2, axis=-1, keepdims=True)
    streak = np.minimum(speed * T_EXPOSURE, 0.15 * h[..., None, None])
    err += vel2 / np.maximum(speed, 1e-9) * streak * BLUR_FRAC * rng.standard_normal(speed.shape)
    kp = uv0 + err + np.where(hijack[..., None], OCC_HIJACK_W * (uv0[tt, occ_j] - uv0), 0.0)
    # left/right confusions: legs (mostly while the ankles cross), arms, the whole body
    cross = np.exp(-np.linalg.norm(uv0[..., 11, :] - uv0[..., 14, :], axis=-1) / (LR_CROSS_D * h))
    leg = _episodes(rng, LR_RATE[0] * (1 + LR_CROSS_GAIN * cross) / fps, LR_DUR, fps)
    arm = _episodes(rng, np.full((T, N), LR_RATE[1] / fps), LR_DUR, fps)
    body = _episodes(rng, np.full((T, N), LR_RATE[2] / fps), LR_DUR, fps)
    src = np.broadcast_to(np.arange(NUM_JOINTS), (T, N, NUM_JOINTS)).copy()
    for p, (r, l) in enumerate(LR_PAIRS):
        m = body ^ (leg if p in LEG_PAIRS else arm if p in ARM_PAIRS else False)
        src[..., r], src[..., l] = np.where(m, l, r), np.where(m, r, l)
    kp = np.take_along_axis(kp, src[..., None], axis=2)
    # heatmap quantisation on the crop grid, and no prediction outside the crop
    lo = dc - CROP_SCALE * dwh / 2
    cell = (CROP_SCALE * dwh[..., 1] / HEATMAP_BINS)[..., None, None]
    kp = lo[:, :, None] + np.round((kp - lo[:, :, None]) / cell) * cell
    kp = np.clip(kp, lo[:, :, None], (dc + CROP_SCALE * dwh / 2)[:, :, None])
    p_miss = MISS_BASE * (1 + MISS_SMALL_GAIN * small)[..., None] + OCC_MISS_P * inside
    missing = _phi(_smooth(rng, (T, N, NUM_JOINTS), MISS_TAU, fps)) < p_miss
    missing |= ~((kp >= 0) & (kp <= np.array([IMAGE_W, IMAGE_H]))).all(-1) | coast[..., None]

    # ---- 3D lifter ----
    f = np.exp(BONE_SD * rng.standard_normal((N, NUM_JOINTS)) + SCALE_SD * rng.standard_normal((N, 1)))
    f[:, [l for _, l in LR_PAIRS]] = f[:, [r for r, _ in LR_PAIRS]]  # symmetric proportions
    p3 = pose0.copy()
    for c, par in BONES:  # parents come first in BONES
        p3[..., c, :] = p3[..., par, :] + f[:, c, None] * (pose0[..., c, :] - pose0[..., par, :])
    p3 -= root_of(p3)[..., None, :]
    # prior: unusual poses (jumps, kicks, falls) drift towards the track's typical pose
    ref = p3[np.argmax(present, axis=0), np.arange(N)]  # (N, 25, 3)
    typical = np.median(_rotate(p3, _kabsch(p3, ref[None])), axis=0)
    aligned = _rotate(typical[None], _kabsch(typical[None], p3))
    dev = np.sqrt(((p3 - aligned) ** 2).sum(-1).mean(-1))
    w = PRIOR_W * np.clip((dev - PRIOR_D[0]) / (PRIOR_D[1] - PRIOR_D[0]), 0, 1)
    p3 += w[..., None, None] * (aligned - p3)
    for a, js in LIMBS:  # forward/backward depth ambiguity of whole limbs
        flip = _episodes(rng, np.full((T, N), FLIP_RATE / fps), FLIP_DUR, fps)[..., None]
        p3[..., js, 2] = np.where(flip, 2 * p3[..., a, None, 2] - p3[..., js, 2], p3[..., js, 2])
    e2 = np.clip((kp - uv0) / h[..., None, None], -0.5, 0.5) * BODY_M * PROP_2D
    p3[..., :2] += e2
    p3 += (np.array(NOISE3_SD) * JOINT_SCALE[:, None]) * _smooth(rng, p3.shape, NOISE3_TAU, fps)
    p3 -= root_of(p3)[..., None, :]
    up = np.median(p3[..., 1, :], axis=0)  # the track's body axis (neck direction), (N, 3)
    up = up / np.maximum(np.linalg.norm(up, axis=-1, keepdims=True), 1e-9)
    yaw = YAW_SD * _smooth(rng, (T, N), YAW_TAU, fps)
    pitch = rng.normal(0, PITCH_BIAS_SD) + PITCH_SD * _smooth(rng, (T, N), PITCH_TAU, fps)
    rot = _axis_angle(np.array([1.0, 0.0, 0.0]), pitch) @ _axis_angle(np.broadcast_to(up, (T, N, 3)), yaw)
    p3 = _lag(_rotate(p3, rot), LIFT_TAU, fps)
    p3 = np.where(coast[..., None, None], _take(p3, li), p3)  # no new 2D: the lifter holds its last pose
    p3 -= root_of(p3)[..., None, :]

    absent = ~present
    kp[absent], p3[absent], det[absent] = np.nan, np.nan, np.nan
    return kp, missing | absent[..., None], p3, det
