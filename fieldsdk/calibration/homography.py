"""A camera (K, R, t) from a pitch homography (template plane -> image).

A homography ``H`` maps template points ``(x, y, 1)`` on the pitch plane to pixels. With a
zero-skew, square-pixel camera ``K = [[f, 0, cx], [0, f, cy], [0, 0, 1]]`` of known (or
centred) principal point, the homography of the world plane z = 0 is
``H_w = lambda K [r1 r2 t]``, so ``G = K^-1 H_w`` has orthogonal columns of equal norm.
These two constraints each give an estimate of ``f^2`` (Hartley & Zisserman, Multiple View
Geometry, 8.8):

    orthogonality  (g1 . g2 = 0):        f1^2 = -(h11 h12 + h21 h22) / (h31 h32)
    equal norms    (|g1| = |g2|):        f2^2 = -(h11^2 + h21^2 - h12^2 - h22^2) / (h31^2 - h32^2)

on ``H_w`` with the principal point moved to the origin. A general homography has 8 degrees
of freedom, the camera 7: the decomposition is **well posed** when both estimates are
positive and agree (relative difference below ``focal_tolerance``, default 2 %), i.e. the
homography is consistent with the camera model. ``f`` starts from the least-squares
combination of the two constraints; ``R`` from ``r1, r2, r1 x r2`` (projected on SO(3)),
``t`` from the third column; then ``f, R, t`` are refined (Levenberg-Marquardt, OpenCV's
projection Jacobians) to match the homography on the visible part of the pitch.

The template is described by :class:`PitchTemplate`: units (metres or yards), origin
(pitch centre or a corner), and which way its y axis points relative to the main camera
(``away`` like fieldsdk, ``toward`` like an image of the pitch, or ``auto``: the one that
puts the camera above the pitch; a mirrored template puts it below).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from fieldsdk.core.errors import InputError

#: metres per yard
YARD = 0.9144
DEFAULT_SIZE = {"metres": (105.0, 68.0), "yards": (115.0, 74.0)}


class PitchTemplate(BaseModel):
    """Where a homography's template coordinates sit on the pitch.

    Attributes:
        units: ``metres`` or ``yards``.
        origin: ``centre`` (pitch centre) or ``corner`` (the corner at x = 0, y = 0).
        y_axis: ``away`` (y grows away from the main camera, as in fieldsdk), ``toward``
            (y grows toward it, as in an image of the pitch seen from the main camera), or
            ``auto`` (pick the one that puts the camera above the pitch).
        x_axis: ``right`` (x grows to the right as the main camera sees the pitch, as in
            fieldsdk) or ``left`` (a template measured from the other goal). The homography
            alone cannot tell them apart (a pitch turned half round is the same pitch): with
            ``y_axis = auto`` a ``left`` template read as ``right`` puts the main camera on
            the far side of the pitch, which a :class:`~fieldsdk.core.errors.FarSideCameraWarning` says.
        length: pitch length in template units (default 105 m, 115 yd); with ``width``,
            used to move a corner origin to the centre.
        width: pitch width in template units (default 68 m, 74 yd).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    units: Literal["metres", "yards"] = "metres"
    origin: Literal["centre", "corner"] = "centre"
    y_axis: Literal["auto", "away", "toward"] = "auto"
    x_axis: Literal["right", "left"] = "right"
    length: float | None = Field(None, gt=0)
    width: float | None = Field(None, gt=0)

    @property
    def size(self) -> tuple[float, float]:
        """``(length, width)`` in template units."""
        L, W = DEFAULT_SIZE[self.units]
        return (self.length or L, self.width or W)

    @property
    def scale(self) -> float:
        """Metres per template unit."""
        return YARD if self.units == "yards" else 1.0

    def extent(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """``((x_min, x_max), (y_min, y_max))`` of the pitch in template units."""
        L, W = self.size
        if self.origin == "corner":
            return (0.0, L), (0.0, W)
        return (-L / 2, L / 2), (-W / 2, W / 2)


def template_to_world(template: PitchTemplate, y_axis: str | None = None) -> np.ndarray:
    """``(3, 3)`` affine map of homogeneous template points to fieldsdk pitch points ``(x, y, 1)``.

    ``y_axis`` overrides ``template.y_axis`` (which must then not be ``auto``).
    """
    y_axis = y_axis or template.y_axis
    if y_axis not in ("away", "toward"):
        raise ValueError(f"y_axis must be 'away' or 'toward' here, got {y_axis!r}")
    s = template.scale
    L, W = template.size
    ox, oy = (L / 2, W / 2) if template.origin == "corner" else (0.0, 0.0)
    sx = s if template.x_axis == "right" else -s
    sy = s if y_axis == "away" else -s
    return np.array([[sx, 0.0, -sx * ox], [0.0, sy, -sy * oy], [0.0, 0.0, 1.0]])


def camera_homography(K: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The homography ``(*, 3, 3)`` of the pitch plane z = 0 (world ``(x, y, 1)``) to pixels: ``K [r1 r2 t]``."""
    K, R, t = (np.asarray(a, dtype=np.float64) for a in (K, R, t))
    return K @ np.concatenate((R[..., :, :2], t[..., :, None]), axis=-1)


def _centred(H: np.ndarray, pp: np.ndarray) -> np.ndarray:
    T = np.array([[1.0, 0.0, -pp[0]], [0.0, 1.0, -pp[1]], [0.0, 0.0, 1.0]])
    G = T @ H
    return G / np.linalg.norm(G)


def _constraints(H_world: np.ndarray, pp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients ``a, b`` of the two constraints ``a_i / f^2 + b_i = 0``."""
    (h11, h12, _), (h21, h22, _), (h31, h32, _) = _centred(H_world, pp)
    a = np.array([h11 * h12 + h21 * h22, h11 ** 2 + h21 ** 2 - h12 ** 2 - h22 ** 2])
    b = np.array([h31 * h32, h31 ** 2 - h32 ** 2])
    return a, b


def focal_estimates(H_world: np.ndarray, principal_point) -> np.ndarray:
    """``(2,)`` focal lengths (pixels) from the orthogonality and the equal-norm constraint.

    NaN where a constraint gives ``f^2 <= 0`` or is degenerate. ``H_world`` maps world pitch
    points ``(x, y, 1)`` in metres to pixels.
    """
    a, b = _constraints(np.asarray(H_world, dtype=np.float64), np.asarray(principal_point, dtype=np.float64))
    with np.errstate(divide="ignore", invalid="ignore"):
        f2 = -a / b
    return np.where(np.isfinite(f2) & (f2 > 0), np.sqrt(np.abs(f2)), np.nan)


def check_finite(H: np.ndarray) -> None:
    """An InputError saying which (NaN or inf) when the homography ``H`` holds a non-finite value."""
    if not np.isfinite(H).all():
        raise InputError(f"expected a finite 3x3 homography, got {'NaN' if np.isnan(H).any() else 'inf'} in it",
                         field="homography")


def _void_constraints(H_world: np.ndarray, pp: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    """``(2,)`` bool: the constraints whose both coefficients vanish (``0 / f^2 + 0 = 0``), relative to
    the largest of each kind."""
    a, b = _constraints(H_world, pp)
    tiny = np.finfo(np.float64).tiny
    return (np.abs(a) <= rtol * max(np.abs(a).max(), tiny)) & (np.abs(b) <= rtol * max(np.abs(b).max(), tiny))


def _focal_least_squares(H_world: np.ndarray, pp: np.ndarray) -> float:
    """``f`` from both constraints in least squares on ``w = 1/f^2`` (NaN when ``w <= 0``)."""
    a, b = _constraints(H_world, pp)
    den = float(a @ a)
    w = -float(a @ b) / den if den > 0 else np.nan
    return float(1.0 / np.sqrt(w)) if np.isfinite(w) and w > 0 else float("nan")


def _grid(template: PitchTemplate, step: float | None) -> np.ndarray:
    (x0, x1), (y0, y1) = template.extent()
    step = step or (1.0 / template.scale)            # 1 m by default
    xs = np.linspace(x0, x1, int(round((x1 - x0) / step)) + 1)
    ys = np.linspace(y0, y1, int(round((y1 - y0) / step)) + 1)
    gx, gy = np.meshgrid(xs, ys)
    return np.stack((gx.ravel(), gy.ravel()), axis=-1)


def _apply(H: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    q = np.concatenate((pts, np.ones((len(pts), 1))), axis=1) @ H.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return q[:, :2] / q[:, 2:], q[:, 2]


def visible_template_points(H: np.ndarray, image_size: tuple[int, int], template: PitchTemplate,
                            step: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pitch grid points the homography shows inside the image.

    Returns template points ``(P, 2)``, their pixels ``(P, 2)``, and ``H`` ``(3, 3)`` with its sign
    chosen so that visible points have a positive third coordinate (in front of the camera).
    ``step`` is the grid spacing in template units (default 1 m).
    """
    H = np.asarray(H, dtype=np.float64)
    pts = _grid(template, step)
    w, h = image_size
    uv, z = _apply(H, pts)
    inside = np.isfinite(uv).all(-1) & (uv[:, 0] >= 0) & (uv[:, 0] <= w) & (uv[:, 1] >= 0) & (uv[:, 1] <= h)
    if (inside & (z < 0)).sum() > (inside & (z > 0)).sum():
        H, z = -H, -z
    keep = inside & (z > 0)
    return pts[keep], uv[keep], H


@dataclass
class HomographyCamera:
    """A camera recovered from a pitch homography, with how well it is determined.

    Attributes:
        K: ``(3, 3)`` intrinsics (square pixels, zero skew).
        R: ``(3, 3)`` world-to-camera rotation in the fieldsdk pitch frame.
        t: ``(3,)`` world-to-camera translation (metres).
        focal_estimates: ``(2,)`` f from the orthogonality and equal-norm constraints (NaN
            where not positive).
        focal_agreement: ``|f1 - f2| / mean(f1, f2)`` (inf when either is missing).
        well_posed: both estimates positive and within the focal tolerance.
        y_axis: the template y orientation used (``away`` or ``toward``).
        max_error_px: worst reprojection of the visible pitch grid through the camera,
            against the homography (pixels).
        mean_error_px: its mean.
        visible: how many grid points the homography shows in the image.
    """

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    focal_estimates: np.ndarray
    focal_agreement: float
    well_posed: bool
    y_axis: str
    max_error_px: float
    mean_error_px: float
    visible: int

    @property
    def center(self) -> np.ndarray:
        """``(3,)`` camera centre in the pitch frame."""
        return -self.R.T @ self.t


def _initial_camera(H_world: np.ndarray, f: float, pp: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    K = np.array([[f, 0.0, pp[0]], [0.0, f, pp[1]], [0.0, 0.0, 1.0]])
    G = np.linalg.solve(K, H_world)
    lam = 2.0 / (np.linalg.norm(G[:, 0]) + np.linalg.norm(G[:, 1]))
    r1, r2 = G[:, 0] * lam, G[:, 1] * lam
    M = np.stack((r1, r2, np.cross(r1, r2)), axis=1)
    U, _, Vt = np.linalg.svd(M)
    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    return K, R, G[:, 2] * lam


def _project(X: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    uv, _ = cv2.projectPoints(X, cv2.Rodrigues(R)[0], t.reshape(3, 1), K, None)
    return uv.reshape(-1, 2)


def refine_camera(X: np.ndarray, uv: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray,
                  iters: int = 50) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Levenberg-Marquardt on ``(log f, rvec, t)`` so that world points ``X (P, 3)`` project to ``uv (P, 2)``.

    The principal point stays fixed and ``fx = fy``. Jacobians from ``cv2.projectPoints``.
    """
    pp = K[:2, 2].copy()
    p = np.concatenate(([np.log(K[0, 0])], cv2.Rodrigues(R)[0].ravel(), t))

    def unpack(p):
        f = np.exp(p[0])
        return np.array([[f, 0.0, pp[0]], [0.0, f, pp[1]], [0.0, 0.0, 1.0]]), p[1:4], p[4:7]

    def residual(p, jac=False):
        Kp, rv, tv = unpack(p)
        proj, J = cv2.projectPoints(X, rv, tv, Kp, None)
        r = (proj.reshape(-1, 2) - uv).ravel()
        if not jac:
            return r
        Jp = np.empty((r.size, 7))
        Jp[:, 0] = (J[:, 6] + J[:, 7]) * Kp[0, 0]
        Jp[:, 1:7] = J[:, 0:6]
        return r, Jp

    lam = 1e-3
    r, J = residual(p, jac=True)
    cost = float(r @ r)
    for _ in range(iters):
        A, g = J.T @ J, J.T @ r
        improved = False
        while lam < 1e10:
            dp = -np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), g)
            r_new = residual(p + dp)
            c_new = float(r_new @ r_new)
            if np.isfinite(c_new) and c_new < cost:
                improved = True
                done = cost - c_new <= 1e-12 * cost
                p, cost, lam = p + dp, c_new, max(lam / 10, 1e-12)
                break
            lam *= 10
        if not improved or done:
            break
        r, J = residual(p, jac=True)
    Kp, rv, tv = unpack(p)
    return Kp, cv2.Rodrigues(rv)[0], tv.copy()


def decompose_homography(
    H: np.ndarray,
    image_size: tuple[int, int],
    *,
    principal_point: tuple[float, float] | None = None,
    template: PitchTemplate | None = None,
    refine: bool = True,
    focal_tolerance: float = 0.02,
    step: float | None = None,
) -> HomographyCamera:
    """Recover ``K, R, t`` from a template->image homography ``H (3, 3)``.

    Args:
        H: maps template points ``(x, y, 1)`` (see ``template``) to pixels, any scale or sign.
        image_size: ``(width, height)`` of the image the homography maps into.
        principal_point: pixels; default the image centre.
        template: units, origin and y orientation of the template (default metres, centre).
        refine: fit ``f, R, t`` to the homography on the visible pitch (recommended; the
            closed form alone is exact only for a homography that is exactly a camera's).
        focal_tolerance: relative agreement of the two focal estimates for ``well_posed``.
        step: spacing of the pitch grid used for visibility and the fit (template units).

    Raises:
        InputError: the homography is not a finite invertible 3x3 matrix, shows no pitch
            in the image, gives no positive focal length, or (with an explicit y axis)
            puts the camera below the pitch.
    """
    template = template or PitchTemplate()
    H = np.asarray(H, dtype=np.float64)
    if H.shape != (3, 3):
        raise InputError(f"expected a 3x3 homography, got shape {H.shape}", field="homography")
    check_finite(H)
    sv = np.linalg.svd(H, compute_uv=False)
    if sv[2] <= 1e-12 * sv[0]:
        raise InputError("the homography is singular; expected an invertible template->image map",
                         field="homography")
    pp = np.asarray(principal_point if principal_point is not None else
                    (image_size[0] / 2, image_size[1] / 2), dtype=np.float64)
    pts, uv, H = visible_template_points(H, image_size, template, step)
    if len(pts) < 4:
        raise InputError(f"shows {len(pts)} pitch grid points inside the {image_size[0]}x{image_size[1]} "
                         "image; expected at least 4 (wrong template units/origin or image size?)",
                         field="homography")
    candidates = ("away", "toward") if template.y_axis == "auto" else (template.y_axis,)
    best = None
    for y_axis in candidates:
        M = template_to_world(template, y_axis)
        H_world = H @ np.linalg.inv(M)
        f0 = _focal_least_squares(H_world, pp)
        if not np.isfinite(f0):
            raise InputError("no positive focal length satisfies the homography's orthogonality "
                             "constraints; expected a homography of the pitch plane seen by a "
                             "zero-skew, square-pixel camera", field="homography")
        K, R, t = _initial_camera(H_world, f0, pp)
        above = (-R.T @ t)[2] > 0
        if above or best is None:
            best = (y_axis, M, H_world, K, R, t, above)
        if above:
            break
    y_axis, M, H_world, K, R, t, above = best
    if not above:
        raise InputError(f"the camera comes out below the pitch with the template's y axis "
                         f"'{y_axis}' and x axis '{template.x_axis}': one of the two runs the other way; "
                         f"expected y_axis='{'toward' if y_axis == 'away' else 'away'}' (or 'auto') or "
                         f"x_axis='{'left' if template.x_axis == 'right' else 'right'}' — for the main camera, the "
                         "one that puts it at y < 0", field="homography")
    world = np.concatenate((pts, np.ones((len(pts), 1))), axis=1) @ M.T
    X = np.concatenate((world[:, :2], np.zeros((len(pts), 1))), axis=1)
    if refine:
        K, R, t = refine_camera(X, uv, K, R, t)
    err = np.linalg.norm(_project(X, K, R, t) - uv, axis=-1)
    fe = focal_estimates(H_world, pp)
    void = _void_constraints(H_world, pp)
    # a constraint that any focal length satisfies (0 = 0: a camera panned exactly to the centre, no
    # roll) says nothing; the other one is then checked against the focal length of the fit
    pair = (fe[~void][0], float(K[0, 0])) if void.sum() == 1 else (fe[0], fe[1])
    with np.errstate(invalid="ignore"):
        agree = float(abs(pair[0] - pair[1]) / (0.5 * (pair[0] + pair[1])))
    agree = agree if np.isfinite(agree) else float("inf")
    return HomographyCamera(K=K, R=R, t=t, focal_estimates=fe, focal_agreement=agree,
                            well_posed=bool(agree < focal_tolerance), y_axis=y_axis,
                            max_error_px=float(err.max()), mean_error_px=float(err.mean()),
                            visible=int(len(pts)))
