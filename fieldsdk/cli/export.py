"""``fieldsdk export``: results to Parquet, CSV, kloppy, the FIFA submission, rerun."""

from __future__ import annotations

from pathlib import Path

import click

from fieldsdk.core.errors import InputError
from fieldsdk.cli.common import read_json_object


@click.command()
@click.argument("results", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--format", "-f", "fmt", required=True,
              type=click.Choice(("parquet", "csv", "kloppy", "fifa-submission", "rerun")),
              help="parquet/csv: tidy long table (one row per frame, player, joint); kloppy: kloppy's "
                   "tracking table of pitch positions (.parquet or .csv); fifa-submission: the challenge's "
                   "submission.npz; rerun: a .rrd recording of 3D skeletons on the pitch")
@click.option("--out", "-o", type=click.Path(path_type=str), required=True,
              help="output file, or a directory (one that exists, or a name ending in '/'): "
                   "DIR/{sequence}.csv, DIR/submission.npz, ...; a directory for rerun with several results")
@click.option("--video", "-v", type=click.Path(path_type=Path),
              help="the clip (video.json or FIFA directory) the results came from: adds ground truth "
                   "(root_error, joint_error columns; ground-truth skeletons in rerun)")
@click.option("--include-absent", is_flag=True, help="tables: keep rows of player-frames without a box")
@click.option("--coordinates", default=None, metavar="SYSTEM",
              help="kloppy: target coordinate system, e.g. kloppy, tracab, secondspectrum, opta "
                   "(default fieldsdk's: centre origin, metres, y away from the main camera)")
@click.option("--teams", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="kloppy: JSON object mapping player ids to \"home\" or \"away\"")
def export(results, fmt, out, video, include_absent, coordinates, teams) -> None:
    """Export RESULTS (result .npz or .json files of `fieldsdk run`) to another tool's format."""
    from fieldsdk import export as ex
    from fieldsdk.io.outputs import attach_ground_truth
    from fieldsdk.result import read_result

    for name, value in (("--include-absent", include_absent or None), ("--coordinates", coordinates),
                        ("--teams", teams)):
        if value is not None and fmt not in {"--include-absent": ("parquet", "csv"),
                                             "--coordinates": ("kloppy",), "--teams": ("kloppy",)}[name]:
            raise click.UsageError(f"{name} does not apply to --format {fmt}")
    if coordinates is not None:
        from fieldsdk.export.kloppy import coordinate_system_names

        names = coordinate_system_names()
        if coordinates.lower() not in names:
            raise click.BadParameter(f"unknown coordinate system '{coordinates}'; expected one of "
                                     f"{', '.join(names)} (or leave it out: fieldsdk's own)",
                                     param_hint="--coordinates")
    seen: dict[Path, Path] = {}
    for p in results:
        key = p.resolve() if p.exists() else p
        if key in seen:
            raise InputError("the same result file is given twice: two results would share a sequence name; "
                             "give each result file once", file=str(p))
        seen[key] = p
    loaded = [read_result(p) for p in results]
    by_name: dict[str, Path] = {}
    for p, r in zip(results, loaded):
        if r.sequence in by_name:
            raise InputError(f"two results share a sequence name ('{r.sequence}', also in {by_name[r.sequence]}); "
                             "the export tells clips apart by it: give each clip's result once", file=str(p))
        by_name[r.sequence] = p
    team_map = None
    if teams is not None:
        from fieldsdk.export.kloppy import check_teams

        team_map = read_json_object(teams, '{player id: "home" | "away"}')
        for r in loaded:
            check_teams(team_map, ex.player_names(r), r.sequence, file=str(teams))
    if not (fmt == "rerun" and len(loaded) > 1):     # the name's suffix, before any clip is read
        ex.check_suffix(ex._target(out, fmt, loaded), fmt)
    if video is not None:
        from fieldsdk.pipeline import Pipeline      # here: exporting alone needs no torch

        pipe = Pipeline()
        opened = pipe.open(video)                    # the clip is read once
        names = opened.names
        with_gt = []
        for p, r in zip(results, loaded):
            name = r.sequence if len(names) > 1 else None
            if name is not None and name not in names:
                raise InputError(f"has no sequence '{r.sequence}' (available: {', '.join(names)})", file=str(video))
            with_gt.append(attach_ground_truth(r, pipe.load(opened, name), result_file=p, clip=video))
        loaded = with_gt
    written = ex.export(loaded, out, fmt, include_absent=include_absent or None,
                        coordinate_system=coordinates, teams=team_map)
    for p in written:
        click.echo(f"wrote {p}")
