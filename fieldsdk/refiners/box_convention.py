"""A detector's box convention, measured on a clip against its keypoints and mapped to the training one.

Detectors differ in how far their boxes reach below the feet, above the head and beside the
body. A learned refiner reads the box (its own feature group, and the box-normalised 2D
pose) and takes a box that reaches lower or stands taller than the boxes it was trained on
for a player nearer the camera. The convention can be measured without labels: against the
clip's own 2D keypoints, each player-frame gives three **edge gaps** in units of that
frame's keypoint extent (lowest foot keypoint minus highest head keypoint, in pixels):

* bottom: box bottom minus the lowest foot keypoint;
* top: the highest head keypoint minus the box top;
* side: the mean of the box's reach beyond the leftmost and rightmost keypoints.

Their medians over the clip are its convention; :data:`TRAINING_CONVENTION` is the
simulator's (default ``tight`` boxes, the convention the shipped refiners' training mixtures
are centred on). :func:`match_boxes` moves every box edge by the difference, so the refiner
sees boxes of the convention it knows; keypoints and poses are untouched.

The medians come from a fixed-bin histogram (:class:`GapHistogram`): it adds chunk by chunk
with the same result as the whole clip at once, so a streamed clip is corrected exactly as a
whole-clip run (:mod:`fieldsdk.streaming`), in constant memory.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from fieldsdk.core.data import Observations, Sequence, ordered_xyxy
from fieldsdk.core.joints import FOOT_JOINTS, HEAD_JOINTS

#: the simulator's convention (default ``tight`` boxes): median edge gaps (bottom, top, side) in
#: keypoint extents, measured on 12 simulated clips of 500 frames with the default observations
#: (tests/test_box_convention.py re-measures it on other clips)
TRAINING_CONVENTION: tuple[float, float, float] = (-0.007, 0.053, 0.045)
#: a player-frame's gaps count only when its keypoint extent is at least this many pixels
MIN_EXTENT_PX = 10.0
#: fewer measured player-frames than this: the convention is not estimated (no correction)
MIN_PLAYER_FRAMES = 200
#: histogram range and bin width of the gaps, keypoint extents
GAP_RANGE = (-0.5, 0.5)
GAP_BIN = 0.0005


def keypoint_extent(obs: Observations) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per player-frame ``(foot_v, head_v, x_min, x_max, extent)``, each ``(T, N)`` pixels (NaN where unseen)."""
    kp = np.where(obs.joint_valid[..., None], obs.keypoints_2d, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        foot = np.nanmax(kp[..., list(FOOT_JOINTS), 1], -1)
        head = np.nanmin(kp[..., list(HEAD_JOINTS), 1], -1)
        x_min, x_max = np.nanmin(kp[..., 0], -1), np.nanmax(kp[..., 0], -1)
    ext = foot - head
    ext = np.where(ext >= MIN_EXTENT_PX, ext, np.nan)
    return foot, head, x_min, x_max, ext


def edge_gaps(obs: Observations) -> np.ndarray:
    """Edge gaps ``(T, N, 3)`` (bottom, top, side) in keypoint extents; NaN where not measurable."""
    b = np.asarray(obs.boxes, dtype=np.float64)
    foot, head, x_min, x_max, ext = keypoint_extent(obs)
    return np.stack(((b[..., 3] - foot) / ext, (head - b[..., 1]) / ext,
                     0.5 * ((b[..., 2] - x_max) + (x_min - b[..., 0])) / ext), -1)


class GapHistogram:
    """Counts of edge gaps in fixed bins (:data:`GAP_BIN` over :data:`GAP_RANGE`), one row per edge.

    Adding chunks in any order gives the same counts as adding the whole clip, so the median
    does not depend on how a clip was split. Gaps beyond the range count in its end bins.
    """

    def __init__(self) -> None:
        n = int(round((GAP_RANGE[1] - GAP_RANGE[0]) / GAP_BIN))
        self.counts = np.zeros((3, n), dtype=np.int64)

    def add(self, gaps: np.ndarray) -> None:
        """Add gaps ``(..., 3)`` (non-finite entries ignored)."""
        g = np.asarray(gaps, dtype=np.float64).reshape(-1, 3)
        n = self.counts.shape[1]
        for k in range(3):
            x = g[:, k][np.isfinite(g[:, k])]
            idx = np.clip(np.floor((x - GAP_RANGE[0]) / GAP_BIN).astype(np.int64), 0, n - 1)
            self.counts[k] += np.bincount(idx, minlength=n)

    @property
    def count(self) -> int:
        """Player-frames whose bottom gap was measured."""
        return int(self.counts[0].sum())

    def median(self) -> np.ndarray:
        """``(3,)`` the median of each edge's gaps (bin centres; NaN where none)."""
        out = np.full(3, np.nan)
        for k in range(3):
            c = np.cumsum(self.counts[k])
            if c[-1]:
                out[k] = GAP_RANGE[0] + (int(np.searchsorted(c, 0.5 * c[-1])) + 0.5) * GAP_BIN
        return out


@dataclass(frozen=True)
class BoxConvention:
    """A clip's measured box convention and the edge offsets that map it to the training one."""

    measured: tuple[float, float, float]      #: median gaps (bottom, top, side), keypoint extents
    player_frames: int                        #: player-frames it was measured on

    @property
    def estimated(self) -> bool:
        """Whether enough player-frames were measured to correct anything."""
        return self.player_frames >= MIN_PLAYER_FRAMES and bool(np.isfinite(self.measured).all())

    @property
    def offsets(self) -> np.ndarray:
        """``(3,)`` how far to move the bottom edge down, the top edge up and each side outwards
        (keypoint extents); zeros when not estimated."""
        if not self.estimated:
            return np.zeros(3)
        return np.asarray(TRAINING_CONVENTION) - np.asarray(self.measured)

    @classmethod
    def of_histogram(cls, hist: GapHistogram) -> "BoxConvention":
        return cls(tuple(float(x) for x in hist.median()), hist.count)

    @classmethod
    def of_observations(cls, obs: Observations) -> "BoxConvention":
        """The convention of a whole clip's observations."""
        hist = GapHistogram()
        hist.add(edge_gaps(obs))
        return cls.of_histogram(hist)


def match_boxes(obs: Observations, convention: BoxConvention) -> Observations:
    """``obs`` with every box edge moved by ``convention.offsets`` (times each player-frame's
    keypoint extent; where that is not measured, times the box height over ``1 + bottom + top``
    of the measured convention). Unchanged when the convention was not estimated."""
    d = convention.offsets
    if not d.any():
        return obs
    b = np.array(obs.boxes, dtype=np.float64)
    ext = keypoint_extent(obs)[4]
    h = b[..., 3] - b[..., 1]
    scale = np.where(np.isfinite(ext), ext, h / (1.0 + convention.measured[0] + convention.measured[1]))
    moved = ordered_xyxy(b + np.stack((-d[2] * scale, -d[1] * scale, d[2] * scale, d[0] * scale), -1))
    return Observations.model_construct(boxes=moved, keypoints_2d=obs.keypoints_2d, pose_3d=obs.pose_3d,
                                        joint_valid=obs.joint_valid, invalid=obs.invalid)


def matched_sequence(seq: Sequence, convention: BoxConvention | None = None) -> Sequence:
    """``seq`` with its boxes mapped to the training convention (``convention``: the clip's, measured
    on ``seq`` itself when not given)."""
    conv = convention or BoxConvention.of_observations(seq.observations)
    return seq.model_copy(update={"observations": match_boxes(seq.observations, conv)})
