"""HELD-OUT observation model 2: a bottom-up broadcast pipeline, for generalisation checks only.

HELD-OUT. This module was written without reading the simulator's ``families``, ``noise``,
``processes``, ``config``, ``scene`` or ``blind`` modules (nor the docs, benchmarks or the
training observation statistics), from general knowledge of real broadcast-video pipelines.
Never train, tune, select checkpoints or choose hyper-parameters on its data: it exists
only to measure how models behave under an error model they were not designed around.

The imitated pipeline (different in kind from top-down crop + heatmap + temporal lifter):

1. Boxes: a person detector on the full frame downscaled to 1280 px wide, followed by a
   SORT-like tracker whose reported box is the constant-velocity Kalman *estimate* (it lags
   and overshoots when a player changes direction and coasts through short detector misses).
   The box convention follows the detector's training labels: headroom above the head,
   spread feet and outstretched arms partly cropped, with per-clip and per-track offsets.
2. 2D keypoints: a bottom-up (heatmaps + part-affinity fields) detector on the same
   downscaled frame. Errors are in full-frame pixels: a coarse output-stride grid, localisation
   noise roughly constant in pixels plus motion blur, grouping errors toward nearby players,
   left/right confusion for side-on players, dropped low-confidence joints and a per-clip
   systematic bias of the hip and foot keypoints.
3. Relative 3D: a long-window temporal lifter fed with the noisy, box-normalised 2D. Its
   output inherits the 2D errors (saturated by its pose prior), gap-fills missing joints,
   flips limbs nearly parallel to the image plane, compresses depth, over-smooths fast motion
   with a symmetric window, and pulls every player's size toward a mean-sized person.
"""

from __future__ import annotations

import numpy as np

from fieldsdk.core.joints import BONES, L_HIP, MID_HIP, NUM_JOINTS, R_HIP, root_of

# ---- frame and network geometry ------------------------------------------------------------
FRAME_W, FRAME_H = 1920.0, 1080.0  # broadcast frame size (px)
DET_WIDTH = 1280.0                 # detector / pose-net input width: full frame downscaled (720p)
DET_SCALE = FRAME_W / DET_WIDTH    # full-frame px per network-input px (1.5)
REF_H = 120.0                      # reference player box height (px) for size-dependent rates

# ---- person detector: box convention from its training labels (units: box height) --------
HEADROOM_RANGE = (0.03, 0.08)      # per-clip margin above the head (labels include hair)
BOTTOM_RANGE = (-0.01, 0.03)       # per-clip margin below the lowest foot point
SIDE_RANGE = (0.00, 0.03)          # per-clip margin left and right
TRACK_CONV_SD = 0.012              # per-track s.d. of each margin around the clip's convention
FEET_SPREAD0 = 0.25                # ankle spread (x box height) above which feet get cropped
FEET_CUT = 0.15                    # bottom raised by this x (spread - FEET_SPREAD0)
ARM_EXT0 = 0.45                    # box width (x height) beyond which arms count as outstretched
ARM_CUT = 0.30                     # fraction of that extra width the detector box drops
BOX_JIT_REL = 0.012                # per-frame box-coordinate jitter s.d., x box height
BOX_JIT_DET_PX = 1.0               # jitter floor in network-input px (grows for small players)
MISS_RATE = 0.004                  # detector-miss probability per frame at REF_H, unoccluded
MISS_SIZE_EXP = 1.5                # misses scale as (REF_H / h) ** MISS_SIZE_EXP
MISS_OCCL = 0.08                   # extra miss probability behind a nearby, nearer player
MISS_TAU_S = 0.08                  # persistence time of a miss episode (s)

# ---- SORT-like tracker: constant-velocity Kalman on (cx, cy, w, h), DeepSORT parametrisation
KF_POS_W = 1.0 / 80                # process s.d. of position per frame, x box height (half DeepSORT)
KF_VEL_W = 1.0 / 320               # process s.d. of velocity per frame, x h (half: steady boxes)
KF_MEAS_W = 1.0 / 20               # assumed measurement s.d., x box height (over-smooths)
MIN_BOX_PX = 2.0                   # coasting boxes never shrink below this size (px)

# ---- bottom-up 2D keypoints (px are full-frame px) ----------------------------------------
HEATMAP_STRIDE = 8                 # output stride of the network (network-input px)
GRID_PX = HEATMAP_STRIDE * DET_SCALE  # heatmap cell in full-frame px (12)
GRID_SNAP = 0.5                    # fraction of the offset to a cell centre that peak refinement keeps
JOINT_SIGMA_PX = 2.0               # per-axis localisation s.d. (px), multiplied per joint below
JOINT_SIGMA_MULT = np.array([0.8, 1.0, 1.0, 1.3, 1.6, 1.0, 1.3, 1.6, 1.3, 1.5, 1.3, 1.3, 1.5,
                             1.3, 1.3, 0.7, 0.7, 0.9, 0.9, 1.6, 1.6, 1.6, 1.6, 1.6, 1.6])
NOISE_AR_FRAC = 0.5                # share of localisation variance that is temporally correlated
NOISE_TAU_S = 0.10                 # correlation time of that share (appearance changes slowly)
BLUR_EXPOSURE = 0.5                # exposure / frame interval: peak lies anywhere on the streak
HIP_UP_MAX = 0.04                  # per-clip hip keypoints raised up to this x h (iliac-crest labels)
HIP_OUT_MAX = 0.03                 # per-clip hip keypoints widened up to this x h
HEEL_PULL_MAX = 0.5                # per-clip heels drawn toward the ankle by up to this fraction
TOE_PULL_MAX = 0.2                 # per-clip toes drawn toward the ankle by up to this fraction
DROP_BASE = np.array([0.01, 0.005, 0.01, 0.02, 0.04, 0.01, 0.02, 0.04, 0.005, 0.01, 0.015, 0.03,
                      0.01, 0.015, 0.03, 0.02, 0.02, 0.06, 0.06, 0.06, 0.08, 0.06, 0.06, 0.08, 0.06])
DROP_SIZE_EXP = 1.0                # drop probability scales as (REF_H / h) ** DROP_SIZE_EXP
DROP_MAX = 0.8                     # cap of any joint's drop probability
DROP_TAU_S = 0.10                  # persistence of low-confidence episodes (s)
SELF_OCCL_DROP = 0.10              # extra drop probability for joints behind the body
SELF_OCCL_DEPTH_M = 0.15           # depth behind the root (m) at which that extra is full
OCCL_DROP = 0.40                   # extra drop probability inside a nearer neighbour's box
PROX_RANGE = 0.8                   # centre distance (x own box height) where crowding vanishes
GROUP_P = 0.15                     # limb mis-grouping probability per frame at full crowding
GROUP_REACH = 0.25                 # PAF links a foreign joint only within this x h of the true one
GROUP_TAU_S = 0.10                 # persistence of a mis-grouping (s)
LR_BASE = 0.005                    # left/right confusion probability per frame, frontal view
LR_SIDE = 0.06                     # extra left/right confusion probability, fully side-on
LR_WIDTH = 0.12                    # mean shoulder/hip image width (x h) below which side-on grows
LR_TAU_S = 0.12                    # persistence of a left/right confusion (s)

# ---- temporal lifter -----------------------------------------------------------------------
LIFT_SMOOTH_S = 0.04               # effective Gaussian s.d. (s) of its long symmetric window
PROP_XY = 0.6                      # share of root-relative 2D error reproduced in camera x, y
PROP_Z_SD = 0.4                    # s.d. of the per-track coefficients mixing 2D error into depth
PROP_SAT_M = 0.25                  # pose prior saturates propagated errors at about this (m)
BAD_INPUT_M = 0.06                 # extra 3D noise s.d. (m) x fraction of bad 2D joints in a frame
DEPTH_SHRINK_RANGE = (0.80, 0.95)  # per-track factor on bone depth (regression to the mean)
FLIP_P = 0.20                      # depth-sign flip probability of a limb parallel to the image
FLIP_COS = 0.20                    # flip probability decays as exp(-|dz| / L / FLIP_COS)
FLIP_TAU_S = 0.30                  # persistence of a flip (the window carries the decision)
MEAN_STATURE_M = 1.75              # stature of the lifter's mean-sized training person (m)
STATURE_PULL = 0.7                 # output stature = (1 - pull) * true + pull * mean
PROXY_FRAC = 0.87                  # (shin + thigh + trunk + neck-nose) / stature, anthropometry
SCALE_SD = 0.02                    # per-track log-s.d. of residual scale error
BOX_SCALE_LEAK = 0.5               # relative box-headroom deviation that leaks into output scale
LIFT_NOISE_M = 0.005               # per-frame residual output noise s.d. (m)

_MIRROR = np.arange(NUM_JOINTS)
for _r, _l in ((2, 5), (3, 6), (4, 7), (9, 12), (10, 13), (11, 14), (15, 16), (17, 18),
               (22, 19), (23, 20), (24, 21)):
    _MIRROR[_r], _MIRROR[_l] = _l, _r
_LEG_SWAP = np.arange(NUM_JOINTS)
for _r, _l in ((10, 13), (11, 14), (22, 19), (23, 20), (24, 21)):
    _LEG_SWAP[_r], _LEG_SWAP[_l] = _l, _r
_ARM_SWAP = np.arange(NUM_JOINTS)
for _r, _l in ((3, 6), (4, 7)):
    _ARM_SWAP[_r], _ARM_SWAP[_l] = _l, _r
_GROUPS = ((3, 4), (6, 7), (11, 22, 23, 24), (14, 19, 20, 21))  # limbs a PAF may mis-link; last = end
_GROUP_END = (4, 7, 11, 14)
_CHILD = np.array([c for c, _ in BONES])
_PARENT = np.array([p for _, p in BONES])
_LIMB_BONES = np.array([i for i, (c, p) in enumerate(BONES)
                        if (c, p) in ((3, 2), (4, 3), (6, 5), (7, 6), (10, 9), (11, 10), (13, 12), (14, 13))])


def _ar1(rng: np.random.Generator, T: int, shape: tuple, tau_frames: float) -> np.ndarray:
    """Stationary unit-variance AR(1) series ``(T, *shape)`` with correlation time ``tau_frames``."""
    rho = float(np.exp(-1.0 / max(tau_frames, 1e-6)))
    eps = rng.standard_normal((T, *shape))
    out = np.empty_like(eps)
    out[0] = eps[0]
    c = np.sqrt(1.0 - rho * rho)
    for t in range(1, T):
        out[t] = rho * out[t - 1] + c * eps[t]
    return out


def _phi(z: np.ndarray) -> np.ndarray:
    """Standard normal CDF (Abramowitz & Stegun 7.1.26, |error| < 2e-7)."""
    x = np.abs(z) / np.sqrt(2.0)
    k = 1.0 / (1.0 + 0.3275911 * x)
    poly = ((((1.061405429 * k - 1.453152027) * k + 1.421413741) * k - 0.284496736) * k + 0.254829592) * k
    return 0.5 * (1.0 + np.sign(z) * (1.0 - poly * np.exp(-x * x)))


def _episodes(rng, p: np.ndarray, tau_frames: float) -> np.ndarray:
    """Boolean events with per-frame probability ``p`` ``(T, ...)`` that persist ~``tau_frames``."""
    return _phi(_ar1(rng, p.shape[0], p.shape[1:], tau_frames)) < p


def _kalman_boxes(meas, detected, start, h):
    """SORT-like constant-velocity Kalman on (cx, cy, w, h), one 2-state filter per coordinate.

    Reports the posterior estimate on detected frames and the prediction while coasting."""
    T, N, _ = meas.shape
    out = np.full((T, N, 4), np.nan)
    p = np.zeros((N, 4)); v = np.zeros((N, 4))
    a = np.ones((N, 4)); b = np.zeros((N, 4)); d = np.ones((N, 4))
    for t in range(T):
        hs = h[t][:, None]
        r = (KF_MEAS_W * hs) ** 2
        p, a, b, d = p + v, a + 2 * b + d + (KF_POS_W * hs) ** 2, b + d, d + (KF_VEL_W * hs) ** 2
        s = a + r
        k0, k1 = a / s, b / s
        y = np.where(detected[t][:, None], meas[t] - p, 0.0)
        k0, k1 = np.where(detected[t][:, None], k0, 0.0), np.where(detected[t][:, None], k1, 0.0)
        p, v = p + k0 * y, v + k1 * y
        a, b, d = (1 - k0) * a, (1 - k0) * b, d - k1 * b
        st = start[t][:, None]  # a new track is born from its first detection
        p, v = np.where(st, meas[t], p), np.where(st, 0.0, v)
        a = np.where(st, (2 * KF_POS_W * hs) ** 2, a)
        b = np.where(st, 0.0, b)
        d = np.where(st, (10 * KF_VEL_W * hs) ** 2, d)
        out[t] = p
    out[..., 2:] = np.maximum(out[..., 2:], MIN_BOX_PX)
    return np.concatenate([out[..., :2] - out[..., 2:] / 2, out[..., :2] + out[..., 2:] / 2], -1)


def _smooth_time(x: np.ndarray, w: np.ndarray, sigma_frames: float) -> np.ndarray:
    """Normalised Gaussian convolution of ``x`` along axis 0 with weights ``w`` (0 = no sample)."""
    K = max(int(np.ceil(3.5 * sigma_frames)), 1)
    T = x.shape[0]
    num, den = np.zeros_like(x), np.zeros(w.shape)
    xw = x * w
    for off in range(-K, K + 1):
        kw = np.exp(-0.5 * (off / sigma_frames) ** 2)
        lo, hi = max(0, -off), T - max(0, off)
        if hi > lo:
            num[lo:hi] += kw * xw[lo + off:hi + off]
            den[lo:hi] += kw * w[lo + off:hi + off]
    return num / np.maximum(den, 1e-12)


def blind2_observations(uv: np.ndarray, boxes: np.ndarray, pose: np.ndarray, present: np.ndarray,
                        fps: float, rng: np.random.Generator,
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Held-out detector/tracker/bottom-up-2D/lifter observations of exact players.

    Args:
        uv: (T, N, 25, 2) exact BODY_25 keypoints in pixels of a 1920x1080 image.
        boxes: (T, N, 4) exact tight boxes x0, y0, x1, y1 in pixels.
        pose: (T, N, 25, 3) exact relative pose in camera axes (metres; root at 0).
        present: (T, N) bool; inputs may hold NaN where False.
        fps: frames per second.
        rng: the only source of randomness.
    Returns:
        keypoints_2d (T, N, 25, 2), missing (T, N, 25) bool, pose_3d (T, N, 25, 3) root-relative,
        boxes (T, N, 4); finite where present (keypoints also at missing joints), NaN where absent.
    """
    pres = np.asarray(present, bool)
    T, N = pres.shape
    pm = pres[..., None, None]
    uv0 = np.where(pm, np.asarray(uv, float), 0.0)
    pose0 = np.where(pm, np.asarray(pose, float), 0.0)
    box0 = np.where(pres[..., None], np.asarray(boxes, float), 0.0)
    h = np.where(pres, np.maximum(box0[..., 3] - box0[..., 1], 1.0), REF_H)  # (T, N)

    def fr(seconds: float) -> float:  # seconds -> frames
        return seconds * fps

    start = pres & ~np.concatenate([np.zeros((1, N), bool), pres[:-1]], 0)

    # ---- crowding: nearest other present player by box centre, in own box heights ----------
    ctr = 0.5 * (box0[..., :2] + box0[..., 2:])
    dist = np.linalg.norm(ctr[:, :, None] - ctr[:, None], axis=-1) / h[..., None]
    dist[:, np.arange(N), np.arange(N)] = np.inf
    dist = np.where(pres[:, None, :], dist, np.inf)
    nb = np.argmin(dist, -1) if N > 1 else np.zeros((T, N), int)
    tt = np.arange(T)[:, None]
    prox = np.clip(1.0 - np.take_along_axis(dist, nb[..., None], -1)[..., 0] / PROX_RANGE, 0, 1) * pres
    nb_box = box0[tt, nb]
    in_front = nb_box[..., 3] > box0[..., 3]  # feet lower in the image: nearer to a raised camera

    # ---- detector misses (the tracker coasts) ---------------------------------------------
    p_miss = MISS_RATE * (REF_H / h) ** MISS_SIZE_EXP + MISS_OCCL * prox * in_front
    miss = _episodes(rng, np.clip(p_miss, 0, 0.5), fr(MISS_TAU_S)) & pres & ~start

    # ---- detector box in its label convention, then the tracker ----------------------------
    conv = np.array([rng.uniform(*HEADROOM_RANGE), rng.uniform(*BOTTOM_RANGE), rng.uniform(*SIDE_RANGE)])
    track_dev = rng.normal(0.0, TRACK_CONV_SD, (N, 3))
    top_m, bot_m, side_m = (conv + track_dev).T  # (N,) each
    spread = np.abs(uv0[..., 11, 0] - uv0[..., 14, 0]) / h
    bottom = box0[..., 3] + (bot_m - FEET_CUT * np.clip(spread - FEET_SPREAD0, 0, None)) * h
    top = box0[..., 1] - top_m * h
    width = box0[..., 2] - box0[..., 0]
    shave = 0.5 * ARM_CUT * np.clip(width - ARM_EXT0 * h, 0, None)
    left, right = box0[..., 0] - side_m * h + shave, box0[..., 2] + side_m * h - shave
    meas = np.stack([(left + right) / 2, (top + bottom) / 2, right - left, bottom - top], -1)
    jit = BOX_JIT_REL * h + BOX_JIT_DET_PX * DET_SCALE
    meas = meas + jit[..., None] * rng.standard_normal((T, N, 4))
    meas[..., 2:] = np.maximum(meas[..., 2:], MIN_BOX_PX)
    box_out = _kalman_boxes(meas, pres & ~miss, start, h)

    # ---- bottom-up 2D: systematic keypoint-label biases (per clip) -------------------------
    kp = uv0.copy()
    hip_up, hip_out = rng.uniform(0, HIP_UP_MAX), rng.uniform(0, HIP_OUT_MAX)
    heel_pull, toe_pull = rng.uniform(0, HEEL_PULL_MAX), rng.uniform(0, TOE_PULL_MAX)
    across = uv0[..., L_HIP, :] - uv0[..., R_HIP, :]
    hip_w = np.linalg.norm(across, axis=-1)
    across = across / np.maximum(hip_w, 1e-6)[..., None]
    for j, sgn in ((R_HIP, -1.0), (L_HIP, 1.0)):
        kp[..., j, :] += h[..., None] * (sgn * hip_out * across + np.array([0.0, -hip_up]))
    for ankle, heel, toes in ((11, 24, (22, 23)), (14, 21, (19, 20))):
        kp[..., heel, :] += heel_pull * (uv0[..., ankle, :] - uv0[..., heel, :])
        for toe in toes:
            kp[..., toe, :] += toe_pull * (uv0[..., ankle, :] - uv0[..., toe, :])

    # ---- left/right confusion, more likely for side-on players ------------------------------
    wid = (np.linalg.norm(uv0[..., 2, :] - uv0[..., 5, :], axis=-1) + hip_w) / (2 * h)
    p_lr = LR_BASE + LR_SIDE * np.clip(1.0 - wid / LR_WIDTH, 0, 1)
    lr = _episodes(rng, np.repeat(p_lr[..., None], 2, -1), fr(LR_TAU_S)) & pres[..., None]
    bad = np.zeros((T, N, NUM_JOINTS), bool)
    for g, perm in enumerate((_LEG_SWAP, _ARM_SWAP)):
        kp = np.where(lr[..., g, None, None], kp[..., perm, :], kp)
        bad |= lr[..., g, None] & (perm != np.arange(NUM_JOINTS))

    # ---- grouping errors: a PAF links one of our limbs to the nearest player's joints ----
    nb_uv = uv0[tt, nb]
    nb_ok = pres[tt, nb] & (nb != np.arange(N))
    group_p = np.zeros((T, N, len(_GROUPS)))
    mirror_use = np.zeros((T, N, len(_GROUPS)), bool)
    for g, e in enumerate(_GROUP_END):
        d_same = np.linalg.norm(nb_uv[..., e, :] - uv0[..., e, :], axis=-1)
        d_mir = np.linalg.norm(nb_uv[..., _MIRROR[e], :] - uv0[..., e, :], axis=-1)
        mirror_use[..., g] = d_mir < d_same
        reach = np.minimum(d_same, d_mir) < GROUP_REACH * h
        group_p[..., g] = GROUP_P * prox * (reach & nb_ok)
    grouped = _episodes(rng, group_p, fr(GROUP_TAU_S)) & pres[..., None]
    for g, joints in enumerate(_GROUPS):
        js = np.array(joints)
        cand = np.where(mirror_use[..., g, None, None], nb_uv[..., _MIRROR[js], :], nb_uv[..., js, :])
        kp[..., js, :] = np.where(grouped[..., g, None, None], cand, kp[..., js, :])
        bad[..., js] |= grouped[..., g, None]

    # ---- localisation noise in pixels, motion blur, heatmap-grid quantisation --------------
    sig = JOINT_SIGMA_PX * JOINT_SIGMA_MULT[:, None]
    noise = np.sqrt(1 - NOISE_AR_FRAC) * rng.standard_normal((T, N, NUM_JOINTS, 2))
    noise += np.sqrt(NOISE_AR_FRAC) * _ar1(rng, T, (N, NUM_JOINTS, 2), fr(NOISE_TAU_S))
    both = (pres[1:] & pres[:-1])[..., None, None]
    fd = np.where(both, uv0[1:] - uv0[:-1], 0.0)
    vel = np.zeros_like(uv0)
    cnt = np.zeros((T, N, 1, 1))
    vel[1:] += fd; vel[:-1] += fd
    cnt[1:] += both; cnt[:-1] += both
    vel /= np.maximum(cnt, 1.0)  # px / frame
    kp = kp + sig * noise + BLUR_EXPOSURE * vel * rng.uniform(-0.5, 0.5, (T, N, NUM_JOINTS, 1))
    grid0 = rng.uniform(0, GRID_PX, 2)
    cell = GRID_PX * np.round((kp - grid0) / GRID_PX) + grid0
    kp = cell + GRID_SNAP * (kp - cell)
    kp = DET_SCALE * np.round(kp / DET_SCALE)  # peaks live on the network-input pixel grid
    err2d = kp - uv0

    # ---- confidence: small players, occlusion by a nearer neighbour, self-occlusion ---------
    occl = ((uv0[..., 0] > nb_box[..., None, 0]) & (uv0[..., 0] < nb_box[..., None, 2])
            & (uv0[..., 1] > nb_box[..., None, 1]) & (uv0[..., 1] < nb_box[..., None, 3])
            & (in_front & nb_ok)[..., None])
    behind = np.clip(pose0[..., 2] / SELF_OCCL_DEPTH_M, 0, 1)
    p_drop = (DROP_BASE * (REF_H / h[..., None]) ** DROP_SIZE_EXP + OCCL_DROP * occl
              + SELF_OCCL_DROP * behind)
    drop = _episodes(rng, np.clip(p_drop, 0, DROP_MAX), fr(DROP_TAU_S))
    outside = (kp[..., 0] < 0) | (kp[..., 0] >= FRAME_W) | (kp[..., 1] < 0) | (kp[..., 1] >= FRAME_H)
    missing = drop | outside | miss[..., None] | ~pres[..., None]
    bad |= missing

    # unreported joints: last reported position relative to the tracker box (box centre if none)
    bxy, bwh = box_out[..., None, :2], (box_out[..., 2:] - box_out[..., :2])[..., None, :]
    rel = (kp - bxy) / np.where(pres[..., None, None], bwh, 1.0)
    last = np.full((N, NUM_JOINTS, 2), 0.5)
    filled = np.empty_like(rel)
    for t in range(T):
        last = np.where(missing[t][..., None], last, rel[t])
        filled[t] = last
    kp_out = np.where(missing[..., None], bxy + filled * bwh, kp)

    # ---- lifter: input gaps are interpolated in time, so its output there is too ------------
    lin = pose0.copy()
    for n in range(N):
        rows = np.flatnonzero(pres[:, n])
        if rows.size == 0:
            continue
        for j in range(NUM_JOINTS):
            ok = ~missing[rows, n, j]
            if ok.any() and not ok.all():
                for c in range(3):
                    lin[rows[~ok], n, j, c] = np.interp(rows[~ok], rows[ok], pose0[rows[ok], n, j, c])
    bone = lin[..., _CHILD, :] - lin[..., _PARENT, :]
    bone[..., 2] *= rng.uniform(*DEPTH_SHRINK_RANGE, N)[None, :, None]
    limb = bone[..., _LIMB_BONES, :]
    cosz = np.abs(limb[..., 2]) / np.maximum(np.linalg.norm(limb, axis=-1), 1e-6)
    flip = _episodes(rng, FLIP_P * np.exp(-cosz / FLIP_COS) * pres[..., None], fr(FLIP_TAU_S))
    limb[..., 2] = np.where(flip, -limb[..., 2], limb[..., 2])
    bone[..., _LIMB_BONES, :] = limb
    J = np.zeros_like(lin)
    J[..., MID_HIP, :] = lin[..., MID_HIP, :]
    for i, (c, p) in enumerate(BONES):  # BONES lists parents before children
        J[..., c, :] = J[..., p, :] + bone[..., i, :]

    # 2D error relative to the root error, in metres (weak perspective), saturated by the prior
    l3 = np.linalg.norm(pose0[..., _CHILD, :2] - pose0[..., _PARENT, :2], axis=-1).sum(-1)
    l2 = np.linalg.norm(uv0[..., _CHILD, :] - uv0[..., _PARENT, :], axis=-1).sum(-1)
    m_per_px = l3 / np.maximum(l2, 1e-6)
    e = np.where(missing[..., None], 0.0, err2d)
    root_ok = ~(missing[..., R_HIP] | missing[..., L_HIP])
    e = e - np.where(root_ok[..., None], 0.5 * (e[..., R_HIP, :] + e[..., L_HIP, :]), 0.0)[..., None, :]
    e = e * m_per_px[..., None, None]
    e = e / (1.0 + np.linalg.norm(e, axis=-1, keepdims=True) / PROP_SAT_M)
    mix_z = rng.normal(0.0, PROP_Z_SD, (N, 2))
    J[..., :2] += PROP_XY * e
    J[..., 2] += (e * mix_z[None, :, None, :]).sum(-1)
    bad_frac = bad.mean(-1)
    J += (BAD_INPUT_M * bad_frac)[..., None, None] * rng.standard_normal(J.shape)

    # long symmetric window: fast motion is damped; then size pulled toward a mean person
    J = _smooth_time(J, pres[..., None, None].astype(float), max(fr(LIFT_SMOOTH_S), 0.5))
    blen = np.linalg.norm(pose0[..., _CHILD, :] - pose0[..., _PARENT, :], axis=-1)
    bidx = {cp: i for i, cp in enumerate(BONES)}
    legs = sum(blen[..., bidx[cp]] for cp in ((10, 9), (11, 10), (13, 12), (14, 13))) / 2
    proxy = legs + blen[..., bidx[(1, 8)]] + blen[..., bidx[(0, 1)]]
    stature = np.array([np.median(proxy[pres[:, n], n]) / PROXY_FRAC if pres[:, n].any()
                        else MEAN_STATURE_M for n in range(N)])
    stature = np.where(np.isfinite(stature) & (stature > 0.5), stature, MEAN_STATURE_M)
    scale = (1 + STATURE_PULL * (MEAN_STATURE_M / stature - 1)) * np.exp(rng.normal(0, SCALE_SD, N))
    scale /= 1 + BOX_SCALE_LEAK * track_dev[:, 0]
    J = J * scale[None, :, None, None] + LIFT_NOISE_M * rng.standard_normal(J.shape)
    J = J - root_of(J)[..., None, :]

    nan = ~pres
    kp_out[nan] = np.nan
    J[nan] = np.nan
    box_out[nan] = np.nan
    return kp_out, missing, J, box_out
