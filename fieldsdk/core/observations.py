"""Upstream observations of a clip's player tracks: boxes, 2D keypoints, relative 3D poses.

Structural problems (shapes) raise :class:`~fieldsdk.core.errors.InputError` naming the
field, frame and player at fault. A bad *value* in one player-frame's observation (inf, a
partly-NaN, negative-size or out-of-range box, an inf keypoint or 3D joint) marks that
player-frame invalid instead (``Observations.invalid``: ``BAD_BOX``, ``BAD_KEYPOINTS``,
``BAD_POSE_3D``); inside :func:`~fieldsdk.core.values.strict_values` it raises as a
structural problem does. :class:`~fieldsdk.core.data.Sequence` puts them with their cameras.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from pydantic import PrivateAttr, field_validator, model_validator

from fieldsdk.core.arrays import ArrayModel, as_array, check_shape, first_bad
from fieldsdk.core.errors import (
    BadValueWarning, InputError, KeypointsOutsideBoxWarning, PoseAxesWarning, ZeroKeypointsWarning,
)
from fieldsdk.core.joints import BODY25_NAMES, NUM_JOINTS
from fieldsdk.core.poses import recentre_pose
from fieldsdk.core.validity import Invalid, combine
from fieldsdk.core.values import bad_value_message, equal_box_pairs, is_strict



def _file_of(files: dict[str, str] | str | None, field: str) -> str | None:
    """The file an observation ``field`` came from: ``files`` maps fields to files, or is one file for all."""
    return files.get(field) if isinstance(files, dict) else files


def outside_box_share(keypoints_2d: np.ndarray, boxes: np.ndarray, least: int = 10) -> tuple[float, int] | None:
    """``(share, n)`` when in most of the ``n`` player-frames with a box and 5 or more keypoints, fewer
    than half the keypoints lie inside the box grown by half its size each side, else None (None
    with fewer than ``least`` such player-frames)."""
    with np.errstate(invalid="ignore"):
        x1, y1, x2, y2 = (boxes[..., i, None] for i in range(4))
        w, h = x2 - x1, y2 - y1
        u, v = keypoints_2d[..., 0], keypoints_2d[..., 1]
        seen = np.isfinite(u) & np.isfinite(v)
        inside = seen & (u >= x1 - w / 2) & (u <= x2 + w / 2) & (v >= y1 - h / 2) & (v <= y2 + h / 2)
        counted = (seen.sum(-1) >= 5) & np.isfinite(boxes).all(-1)
        n = int(counted.sum())
        if n < least:
            return None
        share = float((inside.sum(-1)[counted] < 0.5 * seen.sum(-1)[counted]).mean())
    return (share, n) if share > 0.5 else None


class Observations(ArrayModel):
    """Upstream observations of N player tracks over T frames.

    Attributes:
        boxes: ``(T, N, 4)`` XYXY pixels, NaN where the player is absent.
        keypoints_2d: ``(T, N, 25, 2)`` BODY_25 pixels, NaN where missing.
        pose_3d: ``(T, N, 25, 3)`` relative pose in metres, camera axes, re-centred on the
            hip midpoint on construction whatever its origin.
        joint_valid: ``(T, N, 25)`` bool; defaults to "2D and 3D both finite".
        invalid: ``(T, N)`` uint8 :class:`~fieldsdk.core.validity.Invalid` codes of player-frames
            whose observation holds a bad value (``BAD_BOX``, ``BAD_KEYPOINTS``,
            ``BAD_POSE_3D``); their box, keypoints and pose are NaN. Found on construction
            (codes passed in are kept); OK (0) elsewhere.

    Float64 arrays are kept as given, not copied (a match's arrays are large): the checks and
    codes are those of construction, so change an array afterwards by building new
    observations from it, not in place.
    """

    boxes: np.ndarray
    keypoints_2d: np.ndarray
    pose_3d: np.ndarray
    joint_valid: np.ndarray | None = None
    invalid: np.ndarray | None = None

    #: ``{code: InputError}`` the first bad value of each reason found on construction
    _first_bad: dict[int, InputError] = PrivateAttr(default_factory=dict)
    #: ``(count, first place)`` of the 2D keypoints at exactly (0, 0), read as missing
    _zero_keypoints: tuple[int, InputError] | None = PrivateAttr(None)
    #: the warnings of :meth:`warn_bad_values` were given (by a reader, or a pipeline run)
    _warned: bool = PrivateAttr(False)
    #: ``(kind, share, player-frames)``: most relative poses do not stand up through the cameras (set by Sequence)
    _pose_axes: tuple[str, float, int] | None = PrivateAttr(None)
    #: ``(share, player-frames)`` whose 2D keypoints lie mostly outside their box, where most do
    _outside_box: tuple[float, int] | None = PrivateAttr(None)

    @field_validator("boxes", "keypoints_2d", "pose_3d", mode="before")
    @classmethod
    def _to_float(cls, v: Any, info) -> np.ndarray:
        return as_array(v, f"observations.{info.field_name}")

    @field_validator("joint_valid", mode="before")
    @classmethod
    def _to_array(cls, v: Any) -> np.ndarray | None:
        if v is None or isinstance(v, np.ndarray):
            return v
        try:
            return np.asarray(v)
        except (TypeError, ValueError) as exc:
            raise InputError(f"expected an array of booleans ({exc})", field="observations.joint_valid") from None

    @model_validator(mode="after")
    def _check(self) -> "Observations":
        b = self.boxes
        check_shape(b, "observations.boxes", (None, None, 4), "(T, N, 4)")
        T, N = b.shape[:2]
        if T == 0:
            raise InputError("expected at least one frame, got 0", field="observations.boxes")
        check_shape(self.keypoints_2d, "observations.keypoints_2d", (T, N, NUM_JOINTS, 2),
                     f"(T={T}, N={N}, 25, 2) as observations.boxes has")
        check_shape(self.pose_3d, "observations.pose_3d", (T, N, NUM_JOINTS, 3),
                     f"(T={T}, N={N}, 25, 3) as observations.boxes has")
        if self.invalid is None:
            self.invalid = np.zeros((T, N), dtype=np.uint8)
        else:
            inv = as_array(self.invalid, "observations.invalid", np.int64)
            check_shape(inv, "observations.invalid", (T, N), f"(T={T}, N={N}) as observations.boxes has")
            if ((inv < 0) | (inv > max(Invalid))).any():
                raise InputError(f"expected Invalid codes 0..{int(max(Invalid))}", field="observations.invalid")
            self.invalid = inv.astype(np.uint8)
        codes = {Invalid.BAD_BOX: "boxes", Invalid.BAD_KEYPOINTS: "keypoints_2d",
                 Invalid.BAD_POSE_3D: "pose_3d"}
        for code, name in codes.items():
            arr = getattr(self, name)
            bad = np.isinf(arr)
            if bad.any():
                idx = first_bad(bad)
                self.mark_bad(bad.reshape(T, N, -1).any(-1), code, InputError(
                    "expected finite values or NaN (missing), got inf",
                    field=f"observations.{name}", frame=idx[0], player=idx[1]))
        b = self.boxes
        part = np.isnan(b).any(-1) & ~np.isnan(b).all(-1)
        if part.any():
            f, p = first_bad(part)
            self.mark_bad(part, Invalid.BAD_BOX, InputError(
                f"box {b[f, p].tolist()} is partly NaN; expected 4 numbers or all NaN",
                field="observations.boxes", frame=f, player=p))
        with np.errstate(invalid="ignore"):
            neg = (b[..., 2] < b[..., 0]) | (b[..., 3] < b[..., 1])
        if neg.any():
            f, p = first_bad(neg)
            most = neg.sum() > 0.5 * np.isfinite(b).all(-1).sum()
            hint = " (most boxes are so: given as x, y, width, height? fieldsdk reads x1, y1, x2, y2)" if most else ""
            self.mark_bad(neg, Invalid.BAD_BOX, InputError(
                f"box {b[f, p].tolist()} has negative size; expected x2 >= x1, y2 >= y1{hint}",
                field="observations.boxes", frame=f, player=p))
        with np.errstate(invalid="ignore"):
            flat = ~neg & ((b[..., 2] == b[..., 0]) | (b[..., 3] == b[..., 1]))
        if flat.any():         # [0, 0, 0, 0] is some trackers' "no detection": NaN says that here
            f, p = first_bad(flat)
            self.mark_bad(flat, Invalid.BAD_BOX, InputError(
                f"box {b[f, p].tolist()} has no area; expected x2 > x1, y2 > y1 (a box of NaN marks an "
                "absent player)", field="observations.boxes", frame=f, player=p))
        self._mark_duplicate_tracks()
        self._blank_invalid()
        self._read_zero_keypoints_as_missing()
        self.pose_3d = recentre_pose(self.pose_3d)
        self._outside_box = outside_box_share(self.keypoints_2d, self.boxes)
        finite = np.isfinite(self.keypoints_2d).all(-1) & np.isfinite(self.pose_3d).all(-1)
        if self.joint_valid is None:
            self.joint_valid = finite
        else:
            jv = np.asarray(self.joint_valid)
            check_shape(jv, "observations.joint_valid", (T, N, NUM_JOINTS),
                         f"(T={T}, N={N}, 25) as observations.boxes has")
            if jv.dtype != bool:
                try:
                    flags = jv.astype(np.float64)
                except (TypeError, ValueError):
                    raise InputError(f"expected booleans, got dtype {jv.dtype}",
                                     field="observations.joint_valid") from None
                notflag = ~np.isin(flags, (0.0, 1.0))
                if notflag.any():
                    f, p, j = first_bad(notflag)
                    raise InputError(f"joint {j} has flag {flags[f, p, j]:g}; expected true/false or 0/1",
                                     field="observations.joint_valid", frame=f, player=p)
                jv = flags.astype(bool)
            self.joint_valid = jv & finite
        return self

    def _read_zero_keypoints_as_missing(self) -> None:
        """A 2D keypoint at exactly (0, 0) is an undetected joint (OpenPose-style detectors write
        one so), not a joint at the image's corner: NaN here, counted and warned about once
        (:meth:`warn_bad_values`). A detector's real keypoint never lands on (0.0, 0.0) exactly."""
        kp = self.keypoints_2d
        zero = (kp[..., 0] == 0) & (kp[..., 1] == 0)
        if not zero.any():
            return
        self.keypoints_2d = np.where(zero[..., None], np.nan, kp)
        zero &= np.isfinite(self.boxes).all(-1)[..., None]      # counted where the player is in view
        if not zero.any():
            return
        f, p, j = first_bad(zero)
        self._zero_keypoints = (int(zero.sum()), InputError(
            f"joint {j} ({BODY25_NAMES[j]}) is at exactly (0, 0)", field="observations.keypoints_2d",
            frame=f, player=p))

    def _mark_duplicate_tracks(self) -> None:
        """A track that repeats an earlier track's box and 2D keypoints in a frame (a tracker's duplicate)
        is ``DUPLICATE_TRACK`` there: the player is answered once, on the earlier track."""
        b, kp = self.boxes, self.keypoints_2d
        T, N = b.shape[:2]
        if N < 2:
            return
        dup = np.zeros((T, N), bool)
        ok = np.isfinite(b).all(-1) & (self.invalid == 0)
        t, i, j = equal_box_pairs(b, ok)
        a, c = kp[t, i], kp[t, j]
        agree = ((a == c) | (np.isnan(a) & np.isnan(c))).all((-1, -2))
        t, i, j = t[agree], i[agree], j[agree]
        dup[t, j] = True
        first = None
        if t.size:
            k = np.lexsort((j, i, t))[0]                          # the earliest frame, then the earlier track
            first = (int(t[k]), int(j[k]), int(i[k]))
        if first is not None:
            f, p, q = first
            self.mark_bad(dup, Invalid.DUPLICATE_TRACK, InputError(
                f"the same box and 2D keypoints as player {q} (a duplicated track?); expected one track per "
                f"player: only player {q} is answered there", field="observations.boxes", frame=f, player=p))

    def mark_bad(self, mask: np.ndarray, code: Invalid, error: InputError) -> None:
        """Mark the player-frames in ``mask`` ``(T, N)`` invalid with ``code``; ``error`` describes
        the first of them. Inside :func:`strict_values` the error is raised instead."""
        if not mask.any():
            return
        if is_strict():
            raise error
        known = self._first_bad.get(int(code))
        if known is None or (error.frame, error.player) < (known.frame, known.player):
            self._first_bad[int(code)] = error        # the earliest place, whichever check found it
        self.invalid = combine(self.invalid, np.where(mask, int(code), 0).astype(np.uint8))
        self._blank_invalid()

    def _blank_invalid(self) -> None:
        """NaN observations (and no valid joint) wherever a player-frame is invalid."""
        bad = self.invalid != 0
        if not bad.any():
            return
        self.boxes = np.where(bad[..., None], np.nan, self.boxes)
        self.keypoints_2d = np.where(bad[..., None, None], np.nan, self.keypoints_2d)
        self.pose_3d = np.where(bad[..., None, None], np.nan, self.pose_3d)
        if self.joint_valid is not None:
            self.joint_valid = self.joint_valid & ~bad[..., None]

    def bad_values(self) -> list[tuple[Invalid, int, InputError]]:
        """``(reason, player-frames, first place)`` for every bad-value reason found on construction."""
        out = []
        for code, err in sorted(self._first_bad.items()):
            out.append((Invalid(code), int((self.invalid == code).sum()), err))
        return out

    def warn_bad_values(self, files: dict[str, str] | str | None = None, counted: bool = True) -> None:
        """One :class:`~fieldsdk.core.errors.BadValueWarning` per reason: how many player-frames,
        and where the first is. ``files`` maps a field (``boxes``, ...) to the file it came from,
        or is one file for all; ``counted=False`` leaves the count out (a chunk of a clip)."""
        self._warned = True
        for code, n, err in self.bad_values():
            warnings.warn(BadValueWarning(bad_value_message(code, n if counted else None, err, files), int(code)),
                          stacklevel=2)
        if self._pose_axes is not None:
            kind, share, n = self._pose_axes
            where = _file_of(files, "pose_3d")
            why = ("the head is below the feet (seen through the cameras): is the lifter's y axis up?"
                   if kind == "down" else "the body lies along the pitch (seen through the cameras): are the "
                   "poses in world axes (z up) or rotated?")
            most = f"in {100 * share:.0f} % of {n:,} relative poses" if counted else "in most relative poses"
            warnings.warn(PoseAxesWarning(
                f"{where + ': ' if where else ''}field 'observations.pose_3d': {most} {why} fieldsdk reads camera axes (x right, y down, z forward); the roots hung "
                "from the feet are then wrong by about a metre"), stacklevel=2)
        if self._outside_box is not None:
            share, n = self._outside_box
            where = _file_of(files, "keypoints_2d")
            most = f"in {100 * share:.0f} % of {n:,} player-frames" if counted else "in most player-frames"
            warnings.warn(KeypointsOutsideBoxWarning(
                f"{where + ': ' if where else ''}field 'observations.keypoints_2d': {most} the 2D keypoints lie "
                "outside the player's box; expected both in pixels of "
                "the same image (keypoints normalised to [0, 1]? another resolution? boxes as x, y, w, h?)"),
                stacklevel=2)
        if self._zero_keypoints is not None:
            n, err = self._zero_keypoints
            where = err.at(_file_of(files, "keypoints_2d"))
            count = f"{n} 2D keypoint{'s' if n != 1 else ''} at exactly (0, 0)" if counted else \
                "2D keypoints at exactly (0, 0)"
            warnings.warn(ZeroKeypointsWarning(
                f"{where}; {count} read as missing: (0, 0) is how OpenPose-style detectors write an "
                "undetected joint (NaN says missing)"), stacklevel=2)

    @property
    def warned(self) -> bool:
        """Whether :meth:`warn_bad_values` has told the user about these observations yet."""
        return self._warned

    def shift_frames(self, offset: int) -> None:
        """Observations read as frames ``offset..`` of a clip: the places of their bad values
        (warnings, ``strict_error``) count frames from the clip's start."""
        def shifted(e: InputError) -> InputError:
            return InputError(e.detail, file=e.file, field=e.field, player=e.player,
                              frame=None if e.frame is None else e.frame + offset)
        self._first_bad = {c: shifted(e) for c, e in self._first_bad.items()}
        if self._zero_keypoints is not None:
            self._zero_keypoints = (self._zero_keypoints[0], shifted(self._zero_keypoints[1]))

    def strict_error(self) -> InputError | None:
        """The error :func:`strict_values` would have raised on construction, if any."""
        return next(iter(self._first_bad.values()), None)

    def missing_pose(self, among: np.ndarray | None = None) -> np.ndarray:
        """``(T, N)``: in view (a box) without a relative 3D pose — the lifter gave none, or none with a
        hip to centre it on. Missing, not bad: such player-frames are ``NO_POSE_3D``, not warned about.

        ``among`` ``(T, N)`` bool: look only at these player-frames (False elsewhere) — the same
        answer where a caller knows the others have a pose, without reading every pose.
        """
        if among is None:
            return self.present & ~np.isfinite(self.pose_3d).any(axis=(-1, -2))
        out = np.zeros(self.shape, dtype=bool)
        idx = np.nonzero(among)
        if idx[0].size:
            out[idx] = np.isfinite(self.boxes[idx]).all(-1) & ~np.isfinite(self.pose_3d[idx]).any(axis=(-1, -2))
        return out

    @property
    def present(self) -> np.ndarray:
        """``(T, N)`` bool: the player has a box in this frame."""
        return np.isfinite(self.boxes).all(-1)

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.boxes.shape[:2])  # type: ignore[return-value]
