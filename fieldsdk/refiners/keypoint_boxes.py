"""Boxes read off the 2D keypoints, so that no detector's box convention reaches a refiner.

A detector's box is a second, convention-laden observation of the player: how much headroom,
how far below the feet, how it lags (a tracker's Kalman estimate). A refiner trained on one
convention reads another as a change of distance (docs/accuracy.md, "A second held-out
observation model": blind2's boxes alone cost the shipped TCN +2.4 cm). The **keypoint box**
is the extent of the player-frame's observed keypoints, ``[min u, min v, max u, max v]``,
its four edges each the median over ``window`` frames of the same track (a keypoint outlier
in one frame moves it little), so that the box-normalised 2D pose and the box features say
the same thing whatever detector produced the boxes. Where a player is present but has no
observed keypoint, the detector's box is kept; where absent, NaN as before.

Shapes: ``T`` frames, ``N`` players. The median of a frame reads ``window // 2`` frames each
side, so a chunk of a streamed clip with at least that much context on each side gets the
whole-clip answer (the refiners' context is 41 frames or more).
"""

from __future__ import annotations

import warnings

import numpy as np

from fieldsdk.core.data import Observations, Sequence

__all__ = ["KEYPOINT_BOX_WINDOW", "keypoint_boxes", "with_keypoint_boxes"]

#: frames of the temporal median of each edge (odd; 1: the frame's own extent)
KEYPOINT_BOX_WINDOW = 9
#: a keypoint box narrower or lower than this (px: one keypoint, or a line of them) gives way to the detector's
MIN_EXTENT_PX = 2.0


def keypoint_boxes(obs: Observations, window: int = KEYPOINT_BOX_WINDOW) -> np.ndarray:
    """``(T, N, 4)`` float64 XYXY boxes from the observed keypoints of ``obs``.

    Each edge is the extent of the player-frame's valid keypoints (``obs.joint_valid``), then
    the NaN-ignoring median over ``window`` frames centred on it (fewer at the clip's ends);
    present player-frames without a valid keypoint, or whose keypoints span less than
    :data:`MIN_EXTENT_PX` either way, keep the detector's box; absent ones are NaN. ``window``
    must be odd and positive.
    """
    if window < 1 or window % 2 == 0:
        raise ValueError(f"window must be an odd number of frames >= 1, not {window}")
    kp = np.asarray(obs.keypoints_2d, dtype=np.float64)
    ok = obs.joint_valid
    u = np.where(ok, kp[..., 0], np.nan)
    v = np.where(ok, kp[..., 1], np.nan)
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)           # all-NaN slices: NaN, as wanted
        box = np.stack((np.nanmin(u, -1), np.nanmin(v, -1), np.nanmax(u, -1), np.nanmax(v, -1)), -1)
        if window > 1 and len(box) > 1:
            h = window // 2
            pad = np.full((h,) + box.shape[1:], np.nan)
            padded = np.concatenate((pad, box, pad))
            view = np.lib.stride_tricks.sliding_window_view(padded, window, axis=0)   # (T, N, 4, window)
            smooth = np.nanmedian(view, axis=-1)
            box = np.where(np.isfinite(box), smooth, np.nan)
    present = obs.present
    detector = np.asarray(obs.boxes, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        sized = (box[..., 2] - box[..., 0] >= MIN_EXTENT_PX) & (box[..., 3] - box[..., 1] >= MIN_EXTENT_PX)
    keep = present & ~sized                             # no keypoint, or one point / a line: the detector's box
    box[keep] = detector[keep]
    box[~present] = np.nan
    return box


def with_keypoint_boxes(seq: Sequence, window: int = KEYPOINT_BOX_WINDOW) -> Sequence:
    """``seq`` with its boxes replaced by :func:`keypoint_boxes` (the other arrays, the codes and
    the warnings given shared: the boxes are finite with positive size exactly where the player is
    present, so nothing there is to check again)."""
    o = seq.observations
    obs = o.model_copy(update={"boxes": keypoint_boxes(o, window)})
    return seq.model_copy(update={"observations": obs})
