"""Per-frame cameras of a whole sequence from its stack of pitch homographies.

One :func:`~fieldsdk.calibration.homography.decompose_homography` per frame (or one for a
static camera), with the image scaling, the well-posedness policy and the per-frame
diagnostics that the ``homography`` calibration source reports.
"""

from __future__ import annotations

import warnings
from typing import Any, Callable

import numpy as np

from fieldsdk.calibration.homography import PitchTemplate, check_finite, decompose_homography
from fieldsdk.core.cameras import warn_if_far_side
from fieldsdk.core.data import Cameras
from fieldsdk.core.errors import InputError


class IllPosedHomographyWarning(UserWarning):
    """Some frames' homographies are not consistent with a square-pixel camera."""


def cameras_from_homographies(
    Hs: np.ndarray, frames: int, image_size: tuple[int, int], *, template: PitchTemplate,
    homography_image_size: tuple[int, int] | None = None, principal_point: tuple[float, float] | None = None,
    refine: bool = True, focal_tolerance: float = 0.02, require_well_posed: bool = False, file: str = "",
    progress: Callable[[int, int], None] | None = None,
) -> tuple[Cameras, dict[str, Any]]:
    """:class:`~fieldsdk.Cameras` for ``frames`` frames from ``Hs`` ``(1 or frames, 3, 3)``, and a report.

    ``Hs`` map the template into ``homography_image_size`` pixels (default ``image_size``),
    which must have the sequence's aspect ratio; ``principal_point`` is in those pixels.
    The report holds ``file``, ``frames``, ``well_posed`` (count), ``max_error_px`` and
    ``ill_posed_frames``; ill-posed frames warn (:class:`IllPosedHomographyWarning`) or, with
    ``require_well_posed``, raise.
    """
    T = frames
    if len(Hs) not in (1, T):
        raise InputError(f"holds {len(Hs)} homographies, the sequence has {T} frames; expected "
                         "one per frame or a single one", file=file)
    dst = tuple(image_size)
    src = tuple(homography_image_size or dst)
    sx, sy = dst[0] / src[0], dst[1] / src[1]
    if abs(sx - sy) > 1e-6 * max(sx, sy):
        raise InputError(f"homographies map into {src[0]}x{src[1]} images, the sequence is "
                         f"{dst[0]}x{dst[1]}: expected the same aspect ratio", file=file)
    S = np.diag([sx, sy, 1.0])
    pp = None if principal_point is None else (principal_point[0] * sx, principal_point[1] * sy)
    K, R, t, well, err = [], [], [], [], []
    for f in range(len(Hs)):
        if progress is not None:
            progress(f, len(Hs))
        try:
            check_finite(Hs[f])                       # before any arithmetic on it (S @ inf warns)
            cam = decompose_homography(S @ Hs[f], dst, principal_point=pp, template=template,
                                       refine=refine, focal_tolerance=focal_tolerance)
        except InputError as exc:
            raise exc.at(file, frame=f) from None
        if require_well_posed and not cam.well_posed:
            raise InputError(f"ill-posed decomposition: focal estimates {cam.focal_estimates.round(1).tolist()} "
                             f"differ by {cam.focal_agreement:.1%} (tolerance {focal_tolerance:.0%})",
                             file=file, frame=f)
        K.append(cam.K), R.append(cam.R), t.append(cam.t), well.append(cam.well_posed)
        err.append(cam.max_error_px)
    if progress is not None:
        progress(len(Hs), len(Hs))
    if len(Hs) == 1:                       # one static camera for every frame
        K, R, t, well = K * T, R * T, t * T, well * T
    well_arr = np.array(well)
    report = {"file": file, "frames": T, "well_posed": int(well_arr.sum()),
              "max_error_px": float(max(err)), "ill_posed_frames": np.flatnonzero(~well_arr).tolist()}
    if not well_arr.all():
        warnings.warn(f"{file}: {int((~well_arr).sum())} of {T} homographies are not well posed "
                      f"(focal estimates disagree by more than {focal_tolerance:.0%}); their cameras are "
                      f"least-squares fits (max reprojection error {max(err):.2f} px)",
                      IllPosedHomographyWarning, stacklevel=3)
    try:
        cams = Cameras(K=np.stack(K), R=np.stack(R), t=np.stack(t), dist=np.zeros((T, 2)), image_size=dst)
    except InputError as exc:
        raise InputError(f"{exc.detail.split('; expected')[0]}: the camera decomposed from the homography is no "
                         "broadcast camera; expected a template -> image homography in the template's units and "
                         "origin (units=, origin=) and the image size it maps into (homography_image_size=)",
                         file=file, field="homography", frame=exc.frame) from None
    warn_if_far_side(cams, file, "if this is the main camera, the template's x axis runs the other way "
                     "(measured from the other goal): x_axis=left")
    return cams, report
