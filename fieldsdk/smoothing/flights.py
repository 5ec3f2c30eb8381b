"""Flight lifting: a refined track that bumps away from the camera is a player in the air.

Whatever put a root on the pitch plane's side of the truth — ray–ground's contact
assumption, or a refiner that undid only part of it — an airborne player's root error
has one sign: too far along the line of sight (the foot's ray meets the pitch behind
the player), for as long as the flight lasts, then back. A grounded player cannot do
that: a 1 m excursion out and back within half a second needs tens of m/s^2. So the
same test :mod:`~fieldsdk.initializers.contact_aware` runs on ray–ground hits
(:func:`detect_airborne`, numpy only) runs here on the refined roots, before the smoother:
the horizontal distance ``s(t)`` from the camera centre to each root, a robust local-line
baseline ``b(t)`` (refitted without the frames high above it), and frames whose smoothed
excess ``s - b`` stays above ``k`` times the track's robust noise (and a floor in metres)
are flights. Their roots move along the line
from the camera centre through them, to the horizontal distance ``b``: the image position
of the root is kept and the root rises by what its depth loses.

Measured on simulator data (docs/accuracy.md, "Airborne players"): after the shipped TCN it
halves the airborne error of the hardest held-out family set and leaves the others within
a few millimetres. Settings are in seconds, so one configuration serves every frame rate.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

__all__ = ["CUT_JUMP_M", "CUT_SPEED_M_S", "FlightParams", "camera_spans", "detect_airborne", "lift_flights",
           "running_window"]

#: A camera centre that moves farther than ``max(CUT_JUMP_M, CUT_SPEED_M_S / fps)`` between two
#: frames is a cut to another camera (a broadcast camera pans, tilts and zooms about a fixed centre;
#: a moving one does not reach 20 m/s): every ground distance jumps there, which is no flight.
CUT_JUMP_M = 1.0
CUT_SPEED_M_S = 20.0


def running_window(x: np.ndarray, half: int, fn) -> np.ndarray:
    """``fn`` (nan-aware reducer over the last axis) over a centred window of ``2*half+1`` along axis 0.

    ``x`` ``(T, N)``; edges are padded with NaN so the windows shrink there.
    """
    pad = np.pad(x, ((half, half), (0, 0)), constant_values=np.nan)
    win = sliding_window_view(pad, 2 * half + 1, axis=0)           # (T, N, W)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return fn(win, axis=-1)


def _segment_windows(valid: np.ndarray, half: int) -> tuple[np.ndarray, np.ndarray]:
    """Frame windows ``[lo, hi)`` ``(T, N)`` of :func:`_local_line`: centred, ``2*half+1`` frames, shifted
    inward at a track segment's ends so that they keep that width where the segment has it.

    A segment is a run of valid frames with no gap longer than ``half`` (a longer gap leaves one
    side of a window empty, as a track's end does). Near an end a centred window would shrink to
    its inner half; a flight there (a track that starts or ends in the air, or a jump before an
    occlusion) would then make up most of the fit and hide itself. Invalid frames keep the centred
    window clipped to the clip (their baseline is never used).
    """
    T, N = valid.shape
    t = np.broadcast_to(np.arange(T)[:, None], (T, N))
    last = np.maximum.accumulate(np.where(valid, t, -1), axis=0)                 # last valid frame <= t
    before = np.concatenate((np.full((1, N), -1), last[:-1]), axis=0)           # ... < t
    nxt = np.minimum.accumulate(np.where(valid, t, T)[::-1], axis=0)[::-1]      # next valid frame >= t
    after = np.concatenate((nxt[1:], np.full((1, N), T)), axis=0)               # ... > t
    starts = valid & ((before < 0) | (t - before > half))
    ends = valid & ((after >= T) | (after - t > half))
    seg_lo = np.maximum.accumulate(np.where(starts, t, -1), axis=0)             # the segment's first frame
    seg_hi = np.minimum.accumulate(np.where(ends, t, T)[::-1], axis=0)[::-1]     # ... and its last
    lo = np.maximum(t - half, seg_lo)
    hi = np.minimum(t + half, seg_hi)
    hi = np.where(lo == seg_lo, np.minimum(seg_lo + 2 * half, seg_hi), hi)
    lo = np.where(hi == seg_hi, np.maximum(seg_hi - 2 * half, seg_lo), lo)
    lo = np.where(valid, lo, np.clip(t - half, 0, T))
    hi = np.where(valid, hi + 1, np.clip(t + half + 1, 0, T))
    return lo, hi


def _local_line(s: np.ndarray, w: np.ndarray, half: int) -> np.ndarray:
    """Weighted local linear fit of ``s`` ``(T, N)`` over a window of ``2*half+1`` frames, evaluated at each frame.

    ``w`` ``(T, N)`` are 0/1 weights (0 where ``s`` is NaN or rejected). The window is centred,
    and shifted inward at a track segment's ends (:func:`_segment_windows`), so a straight run
    stays straight up to the edges (a running median would bend there) and a flight at an end
    does not make up most of its own baseline. Windows over short gaps fit the points they have.
    Frames whose window holds fewer than 3 points, or no spread in time, are NaN.
    """
    T, N = s.shape
    tau = np.arange(T, dtype=np.float64)[:, None]
    x = np.where(w > 0, s, 0.0)
    lo, hi = _segment_windows(np.isfinite(s), half)

    def wsum(a):
        c = np.concatenate((np.zeros((1, N)), np.cumsum(a, axis=0)), axis=0)
        return np.take_along_axis(c, hi, axis=0) - np.take_along_axis(c, lo, axis=0)

    S0, S1, S2 = wsum(w), wsum(w * tau), wsum(w * tau * tau)
    Y0, Y1 = wsum(w * x), wsum(w * tau * x)
    det = S0 * S2 - S1 * S1
    ok = (S0 >= 3) & (det > 1e-9 * np.maximum(S0, 1) ** 3)
    safe = np.where(ok, det, 1.0)
    slope = (S0 * Y1 - S1 * Y0) / safe
    icpt = (Y0 - slope * S1) / np.where(ok, S0, 1.0)
    return np.where(ok, icpt + slope * tau, np.nan)


def camera_spans(centers: np.ndarray, fps: float) -> list[slice]:
    """The frame spans ``[a, b)`` between camera cuts (:data:`CUT_JUMP_M`) of camera centres ``(T, 3)``."""
    step = np.linalg.norm(np.diff(np.asarray(centers, dtype=np.float64), axis=0), axis=-1)
    cuts = (np.flatnonzero(~(step <= max(CUT_JUMP_M, CUT_SPEED_M_S / fps))) + 1).tolist()
    edges = [0, *cuts, len(centers)]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]


def detect_airborne(
    s: np.ndarray, *, baseline_half_window: int = 30, smooth_half_window: int = 6,
    k_sigma: float = 3.0, min_excess_m: float = 0.35, min_frames: int = 5, iterations: int = 3,
    spans: list[slice] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Airborne frames from the ground-distance series of each track.

    The baseline is a robust local line: fitted over ``2 * baseline_half_window + 1`` frames,
    then refitted ``iterations - 1`` times without the frames that sit high above it (a jump
    only ever pushes ``s`` up), so a jump neither drags the baseline up nor hides itself.

    Args:
        s: ``(T, N)`` ground distance of the ray–ground hit from the camera (m), NaN invalid.
        baseline_half_window: half width (frames) of the baseline fit; longer than a jump.
        smooth_half_window: half width (frames) of the running mean of the excess.
        k_sigma: threshold in units of the track's robust noise of the smoothed excess.
        min_excess_m: threshold floor in metres.
        min_frames: shortest run of frames that counts as an airborne episode.
        iterations: baseline fits (the first uses every valid frame).
        spans: frame spans seen by one camera each (:func:`camera_spans`), detected apart: ``s`` is
            measured from the camera, and a cut moves all of it at once. None: one camera.

    Returns:
        ``airborne`` ``(T, N)`` bool, ``baseline`` ``(T, N)`` and the smoothed excess ``(T, N)``.
    """
    if spans is not None and len(spans) > 1:
        kw = dict(baseline_half_window=baseline_half_window, smooth_half_window=smooth_half_window,
                  k_sigma=k_sigma, min_excess_m=min_excess_m, min_frames=min_frames, iterations=iterations)
        parts = [detect_airborne(s[sp], **kw) for sp in spans]
        return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))
    valid = np.isfinite(s)
    w = valid.astype(np.float64)
    for it in range(iterations):
        baseline = _local_line(s, w, baseline_half_window)
        excess = s - baseline
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            smooth = running_window(excess, smooth_half_window, np.nanmean)
            if it == 0:  # the track's noise level, measured once from the whole track
                med = np.nanmedian(smooth, axis=0, keepdims=True)
                mad = np.nanmedian(np.abs(smooth - med), axis=0, keepdims=True) * 1.4826
                thr = np.maximum(k_sigma * np.nan_to_num(mad, nan=np.inf), min_excess_m)
        high = np.nan_to_num(smooth, nan=0.0) > thr
        w = (valid & ~(running_window(high.astype(float), smooth_half_window, np.nanmax) > 0)).astype(np.float64)
    candidate = np.nan_to_num(smooth, nan=0.0) > thr
    airborne = candidate & _long_runs(candidate, min_frames) & valid
    return airborne, baseline, smooth


def _long_runs(mask: np.ndarray, min_len: int) -> np.ndarray:
    """Keep the True runs of ``mask`` ``(T, N)`` along axis 0 that are at least ``min_len`` long."""
    T, N = mask.shape
    m = np.concatenate((np.zeros((1, N), bool), mask, np.zeros((1, N), bool)), axis=0).astype(np.int8)
    d = np.diff(m, axis=0)                                         # +1 at starts, -1 after ends
    out = np.zeros_like(mask)
    starts_t, starts_n = np.nonzero(d == 1)
    ends_t, ends_n = np.nonzero(d == -1)
    # nonzero is row-major: sort both by (player, time) so starts and ends pair up
    o1, o2 = np.lexsort((starts_t, starts_n)), np.lexsort((ends_t, ends_n))
    for a, b, n in zip(starts_t[o1], ends_t[o2], starts_n[o1]):
        if b - a >= min_len:
            out[a:b, n] = True
    return out


@dataclass(frozen=True)
class FlightParams:
    """Settings of :func:`lift_flights` (chosen on the validation clips, docs/accuracy.md)."""

    k_sigma: float = 4.0            #: threshold in units of the track's robust noise of the smoothed excess
    min_excess_m: float = 0.25      #: threshold floor (metres)
    window_s: float = 0.4           #: half width of the baseline's local line; longer than a jump's flight
    smooth_s: float = 0.06          #: half width of the running mean of the excess
    min_duration_s: float = 0.1     #: shortest flight

    def frames(self, fps: float) -> dict:
        """The :func:`detect_airborne` keywords at ``fps``."""
        return {"baseline_half_window": max(3, int(round(self.window_s * fps))),
                "smooth_half_window": max(0, int(round(self.smooth_s * fps))),
                "min_frames": max(1, int(round(self.min_duration_s * fps))),
                "k_sigma": self.k_sigma, "min_excess_m": self.min_excess_m}


def lift_flights(world: np.ndarray, valid: np.ndarray, centers: np.ndarray, fps: float,
                 params: FlightParams = FlightParams()) -> tuple[np.ndarray, np.ndarray]:
    """World roots ``(T, N, 3)`` with the flights lifted, and the flight mask ``(T, N)``.

    ``world`` ``(T, N, 3)`` metres (anything where not ``valid``), ``valid`` ``(T, N)``,
    ``centers`` ``(T, 3)`` the camera centres. A flight frame's root ``X`` becomes
    ``C + (b / s) (X - C)``; every other frame is returned unchanged (the same values).
    """
    valid = valid & np.isfinite(world).all(-1)
    rel = world - centers[:, None, :]
    s = np.where(valid, np.hypot(rel[..., 0], rel[..., 1]), np.nan)
    flight, base, _ = detect_airborne(s, spans=camera_spans(centers, fps), **params.frames(fps))
    flight &= np.isfinite(base) & (s > 0)
    frac = np.where(flight, np.clip(base / np.where(flight, s, 1.0), 0.0, 1.0), 1.0)
    lifted = np.where(flight[..., None], centers[:, None, :] + frac[..., None] * rel, world)
    return lifted, flight
