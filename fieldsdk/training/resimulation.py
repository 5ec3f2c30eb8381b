"""Re-simulation: the user's own clips seen again through the simulator's observation models.

``fieldsdk adapt --method simulate`` fine-tunes on simulated clips whose observation model
matches the user's. With ``motion = "simulator"`` those clips have the simulator's play and
body motion on the user's camera rigs; where the user's players move otherwise (motion
capture, real matches) the fine-tune learns from motion the clips do not have
(docs/adaptation.md: no gain on real rigs with motion capture). ``motion = "clips"`` uses the
clips' own motion instead, as the source pipeline estimates it:

1. the source pipeline (its initializer, the source refiner, the ``rts`` smoother) places
   every player of every clip in the world (:func:`estimated_motion`);
2. that estimate, its short gaps filled and smoothed along each track, is taken as the
   truth: the clip's exact cameras see it and the matched observation model corrupts it
   (:func:`resimulate`, through :func:`fieldsdk.synth.observe.observe`);
3. the refiner is fine-tuned to recover that truth from those observations.

The labels are the estimate, not the players' real positions; what the fine-tune learns is
how the matched observation errors displace a root, on the clips' motion, players, cameras
and visibility, which a wrong estimate does not change much (a player 20 cm off is still a
player moving that way, seen from that camera).

Measured on simulator data (docs/adaptation.md, "The clips' own motion"): worse than the
simulator's motion on real rigs with motion capture (+1.1 cm, a depth bias learnt), so
``motion = "simulator"`` is the default; the estimate carries the upstream's own errors, which
the matched observation model then adds a second time.
"""

from __future__ import annotations

import numpy as np

from fieldsdk.core.data import Sequence, pose_root
from fieldsdk.core.errors import InputError
from fieldsdk.core.joints import NUM_JOINTS, foot_clearance
from fieldsdk.smoothing.flights import running_window
from fieldsdk.synth.config import NoiseConfig, VisibilityConfig
from fieldsdk.synth.observe import observe
from fieldsdk.synth.scene import rng_streams

#: interior gaps of a joint's track up to this many seconds are filled by linear interpolation
MAX_GAP_S = 0.24
#: the estimate is smoothed along each track with a Gaussian of this many seconds (σ)
SMOOTH_S = 0.03
#: the feet are put on the pitch by the lowest foot height within this many seconds either side
GROUND_HALF_WINDOW_S = 0.5
#: ... at this quantile (%) of the lowest foot's heights in the window
GROUND_QUANTILE = 10.0


def _fill_gaps(x: np.ndarray, max_gap: int) -> np.ndarray:
    """Interior NaN runs of at most ``max_gap`` frames of ``x`` ``(T, C)`` interpolated linearly, per column."""
    out = x.copy()
    T = x.shape[0]
    t = np.arange(T)
    for c in range(x.shape[1]):
        ok = np.isfinite(x[:, c])
        if ok.all() or ok.sum() < 2:
            continue
        idx = np.nonzero(ok)[0]
        filled = np.interp(t, idx, x[idx, c])
        # length of the NaN run each frame belongs to, and whether it is interior
        prev = np.maximum.accumulate(np.where(ok, t, -1))
        nxt = np.minimum.accumulate(np.where(ok, t, T)[::-1])[::-1]
        fill = ~ok & (prev >= 0) & (nxt < T) & (nxt - prev - 1 <= max_gap)
        out[fill, c] = filled[fill]
    return out


def _smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    """``x`` ``(T, C)`` smoothed along time with a Gaussian of ``sigma`` frames, NaN-aware (normalised)."""
    if sigma <= 0:
        return x
    r = int(np.ceil(3 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    ok = np.isfinite(x)
    v = np.where(ok, x, 0.0)
    num = np.apply_along_axis(lambda a: np.convolve(a, k, mode="same"), 0, v)
    den = np.apply_along_axis(lambda a: np.convolve(a, k, mode="same"), 0, ok.astype(float))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(ok, num / den, np.nan)


def _hold_nearest(x: np.ndarray, where: np.ndarray) -> np.ndarray:
    """NaN rows of ``x`` ``(T, C)`` at frames ``where`` ``(T,)`` set to the nearest finite row in time, per column."""
    out = x.copy()
    T = x.shape[0]
    t = np.arange(T)
    for c in range(x.shape[1]):
        ok = np.isfinite(x[:, c])
        if not ok.any() or ok.all():
            continue
        idx = np.nonzero(ok)[0]
        pos = np.clip(np.searchsorted(idx, t), 1, len(idx) - 1) if len(idx) > 1 else np.zeros(T, int)
        near = idx[pos] if len(idx) == 1 else np.where(np.abs(idx[pos] - t) < np.abs(idx[pos - 1] - t),
                                                      idx[pos], idx[pos - 1])
        fill = ~ok & where
        out[fill, c] = x[near[fill], c]
    return out


def _ground_shift(track: np.ndarray, has: np.ndarray, half_window: int) -> np.ndarray:
    """``(T,)`` vertical shift that puts the track ``(T, 25, 3)``'s feet on the pitch: the lowest foot joint's
    height at its ``GROUND_QUANTILE`` % quantile within ``half_window`` frames either side (a player stands on
    the pitch in a good part of any second: runs' and jumps' flights are shorter; a quantile rather than
    the lowest value, which the estimate's jitter would pull down), smoothed over that window; 0 where unknown."""
    with np.errstate(invalid="ignore"):
        low = np.where(has, foot_clearance(track), np.nan)
    if not np.isfinite(low).any():
        return np.zeros(len(track))
    # all-NaN windows give NaN (no shift there)
    low_q = running_window(low[:, None], half_window, lambda w, axis: np.nanpercentile(w, GROUND_QUANTILE, axis=axis))
    base = _smooth(low_q, half_window / 2)[:, 0]
    return np.where(np.isfinite(base), base, 0.0)


def estimated_motion(joints_world: np.ndarray, fps: float = 50.0, *, max_gap_s: float = MAX_GAP_S,
                     smooth_s: float = SMOOTH_S, ground: bool = True,
                     ground_half_window_s: float = GROUND_HALF_WINDOW_S) -> tuple[np.ndarray, np.ndarray]:
    """A pipeline's world joints ``(T, N, 25, 3)`` (NaN where invalid) made into a motion to re-simulate.

    Per player: the root (:func:`~fieldsdk.core.data.pose_root`) is interpolated over interior gaps
    of at most ``max_gap_s`` seconds; each joint's offset from it likewise, and where a joint stays
    missing in a frame that has a root, its offset is held from the nearest frame that has it. With
    ``ground``, the skeleton is moved vertically so that its lowest foot joint's lowest height within
    ``ground_half_window_s`` either side (:func:`_ground_shift`) lies on the
    pitch: a root estimated too far or a lifter's legs too long sink or lift the feet, and a
    re-simulated clip whose feet float or sink would teach the refiner a ground-point error real clips
    do not have; flights shorter than the window keep their height.
    The track is smoothed (Gaussian, ``smooth_s``) before that. ``fps``: the clip's frame rate. Returns the joints, NaN outside the kept
    player-frames, and ``(T, N)`` the player-frames kept (those with a root).
    """
    j = np.asarray(joints_world, dtype=float)
    if j.ndim != 4 or j.shape[2:] != (NUM_JOINTS, 3):
        raise InputError(f"world joints must be (T, N, {NUM_JOINTS}, 3), got {j.shape}", field="joints_world")
    T, N = j.shape[:2]
    max_gap, sigma = int(round(max_gap_s * fps)), smooth_s * fps
    ground_half_window = max(1, int(round(ground_half_window_s * fps)))
    out = np.full_like(j, np.nan)
    with np.errstate(invalid="ignore"):
        roots = pose_root(j)                                              # (T, N, 3)
    for n in range(N):
        root = _fill_gaps(roots[:, n], max_gap)
        has = np.isfinite(root).all(-1)
        if not has.any():
            continue
        off = _fill_gaps((j[:, n] - roots[:, n, None, :]).reshape(T, NUM_JOINTS * 3), max_gap)
        off = _hold_nearest(off, has)
        track = _smooth((root[:, None, :] + off.reshape(T, NUM_JOINTS, 3)).reshape(T, -1), sigma)
        track = track.reshape(T, NUM_JOINTS, 3)
        if ground:
            track[..., 2] -= _ground_shift(track, has, ground_half_window)[:, None]
        out[:, n] = track
    seen = np.isfinite(out).all(axis=(2, 3))
    out[~seen] = np.nan
    return out, seen


def resimulate(seq: Sequence, joints: np.ndarray, seen: np.ndarray, noise: NoiseConfig, seed: int, *,
               name: str | None = None) -> Sequence:
    """``seq``'s players, moving as ``joints`` ``(T, N, 25, 3)`` (where ``seen``), observed again through
    ``seq``'s cameras with the observation model ``noise``; the joints are the new clip's ground truth."""
    seen_obs = observe(joints, seq.cameras, VisibilityConfig(), noise, float(seq.fps), rng_streams(seed), seen=seen)
    idx = seen_obs.idx
    ids = list(seq.player_ids) if seq.player_ids is not None else [f"P{n:02d}" for n in range(joints.shape[1])]
    return Sequence(
        name=name or f"{seq.name}-resim-{seed}", fps=seq.fps, cameras=seen_obs.cameras,
        observations=seen_obs.observations,
        joints_world_gt=np.where(seen_obs.present[..., None, None], seen_obs.joints, np.nan),
        pitch_points=seq.pitch_points, player_ids=[ids[i] for i in idx],
        source=f"fieldsdk re-simulation of '{seq.name}' (seed {seed}; truth = the source pipeline's estimate)")
