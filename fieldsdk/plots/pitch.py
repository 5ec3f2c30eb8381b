"""Top-down pitch views with mplsoccer: positions at a frame, trajectories, heat maps.

World x (length) runs left to right and world y (across) bottom to top, so the main
broadcast camera (on the -y side) sits below the picture, as a viewer sees the match.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence as Seq

import numpy as np

from fieldsdk.core.errors import InputError
from fieldsdk.core.joints import L_HIP, R_HIP, root_of
if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from fieldsdk.core.data import Sequence
    from fieldsdk.result import Result

from fieldsdk.plots._common import (GT_COLOUR, PITCH_LENGTH, PITCH_WIDTH, WorldTracks, add_team_legend, new_figure,
                                   player_colours, team_handles, world_tracks)


def _pitch(length: float, width: float):
    try:
        from mplsoccer import Pitch
    except ImportError:  # pragma: no cover - depends on the environment
        raise InputError("pitch plots need mplsoccer: pip install 'fieldsdk[plot]'") from None
    return Pitch(pitch_type="custom", pitch_length=length, pitch_width=width, pitch_color="#3d7a3d",
                 line_color="white", linewidth=1.5, stripe=True, stripe_color="#428442",
                 goal_type="box", line_zorder=2)


def _axes(ax, length: float, width: float, figsize=(10, 6.8)):
    pitch = _pitch(length, width)
    if ax is None:
        fig = new_figure(figsize)
        ax = fig.add_subplot()
    pitch.draw(ax=ax)
    return pitch, ax


def to_pitch_coords(xy: np.ndarray, length: float = PITCH_LENGTH, width: float = PITCH_WIDTH) -> np.ndarray:
    """World ``(*, 2)`` (origin at the centre) -> mplsoccer custom coordinates (origin at a corner)."""
    return np.asarray(xy, float)[..., :2] + np.array([length / 2, width / 2])


def _frames(tracks: WorldTracks, frames) -> slice:
    """``frames`` (None, a slice or ``(start, stop)``) as a slice that selects at least one frame."""
    if frames is None:
        return slice(None)
    if isinstance(frames, slice):
        sl = frames
    else:
        try:
            start, stop = frames
        except (TypeError, ValueError):
            raise InputError(f"expected a slice or (start, stop), got {type(frames).__name__}",
                             field="frames") from None
        sl = slice(start, stop)
    try:
        start, stop, step = sl.indices(tracks.num_frames)
    except TypeError:
        raise InputError(f"expected whole frame numbers START:STOP, got {_frames_text(sl)}", field="frames") from None
    if len(range(start, stop, step)) == 0:
        raise InputError(f"frames {_frames_text(sl)} select no frame of the {tracks.num_frames} "
                         f"(0..{tracks.num_frames - 1}); expected START < STOP", field="frames")
    return sl


def _frames_text(sl: slice) -> str:
    """``5:2`` for ``slice(5, 2)`` (the way ``--frames`` is written)."""
    text = f"{'' if sl.start is None else sl.start}:{'' if sl.stop is None else sl.stop}"
    return text + (f":{sl.step}" if sl.step is not None else "")


def _players(tracks: WorldTracks, players) -> list[int] | None:
    """Track indices ``players`` checked against the tracks there are (None: all)."""
    if players is None:
        return None
    N = len(tracks.ids)
    sel = [int(p) for p in players]
    bad = [p for p in sel if not -N <= p < N]
    if bad:
        raise InputError(f"player index {bad[0]} is out of range; there are {N} tracks (0..{N - 1})",
                         field="players")
    return sel


def facing(joints: np.ndarray) -> np.ndarray:
    """Unit facing directions ``(*, 2)`` on the pitch from the hips of ``joints`` ``(*, 25, 3)``.

    The body's left is ``LHip - RHip``; forward is that turned 90 degrees clockwise seen from above.
    """
    left = joints[..., L_HIP, :2] - joints[..., R_HIP, :2]
    fwd = np.stack((left[..., 1], -left[..., 0]), -1)
    n = np.linalg.norm(fwd, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return fwd / n


def plot_positions(data: "Result | Sequence", frame: int = 0, *, teams: Seq[str] | None = None,
                   ax: "Axes | None" = None, show_ids: bool = True, ground_truth: bool = True,
                   length: float = PITCH_LENGTH, width: float = PITCH_WIDTH) -> "Figure":
    """Every player's root on the pitch at ``frame``, with facing arrows.

    Args:
        data: a :class:`~fieldsdk.Result` (its estimate; its ground truth as hollow black rings
            joined to the estimate by a line, the error, when present) or a
            :class:`~fieldsdk.Sequence` (its ground truth). The legend explains every mark.
        frame: frame index (negative counts from the end).
        teams: N team labels to colour by team; default one colour per player.
        ax: draw into this Axes instead of a new Figure.
        show_ids: label each player with its id.
        ground_truth: draw the ground truth when ``data`` carries it.
        length: pitch length (x extent), metres.
        width: pitch width (y extent), metres.

    Returns:
        The matplotlib Figure.
    """
    tr = world_tracks(data)
    f = tr.check_frame(frame)
    pitch, ax = _axes(ax, length, width)
    roots = tr.roots[f]
    ok = np.isfinite(roots).all(-1)
    colours = player_colours(roots.shape[0], teams)
    xy = to_pitch_coords(roots, length, width)
    if ground_truth and tr.gt is not None:
        g = to_pitch_coords(root_of(tr.gt[f]), length, width)
        has = np.isfinite(g).all(-1)
        pitch.scatter(g[has, 0], g[has, 1], ax=ax, s=110, facecolors="none", edgecolors=GT_COLOUR,
                      linewidths=1.5, zorder=3, label="ground-truth root (hollow ring)")
        both = has & ok
        if both.any():
            pitch.lines(g[both, 0], g[both, 1], xy[both, 0], xy[both, 1], ax=ax, color=GT_COLOUR, lw=1,
                        zorder=3, label="error: ground truth to estimate")
    idx = np.flatnonzero(ok)
    pitch.scatter(xy[idx, 0], xy[idx, 1], ax=ax, s=70, c=[colours[i] for i in idx], edgecolors="white",
                  linewidths=1, zorder=4, label=f"{tr.label} root (hip midpoint)")
    d = facing(tr.joints[f])
    good = idx[np.isfinite(d[idx]).all(-1)]
    handles, labels = ax.get_legend_handles_labels()
    if len(good):
        pitch.arrows(xy[good, 0], xy[good, 1], xy[good, 0] + 2.2 * d[good, 0], xy[good, 1] + 2.2 * d[good, 1],
                     ax=ax, color="white", width=1.2, headwidth=4, headlength=4, zorder=4)
        handles.append(_arrow_handle())
        labels.append("facing (from the hips), 2.2 m")
    if show_ids:
        for i in idx:
            ax.annotate(tr.ids[i], (xy[i, 0], xy[i, 1]), xytext=(5, 5), textcoords="offset points",
                        color="white", fontsize=8, zorder=5)
    team_h, team_l = team_handles(teams)
    ax.legend(handles + team_h, labels + team_l, loc="upper right", fontsize=8, framealpha=0.85)
    ax.set_title(f"{tr.name}: frame {f} (t = {f / tr.fps:.2f} s), {len(idx)} players, {tr.label}")
    return ax.figure


def _arrow_handle():
    """A legend entry that looks like the facing arrows (white on the legend's light box: grey)."""
    from matplotlib.lines import Line2D

    return Line2D([], [], color="#555555", marker=r"$\rightarrow$", markersize=12, ls="none")


def plot_trajectories(data: "Result | Sequence", *, frames: "slice | tuple[int, int] | None" = None,
                      teams: Seq[str] | None = None, ax: "Axes | None" = None, show_ids: bool = True,
                      length: float = PITCH_LENGTH, width: float = PITCH_WIDTH) -> "Figure":
    """Root paths over ``frames`` (a slice or ``(start, stop)``; default all): a dot at the start, an arrow at the end.

    Gaps where a player is invalid stay gaps. Returns the Figure.
    """
    tr = world_tracks(data)
    sl = _frames(tr, frames)
    roots = tr.roots[sl]
    pitch, ax = _axes(ax, length, width)
    colours = player_colours(roots.shape[1], teams)
    xy = to_pitch_coords(roots, length, width)
    drawn = 0
    for p in range(xy.shape[1]):
        ok = np.flatnonzero(np.isfinite(xy[:, p]).all(-1))
        if len(ok) == 0:
            continue
        drawn += 1
        ax.plot(xy[:, p, 0], xy[:, p, 1], color=colours[p], lw=1.6, zorder=3)
        a, b = ok[0], ok[-1]
        ax.plot(*xy[a, p], "o", color=colours[p], ms=5, mec="white", zorder=4)
        back = ok[max(0, len(ok) - 1 - max(int(tr.fps / 5), 1))]   # ~0.2 s earlier: the heading
        if back != b:
            ax.annotate("", xy=xy[b, p], xytext=xy[back, p], zorder=4,
                        arrowprops=dict(arrowstyle="-|>", color=colours[p], lw=1.6, mutation_scale=12))
        if show_ids:
            ax.annotate(tr.ids[p], xy[b, p], xytext=(4, 4), textcoords="offset points", color="white",
                        fontsize=8, zorder=5)
    add_team_legend(ax, teams)
    start, stop, _ = sl.indices(tr.num_frames)
    ax.set_title(f"{tr.name}: trajectories of {drawn} players, frames {start}..{stop - 1} "
                 f"({(stop - start) / tr.fps:.1f} s), {tr.label}")
    return ax.figure


def plot_heatmap(data: "Result | Sequence", *, frames: "slice | tuple[int, int] | None" = None,
                 players: Seq[int] | None = None, bins: tuple[int, int] = (21, 14), ax: "Axes | None" = None,
                 cmap: str = "magma", length: float = PITCH_LENGTH, width: float = PITCH_WIDTH) -> "Figure":
    """Where players spent their time: valid root positions binned on the pitch, in player-seconds.

    Args:
        players: indices of the tracks to count (default all).
        bins: cells along the length and across (default 5 m x ~4.9 m cells).

    Returns the Figure.
    """
    tr = world_tracks(data)
    roots = tr.roots[_frames(tr, frames)]
    players = _players(tr, players)
    if players is not None:
        roots = roots[:, players]
    pts = roots.reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(-1)]
    if len(pts) == 0:
        raise InputError("no valid player position to bin", field="frames")
    pitch, ax = _axes(ax, length, width)
    xy = to_pitch_coords(pts, length, width)
    xy[:, 0] = np.clip(xy[:, 0], 0, length)
    xy[:, 1] = np.clip(xy[:, 1], 0, width)
    stats = pitch.bin_statistic(xy[:, 0], xy[:, 1], statistic="count", bins=bins)
    seconds = stats["statistic"] / tr.fps
    stats["statistic"] = np.where(seconds > 0, seconds, np.nan)  # empty cells stay grass
    mesh = pitch.heatmap(stats, ax=ax, cmap=cmap, alpha=0.85, zorder=1.5)
    ax.figure.colorbar(mesh, ax=ax, shrink=0.7, label="player-seconds")
    ax.set_title(f"{tr.name}: time spent per cell ({len(pts)} player-frames, {tr.label})")
    return ax.figure
