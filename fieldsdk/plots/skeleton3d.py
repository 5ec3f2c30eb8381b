"""3D skeletons standing on the pitch (matplotlib 3D), metric and to scale."""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence as Seq

import numpy as np

from fieldsdk.core.errors import InputError
from fieldsdk.core.joints import BONES
from fieldsdk.plots._common import (GT_COLOUR, PITCH_LENGTH, PITCH_WIDTH, add_team_legend, new_figure, player_colours,
                                   world_tracks)
from fieldsdk.core.pitch import marking_points_3d

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from fieldsdk.core.data import Sequence
    from fieldsdk.result import Result


def _bones_xyz(joints: np.ndarray) -> np.ndarray:
    """Bone segments of one skeleton ``(25, 3)`` as one NaN-separated polyline ``(3 * B, 3)``."""
    out = np.full((3 * len(BONES), 3), np.nan)
    for k, (c, p) in enumerate(BONES):
        out[3 * k], out[3 * k + 1] = joints[c], joints[p]
    return out


#: metres: the default view shows the players within this distance of the busiest one
GROUP_RADIUS = 8.0


def busiest_group(roots: np.ndarray, radius: float = GROUP_RADIUS, around: int | None = None) -> np.ndarray:
    """Indices of the players within ``radius`` metres (on the pitch) of a centre player: ``around``,
    or by default the one with the most others that close. ``roots`` ``(N, 3)``, NaN = not drawn."""
    ok = np.flatnonzero(np.isfinite(roots).all(-1))
    if len(ok) == 0:
        return ok
    d = np.linalg.norm(roots[ok, None, :2] - roots[None, ok, :2], axis=-1)
    if around is not None:
        if around not in ok:
            raise InputError(f"player {around} is not valid in this frame", field="around")
        centre = int(np.flatnonzero(ok == around)[0])
    else:
        centre = int(np.argmax((d < radius).sum(1)))
    return ok[d[centre] < radius]


def plot_skeleton_3d(data: "Result | Sequence", frame: int = 0, *, players: Seq[int] | None = None,
                     around: int | None = None, radius: float = GROUP_RADIUS,
                     teams: Seq[str] | None = None, whole_pitch: bool = False, margin: float = 3.0,
                     elev: float = 22.0, azim: float = -70.0, ground_truth: bool = True,
                     ax: "Axes | None" = None, length: float = PITCH_LENGTH,
                     width: float = PITCH_WIDTH) -> "Figure":
    """World skeletons at ``frame`` in 3D on the pitch markings, axes in metres at equal scale.

    Args:
        data: a :class:`~fieldsdk.Result` (its ground truth dashed black when present) or a
            :class:`~fieldsdk.Sequence` (its ground truth).
        players: track indices to draw. Default: a readable group, the players within
            ``radius`` metres of ``around`` (a track index), or of the busiest player (the one
            with most others that close); ``whole_pitch=True`` draws every valid one.
        around: centre the default group on this track index.
        radius: metres around the centre player that make the default group.
        teams: N team labels to colour by team.
        whole_pitch: show the whole pitch instead of the players' extent plus ``margin``.
        margin: metres around the players' extent.
        elev: view elevation, degrees.
        azim: view azimuth, degrees.
        ground_truth: draw the ground truth when ``data`` carries it.
        ax: a 3D Axes to draw into.
        length: pitch length, metres.
        width: pitch width, metres.

    Returns the Figure.
    """
    tr = world_tracks(data)
    f = tr.check_frame(frame)
    N = tr.joints.shape[1]
    if players is None and not whole_pitch:
        roots = np.where(tr.valid[f][:, None], tr.roots[f], np.nan)
        sel = busiest_group(roots, radius, around)
    else:
        sel = np.arange(N) if players is None else np.asarray(list(players), int)
        bad = [int(p) for p in sel if not -N <= p < N]
        if bad:
            raise InputError(f"player index {bad[0]} is out of range; there are {N} tracks (0..{N - 1})",
                             field="players")
        sel = sel[tr.valid[f, sel]]
    if ax is None:
        fig = new_figure((10, 7))
        ax = fig.add_subplot(projection="3d")
    colours = player_colours(N, teams)
    pts = tr.joints[f, sel].reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(-1)]
    if whole_pitch or len(pts) == 0:
        lo = np.array([-length / 2 - 2, -width / 2 - 2, 0.0])
        hi = np.array([length / 2 + 2, width / 2 + 2, 2.5])
    else:
        lo = np.array([*(pts[:, :2].min(0) - margin), 0.0])
        hi = np.array([*(pts[:, :2].max(0) + margin), max(2.2, float(pts[:, 2].max()) + 0.3)])
    lines = marking_points_3d(length, width, step=0.25)
    inside = ((lines[:, :2] >= lo[:2]) & (lines[:, :2] <= hi[:2])).all(-1)
    lines[~inside] = np.nan
    ax.plot(lines[:, 0], lines[:, 1], lines[:, 2], color="white", lw=1.2)
    for p in sel:
        b = _bones_xyz(tr.joints[f, p])
        ax.plot(b[:, 0], b[:, 1], b[:, 2], color=colours[p], lw=2)
        head = tr.joints[f, p, 0]
        if np.isfinite(head).all():
            ax.text(head[0], head[1], head[2] + 0.25, tr.ids[p], fontsize=7, color=colours[p])
        if ground_truth and tr.gt is not None and np.isfinite(tr.gt[f, p]).any():
            g = _bones_xyz(tr.gt[f, p])
            ax.plot(g[:, 0], g[:, 1], g[:, 2], color=GT_COLOUR, lw=1, ls="--")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(0, hi[2])
    ax.set_box_aspect(hi - lo, zoom=1.35)
    ax.set_zticks(np.arange(0, hi[2] + 1e-9, 1.0))
    ax.zaxis.set_pane_color("#3d7a3d")  # the pane under z = 0 is the grass
    ax.grid(False)
    ax.view_init(elev=elev, azim=azim)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    gt = " (ground truth dashed)" if ground_truth and tr.gt is not None else ""
    of = f" of {int(tr.valid[f].sum())}" if len(sel) < int(tr.valid[f].sum()) else ""
    ax.set_title(f"{tr.name}: frame {f}, {len(sel)}{of} skeletons, {tr.label}{gt}")
    add_team_legend(ax, teams)
    return ax.figure
