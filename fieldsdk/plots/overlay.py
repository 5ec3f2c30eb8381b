"""The broadcast view: pitch lines, boxes, 2D keypoints and projected world skeletons on the image."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from fieldsdk.core import geometry as geo
from fieldsdk.core.data import Sequence
from fieldsdk.core.errors import InputError
from fieldsdk.core.joints import BONES
from fieldsdk.plots._common import GT_COLOUR, PITCH_LENGTH, PITCH_WIDTH, add_team_legend, new_figure, player_colours
from fieldsdk.core.pitch import marking_points_3d
import cv2

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from fieldsdk.result import Result


def drawable_pixels(points_world: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray,
                   dist: np.ndarray, image_size: tuple[int, int], fov_margin: float = 0.15) -> np.ndarray:
    """Pixels ``(P, 2)`` of world points ``(P, 3)`` through one camera; NaN where not drawable.

    A point is dropped (NaN) when it is behind the camera or its undistorted direction lies
    more than ``fov_margin`` (fraction of the image) outside the view: there the radial
    model may fold over and send far-away points into the picture.
    """
    P = torch.from_numpy(np.asarray(points_world, np.float64))
    Kt, Rt, tt, dt = (torch.from_numpy(np.asarray(a, np.float64)) for a in (K, R, t, dist))
    X = geo.world_to_camera(P, Rt, tt)
    z = X[:, 2]
    uv = geo.project_camera(X, Kt, dt).numpy()
    with np.errstate(invalid="ignore", divide="ignore"):
        xy = (X[:, :2] / z[:, None]).numpy()
    W, H = image_size
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    mx, my = fov_margin * W, fov_margin * H
    lo = np.array([(-mx - cx) / fx, (-my - cy) / fy])
    hi = np.array([(W + mx - cx) / fx, (H + my - cy) / fy])
    ok = (z.numpy() > 1e-6) & (xy >= lo).all(-1) & (xy <= hi).all(-1) & np.isfinite(uv).all(-1)
    uv[~ok] = np.nan
    return uv


#: how far (fraction of the image) the overlay may extend past the image to show whole players
EDGE_MARGIN = 0.12


def _drawn_extent(ax, W: int, H: int, margin: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """The image rectangle grown to every drawn player line (boxes, keypoints, skeletons), at
    most ``margin`` of the image beyond each edge, with a little padding."""
    u0, u1, v0, v1 = 0.0, float(W), 0.0, float(H)
    for ln in ax.lines:
        if ln.get_zorder() < 2:                 # pitch markings may run far off the image
            continue
        xy = np.asarray(ln.get_xydata(), float)
        xy = xy[np.isfinite(xy).all(-1)]
        if len(xy):
            u0, u1 = min(u0, xy[:, 0].min()), max(u1, xy[:, 0].max())
            v0, v1 = min(v0, xy[:, 1].min()), max(v1, xy[:, 1].max())
    pad_u, pad_v = 0.01 * W, 0.01 * H
    u0 = 0.0 if u0 >= 0 else max(u0 - pad_u, -margin * W)
    v0 = 0.0 if v0 >= 0 else max(v0 - pad_v, -margin * H)
    u1 = float(W) if u1 <= W else min(u1 + pad_u, (1 + margin) * W)
    v1 = float(H) if v1 <= H else min(v1 + pad_v, (1 + margin) * H)
    return (u0, u1), (v0, v1)


def _load_image(image, size: tuple[int, int]) -> np.ndarray:
    if isinstance(image, (str, Path)):
        img = cv2.imread(str(image), cv2.IMREAD_COLOR)
        if img is None:
            raise InputError("could not read the image (expected a PNG or JPEG)", file=str(image))
        image = img[..., ::-1]
    img = np.asarray(image)
    if img.ndim not in (2, 3) or img.shape[1] != size[0] or img.shape[0] != size[1]:
        got = f"{img.shape[1]}x{img.shape[0]}" if img.ndim >= 2 else f"shape {img.shape}"
        raise InputError(f"image is {got}, the camera's image size is {size[0]}x{size[1]}", field="image")
    return img


def plot_overlay(sequence: "Sequence", frame: int = 0, *, result: "Result | None" = None,
                 image: "np.ndarray | str | Path | None" = None, pitch: bool = True, boxes: bool = True,
                 keypoints: bool = True, ground_truth: bool = True, teams: "list[str] | None" = None,
                 ax: "Axes | None" = None, length: float = PITCH_LENGTH,
                 width: float = PITCH_WIDTH) -> "Figure":
    """The broadcast frame ``frame`` of ``sequence`` with what fieldsdk sees and answers.

    Draws, through the sequence's camera (with its distortion): the pitch markings, the
    observed boxes and BODY_25 keypoints, and the world skeletons of ``result`` (a
    :class:`~fieldsdk.Result` of this sequence) projected back into the image, so a
    misplaced player shows as a skeleton beside its box. Ground truth, when the sequence
    has it, is drawn dashed black.

    Args:
        sequence: the :class:`~fieldsdk.Sequence` (cameras and observations).
        frame: frame index (negative counts from the end).
        result: a :class:`~fieldsdk.Result` of this sequence; its skeletons are projected.
        image: ``(H, W, 3)`` array or an image path; default a blank frame.
        pitch: draw the pitch markings (the sequence's ``pitch_points`` when it has them).
        boxes: draw the observed boxes.
        keypoints: draw the observed 2D keypoints.
        ground_truth: draw the sequence's ground-truth skeletons, dashed.
        teams: N team labels to colour by team.
        ax: an Axes to draw into.
        length: pitch length of the drawn markings, metres.
        width: pitch width, metres.

    Returns the Figure.
    """
    if not isinstance(sequence, Sequence):
        raise InputError(f"the overlay needs the Sequence (its cameras), got {type(sequence).__name__}")
    T, N = sequence.observations.shape
    if not -T <= frame < T:
        raise InputError(f"frame {frame} is out of range; the sequence has {T} frames (0..{T - 1})",
                         field="frame")
    f = frame % T
    if result is not None and tuple(result.valid.shape) != (T, N):
        raise InputError(f"result has shape {tuple(result.valid.shape)} (frames, tracks), the sequence "
                         f"{(T, N)}: not a result of this sequence", field="result")
    cams = sequence.cameras
    W, H = cams.image_size
    cam = (cams.K[f], cams.R[f], cams.t[f], cams.dist[f], (W, H))
    if ax is None:
        fig = new_figure((12, 12 * H / W + 0.5))
        ax = fig.add_subplot()
    if image is not None:
        img = _load_image(image, (W, H))
        ax.imshow(img, extent=(0, W, H, 0), cmap="gray" if img.ndim == 2 else None)
    else:
        from matplotlib.patches import Rectangle

        ax.add_patch(Rectangle((0, 0), W, H, color="#4a7f4a", zorder=0))
    colours = player_colours(N, teams)
    if pitch:
        pts = sequence.pitch_points if sequence.pitch_points is not None else marking_points_3d(length, width, 0.25)
        uv = drawable_pixels(pts, *cam)
        style = dict(color="white", lw=1.2, alpha=0.9) if sequence.pitch_points is None else \
            dict(color="white", marker=".", ms=2, ls="none")
        ax.plot(uv[:, 0], uv[:, 1], **style, zorder=1)
    o = sequence.observations
    for p in range(N):
        c = colours[p]
        if boxes and o.present[f, p]:
            x1, y1, x2, y2 = o.boxes[f, p]
            ax.plot([x1, x2, x2, x1, x1], [y1, y1, y2, y2, y1], color=c, lw=1, zorder=2)
        if keypoints:
            kp = np.where(o.joint_valid[f, p][:, None], o.keypoints_2d[f, p], np.nan)
            ax.plot(kp[:, 0], kp[:, 1], ".", color=c, ms=3, zorder=3)
    def draw_skeleton(joints: np.ndarray, **style) -> None:
        uv = drawable_pixels(np.asarray(joints, np.float64), *cam)
        seg = np.full((3 * len(BONES), 2), np.nan)
        for k, (a, b) in enumerate(BONES):
            seg[3 * k], seg[3 * k + 1] = uv[a], uv[b]
        ax.plot(seg[:, 0], seg[:, 1], zorder=4, **style)

    gt = sequence.joints_world_gt if ground_truth else None
    drawn = 0
    for p in range(N):
        if gt is not None and np.isfinite(gt[f, p]).any():
            draw_skeleton(gt[f, p], color=GT_COLOUR, lw=0.9, ls="--")
        if result is not None and result.valid[f, p]:
            draw_skeleton(result.joints_world[f, p], color=colours[p], lw=1.6)
            drawn += 1
    # players cut by the image edge (heads above the top row) stay whole: the view grows to
    # what was drawn, and the image's own edge is outlined
    (u0, u1), (v0, v1) = _drawn_extent(ax, W, H, EDGE_MARGIN)
    if (u0, v0, u1, v1) != (0, 0, W, H):
        ax.plot([0, W, W, 0, 0], [0, 0, H, H, 0], color="white", lw=0.8, ls=":", zorder=5)
    ax.set_xlim(u0, u1)
    ax.set_ylim(v1, v0)
    ax.set_aspect("equal")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    what = f", {drawn} projected skeletons" if result is not None else ""
    ax.set_title(f"{sequence.name}: broadcast frame {f} ({W}x{H}){what}")
    add_team_legend(ax, teams)
    return ax.figure
