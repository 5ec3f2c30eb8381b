"""``fieldsdk plot``: pictures of a result or a clip."""

from __future__ import annotations

from pathlib import Path

import click

from fieldsdk.core.errors import InputError
from fieldsdk.cli.common import read_json_object

KINDS = ("top", "trajectories", "heatmap", "skeleton3d", "overlay")
#: the --dpi range: below it a figure is unreadable, above it a raster figure takes gigabytes
DPI_MIN, DPI_MAX = 10, 1200


#: the kinds that use each option (any other kind refuses it rather than ignoring it)
USES = {"--frame": ("top", "skeleton3d", "overlay"), "--frames": ("trajectories", "heatmap"), "--player": ("skeleton3d", "heatmap"),
        "--teams": ("top", "trajectories", "skeleton3d", "overlay"), "--image": ("overlay",)}


def _frame_range(text: str | None):
    if text is None:
        return None
    start, sep, stop = text.partition(":")
    try:
        return slice(int(start) if start else None, int(stop) if stop else None) if sep else \
            slice(int(start), int(start) + 1)
    except ValueError:
        raise click.BadParameter(f"expected START:STOP frame numbers, got '{text}'", param_hint="--frames")


def _check_kind_options(kind: str, given: dict) -> None:
    """Refuse an option ``kind`` does not use, saying which kinds use it."""
    for name, value in given.items():
        if value and kind not in USES[name]:
            raise click.UsageError(f"{name} does not apply to --kind {kind}; it is used by "
                                   f"{_and(USES[name])}")


def _and(names) -> str:
    return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} and {names[-1]}"


def _check_players(players, n: int) -> None:
    """Every ``--player`` index names one of the ``n`` tracks."""
    for p in players:
        if not -n <= p < n:
            raise InputError(f"player index {p} is out of range; there are {n} tracks (0..{n - 1})",
                             field="players")


def _check_frame(frame: int, T: int) -> None:
    if not -T <= frame < T:
        raise InputError(f"frame {frame} is out of range; the sequence has {T} frames (0..{T - 1})", field="frame")


@click.command()
@click.argument("data", type=click.Path(path_type=Path))
@click.option("--kind", "-k", type=click.Choice(KINDS), default="top", show_default=True,
              help="top: positions at a frame; trajectories; heatmap; skeleton3d: 3D skeletons at a frame; "
                   "overlay: the broadcast frame with projected skeletons, boxes and pitch lines")
@click.option("--frame", "-f", type=int, default=None,
              help="frame for top, skeleton3d and overlay (negative counts from the end; the other kinds "
                   "take --frames)  [default: 0]")
@click.option("--frames", metavar="START:STOP", help="frame range for trajectories and heatmap (default all)")
@click.option("--player", "-p", "players", type=int, multiple=True,
              help="only this track index (repeatable; skeleton3d and heatmap)")
@click.option("--video", "-v", type=click.Path(path_type=Path),
              help="the clip (video.json or FIFA directory) a result .npz came from: its cameras for the "
                   "overlay, its ground truth for comparison")
@click.option("--sequence", "-s", help="sequence name when the clip holds several")
@click.option("--image", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="broadcast image to draw the overlay on (default a blank frame)")
@click.option("--teams", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="JSON object mapping player ids to team labels: colours by team (unlisted ids: 'other')")
@click.option("--out", "-o", type=click.Path(path_type=Path), default=Path("fig.png"), show_default=True,
              help="figure file: .png, .pdf, .svg or .jpg (written atomically)")
@click.option("--dpi", type=click.IntRange(DPI_MIN, DPI_MAX), default=120, show_default=True,
              help=f"resolution of raster figures (dots per inch, {DPI_MIN} to {DPI_MAX})")
def plot(data, kind, frame, frames, players, video, sequence, image, teams, out, dpi) -> None:
    """Draw DATA (a result .npz of `fieldsdk run`, or a clip with ground truth) as a figure."""
    from fieldsdk import plots
    from fieldsdk.io import outputs
    from fieldsdk.result import read_result
    from fieldsdk.pipeline import Pipeline

    sl = _frame_range(frames)                       # a malformed range is refused whatever the kind
    _check_kind_options(kind, {"--frame": frame is not None, "--frames": frames is not None, "--player": bool(players),
                               "--teams": teams is not None, "--image": image is not None})
    result = seq = None
    if _is_result_path(data):
        result = read_result(data)                  # a damaged or foreign .npz: one clear error
        if video is not None:
            pipe = Pipeline()
            opened = pipe.open(video)                # the clip is read once
            if sequence is None and len(opened.names) > 1:
                sequence = result.sequence          # a FIFA directory: the result names its clip
            seq = pipe.load(opened, sequence)
            result = outputs.attach_ground_truth(result, seq, result_file=data, clip=video)
    else:
        if video is not None:
            raise click.UsageError("--video goes with a result .npz; DATA is already a clip")
        seq = Pipeline().load(data, sequence)
    subject = result if result is not None else seq
    n = result.valid.shape[1] if result is not None else seq.num_players
    _check_players(players, n)
    if frame is not None:
        _check_frame(frame, result.valid.shape[0] if result is not None else seq.observations.shape[0])
    frame = 0 if frame is None else frame
    labels = None if teams is None else _team_labels(teams, subject.player_ids or [str(i) for i in range(n)])
    if kind == "overlay":
        if seq is None:
            raise InputError("the overlay needs the clip's cameras: pass --video CLIP with the result",
                             file=str(data))
        fig = plots.plot_overlay(seq, frame, result=result, image=image, teams=labels)
    elif kind == "top":
        fig = plots.plot_positions(subject, frame, teams=labels)
    elif kind == "skeleton3d":
        fig = plots.plot_skeleton_3d(subject, frame, players=list(players) or None, teams=labels)
    elif kind == "trajectories":
        fig = plots.plot_trajectories(subject, frames=sl, teams=labels)
    else:
        fig = plots.plot_heatmap(subject, frames=sl, players=list(players) or None)
    path = plots.save_figure(fig, out, dpi=dpi)
    click.echo(f"wrote {path}")


def _is_result_path(data: Path) -> bool:
    """A ``.npz`` is a result file (read and checked as one) unless an installed pose source reads it;
    a ``.json`` is one when the document says so (``fieldsdk run --format json``)."""
    from fieldsdk.io import outputs
    from fieldsdk.pipeline import Pipeline

    if data.suffix.lower() == ".json" and not data.is_dir():
        return outputs.is_result_file(data)
    if data.suffix.lower() != ".npz" or data.is_dir():
        return False
    try:
        Pipeline().source_for(data)
    except InputError:
        return True
    return False


def _team_labels(path: Path, ids: list[str]) -> list[str]:
    """Team label per track from a JSON object {player id: team}; unlisted tracks are 'other'."""
    mapping = read_json_object(path, "{player id: team label}")
    unknown = sorted(set(mapping) - set(ids))
    if unknown:
        raise InputError(f"ids not in the result: {', '.join(unknown[:5])}; its ids: {', '.join(ids[:8])}"
                         f"{', ...' if len(ids) > 8 else ''}", file=str(path))
    for pid, label in mapping.items():
        if not isinstance(label, str) or not label.strip():
            got = "an empty string" if isinstance(label, str) else f"a JSON {_json_kind(label)}"
            raise InputError(f"player '{pid}': expected a team label (a non-empty string), got {got}",
                             file=str(path), field="teams")
    return [str(mapping.get(i, "other")) for i in ids]


def _json_kind(value) -> str:
    return {list: "array", dict: "object", bool: "boolean", type(None): "null"}.get(
        type(value), "number" if isinstance(value, (int, float)) else type(value).__name__)
