"""``fieldsdk run`` and ``fieldsdk demo``."""

from __future__ import annotations

import json
from pathlib import Path

import click
from tqdm import tqdm

from ..errors import InputError
from ..io import outputs
from ..pipeline import Pipeline
from ..result import Result


def _parse_options(pairs: tuple[str, ...], flag: str) -> dict:
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise click.BadParameter(f"expected KEY=VALUE, got '{pair}'", param_hint=flag)
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def format_summary(s: dict) -> str:
    inv = ", ".join(f"{k.lower()} {v}" for k, v in s["invalid"].items()) or "none"
    line = (f"{s['sequence']}: {s['frames']} frames, {s['tracks']} tracks, "
            f"{s['valid']}/{s['player_frames_present']} player-frames valid (invalid: {inv})")
    m = s.get("metrics")
    if m:
        line += (f"; root error {m['root_error_cm']:.2f} cm, World MPJPE {m['world_mpjpe_cm']:.2f} cm "
                 f"over {m['evaluated']} player-frames")
    return line


def write_outputs(results: list[Result], out: Path, fmt: str, multi: bool) -> list[Path]:
    if fmt == "fifa-submission":
        target = out if out.suffix == ".npz" else out / "submission.npz"
        return [outputs.write_fifa_submission(results, target)]
    suffix = ".json" if fmt == "json" else ".npz"
    if not multi:
        target = out if out.suffix else out.with_suffix(suffix)
        return [outputs.write_result(results[0], target, format=fmt)]
    if out.suffix:
        raise InputError(f"{len(results)} sequences need an output directory, not a file "
                         f"(or pick one with --sequence)", file=str(out))
    return [outputs.write_result(r, out / f"{r.sequence}{suffix}", format=fmt) for r in results]


@click.command()
@click.argument("data", type=click.Path(path_type=Path))
@click.option("--sequence", "-s", multiple=True, help="run only this sequence (repeatable)")
@click.option("--initializer", "-i", default="ray-ground", show_default=True, help="initializer plugin")
@click.option("--initializer-opt", "-I", multiple=True, metavar="KEY=VALUE", help="initializer config")
@click.option("--refiner", "-r", default="none", show_default=True, help="refiner plugin")
@click.option("--refiner-opt", "-R", multiple=True, metavar="KEY=VALUE", help="refiner config")
@click.option("--pose-source", default="auto", show_default=True, help="pose-source plugin")
@click.option("--calibration-source", default=None, help="calibration-source plugin overriding cameras")
@click.option("--calibration", type=click.Path(path_type=Path), help="path the calibration source reads")
@click.option("--out", "-o", type=click.Path(path_type=Path), default=Path("poses.npz"), show_default=True,
              help="output file (one sequence) or directory (several)")
@click.option("--format", "fmt", type=click.Choice(outputs.FORMATS), default="npz", show_default=True)
@click.option("--quiet", "-q", is_flag=True, help="no progress bar or summary")
def run(data, sequence, initializer, initializer_opt, refiner, refiner_opt, pose_source,
        calibration_source, calibration, out, fmt, quiet) -> None:
    """Run the pipeline on DATA (a video.json file or a FIFA-layout directory)."""
    pipe = Pipeline(
        pose_source=pose_source, initializer=initializer,
        initializer_config=_parse_options(initializer_opt, "--initializer-opt"),
        refiner=refiner, refiner_config=_parse_options(refiner_opt, "--refiner-opt"),
        calibration_source=calibration_source, calibration_path=calibration)
    names = pipe.sequence_names(data)
    if sequence:
        missing = [s for s in sequence if s not in names]
        if missing:
            raise InputError(f"sequence '{missing[0]}' not found; available: {', '.join(names)}",
                             file=str(data))
        names = list(sequence)
    results = []
    for name in tqdm(names, desc="sequences", unit="seq", disable=quiet or len(names) < 2):
        results.append(pipe.process(pipe.load(data, name)))
    paths = write_outputs(results, out, fmt, multi=len(results) > 1)
    if not quiet:
        for r in results:
            click.echo(format_summary(r.summary()))
        click.echo(f"wrote {', '.join(str(p) for p in paths)}")


@click.command()
@click.option("--out", "-o", type=click.Path(path_type=Path), default=Path("out/demo"), show_default=True)
def demo(out: Path) -> None:
    """Run the main job on the built-in example clip and print what it measured."""
    from ..demo import run_demo

    run_demo(out, echo=click.echo)
