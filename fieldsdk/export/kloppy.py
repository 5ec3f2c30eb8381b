"""A kloppy :class:`~kloppy.domain.TrackingDataset` of the players' pitch positions.

Each frame holds, for every valid player-frame, the player's pitch position: the ground
point under the root (hip midpoint) ``(x, y)`` in metres, with the root height (``z``, metres
in every coordinate system: kloppy's transforms leave ``other_data`` alone) and the track
index in ``PlayerData.other_data``. The dataset's coordinate system is fieldsdk's
own pitch frame written as a kloppy :class:`~kloppy.domain.CustomCoordinateSystem`:
origin at the centre, x along the length, y ``BOTTOM_TO_TOP`` (away from the main
camera), metres, 105 x 68 m by default, so positions are stored exactly as fieldsdk has
them. Any of kloppy's coordinate systems is one call away::

    ds = result.to_kloppy()
    ds.transform(to_coordinate_system="kloppy")            # normalised, origin top left
    ds.to_df()                                              # <player>_x, <player>_y columns

fieldsdk does not know teams: all players go to the home team unless ``teams`` maps player
ids to ``"home"`` or ``"away"``. Jersey numbers are the track index + 1 (kloppy needs one).
There is no ball.
"""

from __future__ import annotations

import json
from datetime import timedelta
from typing import TYPE_CHECKING, Any, Mapping

import numpy as np

from fieldsdk.core.errors import InputError
from fieldsdk.export._optional import require
from fieldsdk.export.table import player_names

if TYPE_CHECKING:
    from fieldsdk.result import Result

PITCH_LENGTH = 105.0
PITCH_WIDTH = 68.0


def fieldsdk_coordinate_system(pitch_length: float = PITCH_LENGTH, pitch_width: float = PITCH_WIDTH):
    """fieldsdk's pitch frame as a kloppy ``CustomCoordinateSystem`` (centre origin, y up, metres)."""
    require("kloppy", "the kloppy export")
    from kloppy.domain import CustomCoordinateSystem, Dimension, MetricPitchDimensions, Origin, VerticalOrientation

    dims = MetricPitchDimensions(
        x_dim=Dimension(-pitch_length / 2, pitch_length / 2),
        y_dim=Dimension(-pitch_width / 2, pitch_width / 2),
        pitch_length=pitch_length, pitch_width=pitch_width, standardized=False)
    return CustomCoordinateSystem(origin=Origin.CENTER, vertical_orientation=VerticalOrientation.BOTTOM_TO_TOP,
                                  pitch_dimensions=dims)


def coordinate_system_names() -> list[str]:
    """The provider names kloppy can transform a tracking dataset to (``coordinate_system="..."``)."""
    require("kloppy", "the kloppy export")
    from kloppy.domain import DatasetType, Provider, build_coordinate_system

    names = []
    for p in Provider:
        try:
            build_coordinate_system(p, dataset_type=DatasetType.TRACKING, pitch_length=PITCH_LENGTH,
                                    pitch_width=PITCH_WIDTH)
        except Exception:     # a provider without a coordinate system of its own (e.g. OTHER)
            continue
        names.append(p.name.lower())
    return names


def check_coordinate_system(coordinate_system: Any) -> None:
    """Refuse a coordinate system name kloppy does not know, listing the ones it does."""
    if isinstance(coordinate_system, str):
        names = coordinate_system_names()
        if coordinate_system.lower() not in names:
            raise InputError(f"unknown coordinate system '{coordinate_system}'; expected one of {', '.join(names)} "
                             "(or none: fieldsdk's own)", field="coordinate_system")


def check_teams(teams: Mapping[str, Any] | None, ids: list[str], sequence: str | None = None,
                file: str | None = None) -> dict[str, str]:
    """``teams`` (player id -> ``"home"`` or ``"away"``) checked against the result's player ``ids``;
    an :class:`InputError` (field ``teams``) names the first player id that is unknown or whose team is
    neither."""
    teams = dict(teams or {})
    for pid, team in teams.items():
        if team not in ("home", "away"):
            got = json.dumps(team) if isinstance(team, (str, int, float, bool, type(None))) else type(team).__name__
            raise InputError(f"player '{pid}': team must be 'home' or 'away', got {got}", file=file, field="teams")
    unknown = [pid for pid in teams if pid not in set(ids)]
    if unknown:
        of = f"result '{sequence}'" if sequence else "result"
        raise InputError(f"player '{unknown[0]}' is not in the {of} (its ids: {', '.join(ids[:8])}"
                         f"{', ...' if len(ids) > 8 else ''})", file=file, field="teams")
    return teams


def to_kloppy(result: "Result", *, teams: Mapping[str, str] | None = None,
              pitch_length: float = PITCH_LENGTH, pitch_width: float = PITCH_WIDTH,
              coordinate_system: Any = None, orientation: Any = None):
    """The players' pitch positions of ``result`` as a kloppy ``TrackingDataset``.

    Args:
        teams: player id -> ``"home"`` or ``"away"`` (default: everyone home).
        pitch_length: the pitch length the coordinate system declares (metres).
        pitch_width: the pitch width it declares (metres).
        coordinate_system: transform to this kloppy coordinate system or provider name
            (e.g. ``"kloppy"``, ``"tracab"``, ``"secondspectrum"``) before returning.
        orientation: the attacking directions as a kloppy ``Orientation`` or its value, e.g.
            ``"fixed-home-away"`` (home attacks towards +x); default ``NOT_SET``, since
            fieldsdk does not know it (kloppy's orientation transforms need it set).
    """
    require("kloppy", "the kloppy export")
    from kloppy.domain import (
        DatasetFlag, Ground, Metadata, Orientation, Period, Player, PlayerData, Point, Provider, Team,
        TrackingDataset,
    )
    from kloppy.domain.services.frame_factory import create_frame

    check_coordinate_system(coordinate_system)
    ids = player_names(result)
    teams = check_teams(teams, ids, result.sequence)
    home = Team(team_id="home", name="home", ground=Ground.HOME)
    away = Team(team_id="away", name="away", ground=Ground.AWAY)
    players = []
    for n, pid in enumerate(ids):
        team = away if teams.get(pid) == "away" else home
        p = Player(player_id=str(pid), team=team, jersey_no=n + 1, attributes={"track": n})
        team.players.append(p)
        players.append(p)
    root = np.asarray(result.root_world, dtype=np.float64)
    valid = np.asarray(result.valid, bool) & np.isfinite(root).all(-1)
    T = valid.shape[0]
    fps = float(result.fps)
    period = Period(id=1, start_timestamp=timedelta(0), end_timestamp=timedelta(seconds=T / fps))
    frames = []
    for f in range(T):
        players_data = {
            players[n]: PlayerData(coordinates=Point(x=float(root[f, n, 0]), y=float(root[f, n, 1])),
                                   other_data={"z": float(root[f, n, 2]), "track": int(n)})
            for n in np.flatnonzero(valid[f])
        }
        frames.append(create_frame(frame_id=f, timestamp=timedelta(seconds=f / fps), ball_coordinates=None,
                                   players_data=players_data, period=period, ball_state=None,
                                   ball_owning_team=None, other_data={}))
    try:
        orientation = Orientation.NOT_SET if orientation is None else Orientation(orientation)
    except ValueError:
        raise InputError(f"unknown orientation {orientation!r}; expected one of "
                         f"{', '.join(o.value for o in Orientation)}", field="orientation") from None
    cs = fieldsdk_coordinate_system(pitch_length, pitch_width)
    metadata = Metadata(
        teams=[home, away], periods=[period], pitch_dimensions=cs.pitch_dimensions, coordinate_system=cs,
        orientation=orientation, flags=DatasetFlag(0), provider=Provider.OTHER, frame_rate=fps,
        game_id=result.sequence,
        attributes={"source": "fieldsdk", "sequence": result.sequence, "position": "root ground point"})
    dataset = TrackingDataset(records=frames, metadata=metadata)
    if coordinate_system is not None:
        dataset = dataset.transform(to_coordinate_system=coordinate_system)
    return dataset


def kloppy_positions(dataset, player_ids: list[str]) -> np.ndarray:
    """``(T, N, 2)`` positions of ``player_ids`` per frame of a kloppy tracking dataset (NaN absent)."""
    index = {str(p): n for n, p in enumerate(player_ids)}
    frames = list(dataset.frames)
    out = np.full((len(frames), len(player_ids), 2), np.nan)
    for f, frame in enumerate(frames):
        for player, data in frame.players_data.items():
            n = index.get(str(player.player_id))
            if n is not None and data.coordinates is not None:
                out[f, n] = (data.coordinates.x, data.coordinates.y)
    return out
