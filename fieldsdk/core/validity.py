"""Why a player-frame has no answer. Codes travel as ``uint8`` arrays ``(T, N)``."""

from __future__ import annotations

from enum import IntEnum

import numpy as np


class Invalid(IntEnum):
    """Reason codes; ``OK`` (0) means valid. Codes are only ever appended (files store them).

    When several apply the earliest stage's wins (observation, then initializer, then
    refiner); within a stage, the order it combines them in.
    """

    OK = 0
    ABSENT = 1            #: no box: the track is not in view in this frame
    NON_FINITE = 2        #: NaN/inf in the observation needed by the stage
    NO_FOOT = 3           #: no valid ankle/heel/toe keypoint to cast a ray from
    UNDISTORT_FAILED = 4  #: the distortion could not be inverted at that pixel
    RAY_PARALLEL = 5      #: the ray is (nearly) parallel to the pitch plane: its hit would lie > 1 km away
    BEHIND_CAMERA = 6     #: the ray meets the pitch plane behind the camera
    NO_SCALE = 7          #: box-height: too few keypoints or zero extent to measure size
    REFINER = 8           #: the refiner had no valid input for this frame, or it (or the smoother) gave no usable answer: non-finite, or > 10 m from the initial root
    BAD_BOX = 9           #: the box holds inf, is partly NaN, has negative size or no area, or is out of range
    BAD_KEYPOINTS = 10    #: a 2D keypoint holds inf or lies more than an image size outside the image
    BAD_POSE_3D = 11      #: the relative pose holds inf, or is no person's (a joint 3 m out, or all within 1 cm)
    NO_POSE_3D = 12       #: a player in view without a relative 3D pose (all NaN, or no hip to centre it on)
    IMPLAUSIBLE = 13      #: the root lies where no player stands: more than 1 m below the pitch or 5 m above it
    DUPLICATE_TRACK = 14  #: the same box and 2D keypoints as an earlier track in this frame (a tracker's duplicate): answered once, there


def combine(*codes: np.ndarray) -> np.ndarray:
    """First non-OK code per element, in argument order."""
    out = np.zeros_like(codes[0], dtype=np.uint8)
    for c in codes:
        out = np.where(out == 0, c, out).astype(np.uint8)
    return out


def count(codes: np.ndarray) -> dict[str, int]:
    """``{reason name: count}`` for every reason present (including OK)."""
    values, counts = np.unique(np.asarray(codes, dtype=np.uint8), return_counts=True)
    return {Invalid(int(v)).name: int(c) for v, c in zip(values, counts)}
