"""SoccerNet camera parameters (the ``sn-calibration`` JSON convention) <-> fieldsdk cameras.

SoccerNet's pitch frame has its origin at the pitch centre, x along the length, y across
with the main camera on the **+y** side, and z pointing **down** (goal crossbars at
z = -2.44 m). Its camera is ``X_cam = R_sn (X_sn - C_sn)`` with OpenCV camera axes and

    R_sn = (Rz(pan) Rx(tilt) Rz(roll))^T        (angles in degrees in the JSON)

where ``Rz``/``Rx`` are the usual right-handed rotations about z and x. fieldsdk's frame
(see :mod:`fieldsdk.core.data`) keeps x, flips y and z (main camera on the **-y** side, z up):

    X_field = F X_sn,   F = diag(1, -1, -1)     (a rotation by 180 deg about x, det +1)

so ``R = R_sn F``, ``C = F C_sn`` and ``t = -R C = -R_sn C_sn``. The camera axes and the
intrinsics are unchanged. Distortion: SoccerNet has the rational radial model
``(1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6)``, tangential
``(p1, p2)`` and thin-prism ``(s1..s4)`` terms (OpenCV's layout). fieldsdk models
``(k1, k2)`` only: any other non-zero term cannot be converted exactly and is an error
unless the caller asks to drop it.

JSON keys: ``pan_degrees``, ``tilt_degrees``, ``roll_degrees``, ``position_meters`` (3),
``x_focal_length``, ``y_focal_length``, ``principal_point`` (2), ``radial_distortion``
(6), ``tangential_distortion`` (2), ``thin_prism_distortion`` (4). The image size of a
SoccerNet camera is twice its principal point (as ``sn-calibration`` reads it).
"""

from __future__ import annotations

from typing import Any, Iterable, Literal, Mapping

import numpy as np

from fieldsdk.core.cameras import warn_if_far_side
from fieldsdk.core.data import Cameras
from fieldsdk.core.errors import InputError

#: SoccerNet pitch frame -> fieldsdk pitch frame (x kept, y and z flipped).
SOCCERNET_TO_FIELD = np.diag([1.0, -1.0, -1.0])

#: fieldsdk's camera fields -> the SoccerNet keys they come from (for errors)
SOCCERNET_FIELDS = {"t": "position_meters", "K": "x_focal_length", "R": "pan_degrees", "dist": "radial_distortion",
                    "image_size": "principal_point"}
REQUIRED_KEYS = ("pan_degrees", "tilt_degrees", "roll_degrees", "position_meters",
                 "x_focal_length", "y_focal_length", "principal_point")
_DIST_KEYS = {"radial_distortion": 6, "tangential_distortion": 2, "thin_prism_distortion": 4}


def points_from_soccernet(X_sn: np.ndarray) -> np.ndarray:
    """SoccerNet pitch points ``(*, 3)`` (z down, main camera at +y) -> fieldsdk pitch points ``(*, 3)``."""
    return np.asarray(X_sn, dtype=np.float64) @ SOCCERNET_TO_FIELD.T


def points_to_soccernet(X: np.ndarray) -> np.ndarray:
    """fieldsdk pitch points ``(*, 3)`` -> SoccerNet's frame (the map is its own inverse)."""
    return np.asarray(X, dtype=np.float64) @ SOCCERNET_TO_FIELD.T


def _rz(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack((np.stack((c, -s, z), -1), np.stack((s, c, z), -1), np.stack((z, z, o), -1)), -2)


def _rx(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack((np.stack((o, z, z), -1), np.stack((z, c, -s), -1), np.stack((z, s, c), -1)), -2)


def pan_tilt_roll_to_rotation(pan: Any, tilt: Any, roll: Any) -> np.ndarray:
    """SoccerNet world-to-camera rotation ``(*, 3, 3)`` from pan, tilt, roll in degrees ``(*)``.

    ``R_sn = (Rz(pan) Rx(tilt) Rz(roll))^T``, in SoccerNet's z-down pitch frame.
    """
    p, t, r = (np.deg2rad(np.asarray(a, dtype=np.float64)) for a in (pan, tilt, roll))
    orientation = _rz(p) @ _rx(t) @ _rz(r)
    return np.swapaxes(orientation, -1, -2)


def rotation_to_pan_tilt_roll(R_sn: np.ndarray) -> np.ndarray:
    """Pan, tilt, roll in degrees ``(*, 3)`` of SoccerNet rotations ``(*, 3, 3)``.

    The inverse of :func:`pan_tilt_roll_to_rotation`. Of the two solutions
    ``(pan, tilt, roll)`` and ``(pan + 180, -tilt, roll + 180)`` it returns the one with
    the smaller ``|roll|``, as ``sn-calibration`` does. Undefined (gimbal lock) when the
    optical axis is vertical (tilt 0 or 180 degrees).
    """
    O = np.swapaxes(np.asarray(R_sn, dtype=np.float64), -1, -2)
    tilt1 = np.arccos(np.clip(O[..., 2, 2], -1.0, 1.0))
    sols = []
    for tilt in (tilt1, -tilt1):
        sgn = np.where(np.sin(tilt) > 0, 1.0, -1.0)
        pan = np.arctan2(sgn * O[..., 0, 2], -sgn * O[..., 1, 2])
        roll = np.arctan2(sgn * O[..., 2, 0], sgn * O[..., 2, 1])
        sols.append(np.stack((pan, tilt, roll), -1))
    first = np.abs(sols[0][..., 2]) <= np.abs(sols[1][..., 2])
    return np.rad2deg(np.where(first[..., None], sols[0], sols[1]))


def _number(d: Mapping, key: str, n: int | None, where: dict) -> np.ndarray:
    if key not in d:
        raise InputError(f"missing key '{key}'; a SoccerNet camera needs {', '.join(REQUIRED_KEYS)}",
                         field=key, **where)
    try:
        a = np.asarray(d[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"expected numbers, got {d[key]!r}", field=key, **where) from None
    if (n is None and a.ndim != 0) or (n is not None and a.shape != (n,)):
        raise InputError(f"expected {'a number' if n is None else f'{n} numbers'}, got {d[key]!r}",
                         field=key, **where)
    if not np.isfinite(a).all():
        raise InputError(f"expected finite numbers, got {d[key]!r}", field=key, **where)
    return a


def camera_from_soccernet(
    params: Mapping[str, Any],
    *,
    unsupported_distortion: Literal["error", "drop"] = "error",
    tolerance: float = 0.0,
    frame: int | None = None,
    file: str | None = None,
) -> dict[str, Any]:
    """One SoccerNet camera dict -> fieldsdk ``K (3, 3)``, ``R (3, 3)``, ``t (3,)``, ``dist (2,)``.

    Also returns ``image_size`` ``(2 cx, 2 cy)`` rounded to pixels. Distortion terms fieldsdk
    cannot model (k3..k6, p1, p2, s1..s4) must be within ``tolerance`` of zero, else an
    :class:`~fieldsdk.core.errors.InputError` names them; ``unsupported_distortion="drop"``
    ignores them instead (the conversion is then no longer exact).
    """
    where = {"frame": frame, "file": file}
    if not isinstance(params, Mapping):
        raise InputError(f"expected a JSON object with {', '.join(REQUIRED_KEYS)}, got "
                         f"{type(params).__name__}", **where)
    pan, tilt, roll = (_number(params, k, None, where) for k in REQUIRED_KEYS[:3])
    C_sn = _number(params, "position_meters", 3, where)
    fx = _number(params, "x_focal_length", None, where)
    fy = _number(params, "y_focal_length", None, where)
    pp = _number(params, "principal_point", 2, where)
    if fx <= 0 or fy <= 0:
        raise InputError(f"expected positive focal lengths, got {float(fx):g}, {float(fy):g}",
                         field="x_focal_length", **where)
    dist = {k: (_number(params, k, n, where) if k in params else np.zeros(n)) for k, n in _DIST_KEYS.items()}
    extra = {"radial_distortion": dist["radial_distortion"][2:],
             "tangential_distortion": dist["tangential_distortion"],
             "thin_prism_distortion": dist["thin_prism_distortion"]}
    if unsupported_distortion == "error":
        for key, vals in extra.items():
            if np.abs(vals).max(initial=0.0) > tolerance:
                what = "k3..k6" if key == "radial_distortion" else key.split("_")[0] + " terms"
                raise InputError(
                    f"non-zero {what} {vals.tolist()} cannot be represented: fieldsdk models radial "
                    "(k1, k2) only; pass unsupported_distortion='drop' to ignore them (inexact)",
                    field=key, **where)
    R_sn = pan_tilt_roll_to_rotation(pan, tilt, roll)
    R = R_sn @ SOCCERNET_TO_FIELD
    t = -R_sn @ C_sn
    K = np.array([[fx, 0.0, pp[0]], [0.0, fy, pp[1]], [0.0, 0.0, 1.0]])
    return {"K": K, "R": R, "t": t, "dist": dist["radial_distortion"][:2].copy(),
            "image_size": (int(round(2 * pp[0])), int(round(2 * pp[1])))}


def camera_to_soccernet(K: np.ndarray, R: np.ndarray, t: np.ndarray,
                        dist: np.ndarray | None = None) -> dict[str, Any]:
    """One fieldsdk camera (``K (3, 3)``, ``R (3, 3)``, ``t (3,)``, ``dist (2,)``) -> SoccerNet dict."""
    K, R, t = (np.asarray(a, dtype=np.float64) for a in (K, R, t))
    R_sn = R @ SOCCERNET_TO_FIELD
    C_sn = SOCCERNET_TO_FIELD @ (-R.T @ t)
    pan, tilt, roll = rotation_to_pan_tilt_roll(R_sn)
    k = np.zeros(6)
    if dist is not None:
        k[:2] = np.asarray(dist, dtype=np.float64)
    return {
        "pan_degrees": float(pan), "tilt_degrees": float(tilt), "roll_degrees": float(roll),
        "position_meters": C_sn.tolist(),
        "x_focal_length": float(K[0, 0]), "y_focal_length": float(K[1, 1]),
        "principal_point": [float(K[0, 2]), float(K[1, 2])],
        "radial_distortion": k.tolist(), "tangential_distortion": [0.0, 0.0],
        "thin_prism_distortion": [0.0, 0.0, 0.0, 0.0],
    }


def cameras_from_soccernet(
    params: Iterable[Mapping[str, Any]],
    image_size: tuple[int, int] | None = None,
    *,
    source_image_size: tuple[int, int] | None = None,
    unsupported_distortion: Literal["error", "drop"] = "error",
    tolerance: float = 0.0,
    file: str | None = None,
) -> Cameras:
    """Per-frame SoccerNet camera dicts -> :class:`~fieldsdk.core.data.Cameras` ``(T, ...)``.

    ``source_image_size`` is the resolution the SoccerNet parameters refer to (default: twice
    the first frame's principal point, as ``sn-calibration`` does). When ``image_size`` (the
    sequence's) differs, the intrinsics are scaled by the uniform factor between the two;
    different aspect ratios are an error.
    """
    cams = [camera_from_soccernet(p, unsupported_distortion=unsupported_distortion,
                                  tolerance=tolerance, frame=i, file=file)
            for i, p in enumerate(params)]
    if not cams:
        raise InputError("holds no camera", file=file)
    src = tuple(source_image_size) if source_image_size is not None else cams[0]["image_size"]
    dst = tuple(image_size) if image_size is not None else src
    K = np.stack([c["K"] for c in cams])
    if dst != src:
        sx, sy = dst[0] / src[0], dst[1] / src[1]
        if abs(sx - sy) > 1e-6 * max(sx, sy):
            given = "source_image_size" if source_image_size is not None else \
                "twice the first frame's principal point, as sn-calibration takes it"
            raise InputError(f"calibration is for {src[0]}x{src[1]} images ({given}), the sequence is "
                             f"{dst[0]}x{dst[1]}: expected the same aspect ratio; give the resolution the "
                             "calibration was made for: --calibration-source-opt 'source_image_size=[W, H]'",
                             file=file)
        K[:, :2] *= sx
    try:
        out = Cameras(K=K, R=np.stack([c["R"] for c in cams]), t=np.stack([c["t"] for c in cams]),
                      dist=np.stack([c["dist"] for c in cams]), image_size=dst)
    except InputError as exc:         # name the file's own field; the numbers are in fieldsdk's frame (z up)
        field = SOCCERNET_FIELDS.get((exc.field or "").removeprefix("cameras."), exc.field)
        raise InputError(f"{exc.detail} (fieldsdk's world frame, z up; SoccerNet's position_meters has z down)",
                         file=file, field=field, frame=exc.frame) from None
    warn_if_far_side(out, file, "if this is the main camera, its position or angles may follow another "
                     "convention than SoccerNet's")
    return out
