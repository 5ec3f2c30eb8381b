"""What every plot shares: pulling world skeletons out of a Result or Sequence, colours, saving."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence as Seq

import numpy as np

from fieldsdk.core.errors import InputError
from fieldsdk.io.atomic import atomic_path
from fieldsdk.core.data import pose_root
from fieldsdk.core.joints import root_of
from fieldsdk.core.pitch import LENGTH as PITCH_LENGTH  # noqa: F401  (re-exported: x extent, metres)
from fieldsdk.core.pitch import WIDTH as PITCH_WIDTH  # noqa: F401  (y extent)
from fieldsdk.core.data import Sequence
from fieldsdk.result import Result

TEAM_COLOURS = ("#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e")
GT_COLOUR = "#111111"
#: the largest raster figure side :func:`save_figure` writes, in pixels (matplotlib's own limit is 2**16)
MAX_PIXELS = 20_000


@dataclass
class WorldTracks:
    """World skeletons of one sequence as plots need them.

    Attributes:
        joints: ``(T, N, 25, 3)`` metres, pitch frame, NaN where missing.
        valid: ``(T, N)`` bool.
        gt: ``(T, N, 25, 3)`` ground truth or None.
        ids: N display labels.
        fps: frames per second.
        name: the sequence name.
        label: what ``joints`` are ("estimate" or "ground truth").
    """

    joints: np.ndarray
    valid: np.ndarray
    gt: np.ndarray | None
    ids: list[str]
    fps: float
    name: str
    label: str

    @property
    def roots(self) -> np.ndarray:
        """``(T, N, 3)`` roots, NaN where invalid: the hip midpoint, or the MidHip joint where the pose
        misses a hip, as :attr:`fieldsdk.Result.root_world` and the exports have them (a valid player is
        never left out of a picture)."""
        r = pose_root(self.joints.astype(np.float64))
        return np.where(self.valid[..., None], r, np.nan)

    @property
    def num_frames(self) -> int:
        return int(self.joints.shape[0])

    def check_frame(self, frame: int) -> int:
        T = self.num_frames
        if not -T <= frame < T:
            raise InputError(f"frame {frame} is out of range; the sequence has {T} frames (0..{T - 1})",
                             field="frame")
        return frame % T


def world_tracks(data) -> WorldTracks:
    """A :class:`WorldTracks` from a :class:`~fieldsdk.Result` or a :class:`~fieldsdk.Sequence`.

    A Result gives its estimate (and ground truth when it carries one); a Sequence gives its
    ground truth, which it must have.
    """
    if isinstance(data, Result):
        jw = np.asarray(data.joints_world, dtype=np.float64)
        N = jw.shape[1]
        return WorldTracks(jw, np.asarray(data.valid, bool), data.joints_world_gt,
                           list(data.player_ids or [str(i) for i in range(N)]), data.fps, data.sequence,
                           "estimate")
    if isinstance(data, Sequence):
        if data.joints_world_gt is None:
            raise InputError("this sequence has no world joints (no ground truth); run the pipeline "
                             "and plot its Result instead", field="joints_world_gt")
        gt = np.asarray(data.joints_world_gt, dtype=np.float64)
        valid = np.isfinite(root_of(gt)).all(-1)
        N = gt.shape[1]
        return WorldTracks(gt, valid, None, list(data.player_ids or [str(i) for i in range(N)]),
                           data.fps, data.name, "ground truth")
    raise InputError(f"expected a fieldsdk Result or Sequence, got {type(data).__name__}")


#: team labels with a colour of their own, whatever order the players come in (others follow, sorted)
FIXED_TEAMS = ("home", "away", "other")


def team_palette(teams: Seq[str]) -> dict[str, str]:
    """The colour of each team label in ``teams``, in legend order: ``home``, ``away`` and ``other``
    always the first three of :data:`TEAM_COLOURS`, any other label the next ones in sorted order (the
    same team gets the same colour in every clip)."""
    extra = sorted({t for t in teams if t not in FIXED_TEAMS})
    slots = {t: i for i, t in enumerate((*FIXED_TEAMS, *extra))}
    present = [t for t in FIXED_TEAMS if t in teams] + extra
    return {t: TEAM_COLOURS[slots[t] % len(TEAM_COLOURS)] for t in present}


def player_colours(n: int, teams: Seq[str] | None = None) -> list[str]:
    """One colour per player: by team when ``teams`` (N labels) is given (:func:`team_palette`), else
    distinct per player."""
    from matplotlib import colormaps

    if teams is not None:
        if len(teams) != n:
            raise InputError(f"{len(teams)} team labels for {n} players", field="teams")
        palette = team_palette(teams)
        return [palette[t] for t in teams]
    cmap = colormaps["tab20"]
    return [cmap(i % 20) for i in range(n)]


def team_handles(teams: Seq[str] | None) -> tuple[list, list[str]]:
    """Legend handles and labels, one per team in ``teams`` (none without teams)."""
    if teams is None:
        return [], []
    from matplotlib.lines import Line2D

    palette = team_palette(teams)
    return ([Line2D([], [], color=c, marker="o", ls="none", markersize=8) for c in palette.values()],
            [f"team: {t}" for t in palette])


def add_team_legend(ax, teams: Seq[str] | None, loc: str = "lower right") -> None:
    """A legend of the team colours on ``ax`` (kept beside any legend it has already)."""
    handles, labels = team_handles(teams)
    if handles:
        old = ax.get_legend()
        ax.legend(handles, labels, loc=loc, fontsize=8, framealpha=0.85)
        if old is not None:
            ax.add_artist(old)


def new_figure(figsize=(10, 6.5)):
    """A Figure not attached to pyplot (no global state, any backend)."""
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout="constrained")


def save_figure(fig, path: str | Path, dpi: int = 120) -> Path:
    """Write ``fig`` to ``path`` atomically; the format comes from the suffix (.png, .pdf, .svg)."""
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in ("png", "pdf", "svg", "jpg", "jpeg"):
        raise InputError(f"unknown figure format '{path.suffix}'; expected .png, .pdf, .svg or .jpg",
                         file=str(path))
    if isinstance(dpi, bool) or not isinstance(dpi, (int, float, np.integer, np.floating)) or not np.isfinite(dpi) \
            or dpi <= 0:
        raise InputError(f"expected a positive resolution in dots per inch, got {dpi}", field="dpi")
    if fmt in ("png", "jpg", "jpeg"):
        w, h = (float(v) * float(dpi) for v in fig.get_size_inches())
        if max(w, h) > MAX_PIXELS:
            raise InputError(f"{float(dpi):g} dpi makes a {w:.0f} x {h:.0f} pixel image; expected at most "
                             f"{MAX_PIXELS} pixels a side (a lower dpi)", field="dpi")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt, dpi=dpi)
    return path
