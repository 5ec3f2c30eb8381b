"""The typed data model: a sequence (one clip) of cameras and player observations.

Arrays live inside pydantic models as numpy arrays. Shapes use ``T`` frames, ``N`` player
tracks and ``J = 25`` BODY_25 joints. Missing values are NaN. Structural problems (shapes,
cameras) raise :class:`~fieldsdk.core.errors.InputError` naming the field, frame and player
at fault; bad *values* of one player-frame mark it invalid
(:mod:`fieldsdk.core.observations`). The cameras are :mod:`fieldsdk.core.cameras`', the
observations :mod:`fieldsdk.core.observations`', the pose arrays' helpers
:mod:`fieldsdk.core.poses`'; all are re-exported here, the data model's one import.

Conventions (also in ``docs/concepts.md``):

* world: metres, origin at the pitch centre, x along the length, y across, z up, pitch z = 0;
* camera: OpenCV axes (x right, y down, z forward), ``X_cam = R X_world + t``;
* distortion: radial on normalised coordinates, ``x_d = x (1 + k1 r^2 + k2 r^4)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import Field, field_validator, model_validator

from fieldsdk.core.arrays import ArrayModel, as_array, check_shape, first_bad
from fieldsdk.core.cameras import Cameras  # noqa: F401  (the data model's cameras, re-exported)
from fieldsdk.core.errors import InputError
from fieldsdk.core.joints import NUM_JOINTS
from fieldsdk.core.observations import Observations  # noqa: F401  (re-exported)
from fieldsdk.core.poses import CENTRED_TOL, pose_root, pose_up_axis, recentre_pose  # noqa: F401  (re-exported)
from fieldsdk.core.validity import Invalid
from fieldsdk.core.values import implausible_poses, keypoints_out_of_range, out_of_range
from fieldsdk.core.values import strict_values  # noqa: F401  (re-exported)

#: the highest frame rate a clip may declare (broadcast video runs at 25-60 fps, high-speed cameras at a few
#: hundred); beyond it the value is a mistake (e.g. a timestamp), and the smoothers' per-second settings
#: would become arrays of absurd size
MAX_FPS = 1000.0
#: characters a sequence name may not hold: it names output files and submission keys
SEQUENCE_NAME_FORBIDDEN = "/\\\0"


def is_safe_sequence_name(name: str) -> bool:
    """Non-empty, no path separator or NUL, not ``.`` or ``..``: usable as a file name and a key."""
    return bool(name) and name not in (".", "..") and not any(ch in name for ch in SEQUENCE_NAME_FORBIDDEN)


def check_unique_ids(ids: list[str] | None, file: str | None = None) -> None:
    """Every track has its own id (outputs and exports name their columns by it); else an InputError
    naming the id and both tracks."""
    first: dict[str, int] = {}
    for i, pid in enumerate(ids or ()):
        if pid in first:
            raise InputError(f"player id '{pid}' is given twice, to tracks {first[pid]} and {i}; "
                             "expected one distinct id per track", file=file, field="player_ids")
        first[pid] = i


def ordered_xyxy(boxes: np.ndarray) -> np.ndarray:
    """XYXY boxes ``(*, 4)`` with each pair of edges in order (``x1 <= x2``, ``y1 <= y2``)."""
    return np.concatenate((np.minimum(boxes[..., :2], boxes[..., 2:]), np.maximum(boxes[..., :2], boxes[..., 2:])), -1)


#: the farthest a ground-truth joint may lie from the pitch centre (metres): the pitch is 105 x 68 m
MAX_WORLD_M = 1000.0


class Sequence(ArrayModel):
    """One clip: T frames of N player tracks seen by a calibrated camera.

    ``joints_world_gt`` ``(T, N, 25, 3)`` (world metres, NaN absent) is optional ground truth.
    ``pitch_points`` ``(P, 3)`` are world points on the pitch markings (optional).
    """

    name: str
    fps: float = Field(50.0, ge=1, le=MAX_FPS, allow_inf_nan=False)
    cameras: Cameras
    observations: Observations
    joints_world_gt: np.ndarray | None = None
    pitch_points: np.ndarray | None = None
    player_ids: list[str] | None = None
    source: str | None = None

    @field_validator("joints_world_gt", "pitch_points", mode="before")
    @classmethod
    def _to_float(cls, v: Any, info) -> np.ndarray | None:
        return None if v is None else as_array(v, info.field_name)

    @model_validator(mode="after")
    def _check(self) -> "Sequence":
        if not is_safe_sequence_name(self.name):
            raise InputError(f"sequence name {self.name!r} must be non-empty and hold no path "
                             "separator (it names output files)", field="name")
        T, N = self.observations.shape
        if self.cameras.num_frames != T:
            hint = "; a static camera is given once per frame (repeat it)" if self.cameras.num_frames == 1 else ""
            raise InputError(f"cameras have {self.cameras.num_frames} frames, observations {T}{hint}",
                             field="cameras")
        if self.joints_world_gt is not None:
            gt = as_array(self.joints_world_gt, "joints_world_gt")
            check_shape(gt, "joints_world_gt", (T, N, NUM_JOINTS, 3), f"(T={T}, N={N}, 25, 3)")
            if np.isinf(gt).any():
                f, p = first_bad(np.isinf(gt))[:2]
                raise InputError("expected finite values or NaN, got inf", field="joints_world_gt",
                                 frame=f, player=p)
            with np.errstate(invalid="ignore"):
                far = np.abs(gt) > MAX_WORLD_M
            if far.any():                  # no player stands a kilometre from the pitch: another unit
                f, p = first_bad(far)[:2]
                raise InputError(f"a joint lies {float(np.nanmax(np.abs(gt))):.4g} m from the pitch centre; expected "
                                 f"world metres (within {MAX_WORLD_M:g} m): given in millimetres or centimetres?",
                                 field="joints_world_gt", frame=f, player=p)
            self.joints_world_gt = gt
        if self.pitch_points is not None:
            pp = as_array(self.pitch_points, "pitch_points")
            check_shape(pp, "pitch_points", (None, 3), "(P, 3)")
            if not np.isfinite(pp).all():
                raise InputError(f"expected finite points, got NaN/inf in row {first_bad(~np.isfinite(pp))[0]}",
                                 field="pitch_points")
            self.pitch_points = pp
        if self.player_ids is not None and len(self.player_ids) != N:
            raise InputError(f"{len(self.player_ids)} ids for {N} player tracks", field="player_ids")
        check_unique_ids(self.player_ids)
        self._check_box_range()
        self.observations._pose_axes = pose_up_axis(self.observations.pose_3d, self.cameras.R)
        return self

    def _check_box_range(self) -> None:
        """Boxes and 2D keypoints far outside the image (:data:`~fieldsdk.core.values.BOX_RANGE_MARGIN`) are
        BAD_BOX and BAD_KEYPOINTS; relative poses that are no person's
        (:func:`~fieldsdk.core.values.implausible_poses`) BAD_POSE_3D."""
        o = self.observations
        mask, error = out_of_range(o.boxes, self.cameras.image_size)
        if error is not None:
            o.mark_bad(mask, Invalid.BAD_BOX, error)
        mask, error = keypoints_out_of_range(o.keypoints_2d, self.cameras.image_size)
        if error is not None:
            o.mark_bad(mask, Invalid.BAD_KEYPOINTS, error)
        mask, error = implausible_poses(o.pose_3d)
        if error is not None:
            o.mark_bad(mask, Invalid.BAD_POSE_3D, error)

    @property
    def num_frames(self) -> int:
        return self.observations.shape[0]

    @property
    def num_players(self) -> int:
        return self.observations.shape[1]

    def slice(self, frames: slice) -> "Sequence":
        """Frames ``frames`` of this sequence (a view for analysis or windowing)."""
        o = self.observations
        return Sequence(
            name=self.name, fps=self.fps, cameras=self.cameras.slice(frames),
            observations=Observations(boxes=o.boxes[frames], keypoints_2d=o.keypoints_2d[frames],
                                      pose_3d=o.pose_3d[frames], joint_valid=o.joint_valid[frames],
                                      invalid=o.invalid[frames]),
            joints_world_gt=None if self.joints_world_gt is None else self.joints_world_gt[frames],
            pitch_points=self.pitch_points, player_ids=self.player_ids, source=self.source)
