"""``fieldsdk plot``: pictures of a result or a clip."""

from __future__ import annotations

from pathlib import Path

import click

from fieldsdk.core.errors import InputError
from fieldsdk.cli.common import read_json_object

KINDS = ("top", "trajectories", "heatmap", "skeleton3d", "overlay")
#: the --dpi range: below it a figure is unreadable, above it a raster figure takes gigabytes
DPI_MIN, DPI_MAX = 10, 1200


def _frame_range(text: str | None):
    if text is None:
        return None
    start, sep, stop = text.partition(":")
    try:
        return slice(int(start) if start else None, int(stop) if stop else None) if sep else \
            slice(int(start), int(start) + 1)
    except ValueError:
        raise click.BadParameter(f"expected START:STOP frame numbers, got '{text}'", param_hint="--frames")


@click.command()
@click.argument("data", type=click.Path(path_type=Path))
@click.option("--kind", "-k", type=click.Choice(KINDS), default="top", show_default=True,
              help="top: positions at a frame; trajectories; heatmap; skeleton3d: 3D skeletons at a frame; "
                   "overlay: the broadcast frame with projected skeletons, boxes and pitch lines")
@click.option("--frame", "-f", type=int, default=0, show_default=True,
              help="frame for top, skeleton3d and overlay (negative counts from the end)")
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

    result = seq = None
    if _is_result_path(data):
        result = read_result(data)                  # a damaged or foreign .npz: one clear error
        if video is not None:
            pipe = Pipeline()
            opened = pipe.open(video)                # the clip is read once
            if sequence is None and len(opened.names) > 1:
                sequence = result.sequence          # a FIFA directory: the result names its clip
            seq = pipe.load(opened, sequence)
            result = outputs.attach_ground_truth(result, seq)
    else:
        if video is not None:
            raise click.UsageError("--video goes with a result .npz; DATA is already a clip")
        seq = Pipeline().load(data, sequence)
    subject = result if result is not None else seq
    n = result.valid.shape[1] if result is not None else seq.num_players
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
        fig = plots.plot_trajectories(subject, frames=_frame_range(frames), teams=labels)
    else:
        fig = plots.plot_heatmap(subject, frames=_frame_range(frames), players=list(players) or None)
    path = plots.save_figure(fig, out, dpi=dpi)
    click.echo(f"wrote {path}")


def _is_result_path(data: Path) -> bool:
    """A ``.npz`` is a result file (read and checked as one) unless an installed pose source reads it."""
    from fieldsdk.pipeline import Pipeline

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
    return [str(mapping.get(i, "other")) for i in ids]
