"""``fieldsdk train``, ``fieldsdk refiners`` and ``fieldsdk bench-refiners``."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import click

from fieldsdk.cli.common import check_writable, parse_key_values
from fieldsdk.core.errors import InputError
from fieldsdk.io.atomic import atomic_path


@click.command()
@click.argument("data", nargs=-1, required=True, type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--config", "config", default="tcn", show_default=True,
              help="TOML training config, or a built-in name (mlp, tcn, transformer, tcn_direct, tcn_finetune, "
                   "tcn_general, mlp_general; fieldsdk/training/configs/)")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="run directory: checkpoints, history.json, model.safetensors")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
              help="override a config field, e.g. --set optim.epochs=10 --set mode=direct")
@click.option("--val-data", "val_data", multiple=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="select the model on this root's val split instead of DATA's (repeatable; e.g. an "
                   "out-of-family validation set); DATA then needs no val split")
@click.option("--resume", is_flag=True,
              help="continue from OUT/last.safetensors; where there is none yet, start from scratch (with a "
                   "note saying so), so that a job restarted after a crash or pre-emption can always pass it")
@click.option("--install", type=click.Path(dir_okay=False, path_type=Path),
              help="also copy the selected model here (e.g. fieldsdk/refiners/shipped/tcn.safetensors); "
                   "checked to be writable before training starts")
@click.option("--quiet", "-q", is_flag=True, help="no progress bars")
def train(data: tuple[Path, ...], config: str, out: Path, sets: tuple[str, ...], val_data: tuple[Path, ...],
          resume: bool, install: Path | None, quiet: bool) -> None:
    """Train a refiner on DATA (a root with train/ and val/ FIFA-layout directories with joints_3d_gt).

    Several roots pool their splits (e.g. clips on the operator camera and on real camera rigs).
    """
    from fieldsdk.training import load_config
    from fieldsdk.training import train as run_training

    overrides = parse_key_values(sets, "--set")
    if val_data:
        overrides["data.val_roots"] = [str(p) for p in val_data]
    from fieldsdk.io.outputs import json_safe

    cfg = load_config(config, overrides)
    if install is not None:
        check_writable(install, "--install")     # before the training, not after it
    summary = run_training(cfg, list(data), out, resume=resume, progress=not quiet, log=click.echo)
    if int(os.environ.get("RANK", "0")) != 0:     # under torchrun, rank 0 alone reports (and installs)
        return
    click.echo(json.dumps(json_safe(summary), indent=1, allow_nan=False))
    if install is not None:
        try:
            with atomic_path(install) as tmp:       # never a half-copied weights file under that name
                shutil.copyfile(summary["model"], tmp)
        except OSError as exc:
            raise InputError(f"--install: could not write the model there ({exc.strerror or exc}); it is in "
                             f"{summary['model']}", file=str(install)) from None
        click.echo(f"installed {summary['model']} -> {install}")


@click.command()
@click.option("--weights", multiple=True, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="describe this weights file (repeatable): network, initializer and its recorded settings, origin")
def refiners(weights: tuple[Path, ...]) -> None:
    """Every learned refiner architecture: parameters, input features, shipped weights.

    With --weights, what each given weights file holds and how it was made instead.
    """
    from fieldsdk.core.errors import WeightsError
    from fieldsdk.refiners.nets import NETS
    from fieldsdk.refiners.weights import default_weights_path, describe_weights, load_model

    if weights:
        for w in weights:
            try:
                click.echo("\n".join(describe_weights(w)))
            except WeightsError as exc:
                raise click.ClickException(str(exc)) from None
        return

    click.echo(f"{'NAME':12} {'PARAMS':>10} {'INPUTS':>6}  WEIGHTS")
    for arch in NETS:
        path = default_weights_path(arch)
        try:
            m = load_model(path, arch=arch)
        except WeightsError as exc:
            click.echo(f"{arch:12} {'-':>10} {'-':>6}  (unavailable: {exc})")
            continue
        metrics = m.metadata.get("metrics", {})
        val, init = metrics.get("val_root_error_cm"), metrics.get("val_init_root_error_cm")
        info = path.name
        if val is not None:      # val sets differ between weights: geometry's error on the same clips for scale
            scale = f", geometry {init:.2f} cm on the same clips" if init is not None else ""
            info = f"{path.name} ({m.spec.mode}, val root error {val:.2f} cm{scale})"
        click.echo(f"{arch:12} {m.num_parameters():>10,} {m.spec.features.size:>6}  {info}")


@click.command("install-weights")
@click.argument("model", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.argument("dest", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--dtype", type=click.Choice(["float32", "float16"]), default="float16", show_default=True,
              help="how the tensors are stored (they are cast to float32 on load)")
def install_weights(model: Path, dest: Path, dtype: str) -> None:
    """Copy trained weights MODEL to DEST (e.g. fieldsdk/refiners/shipped/tcn.safetensors), checked and re-stored."""
    from fieldsdk.refiners.weights import convert_weights, load_model

    if dest.suffix.lower() != ".safetensors":
        raise InputError("install-weights writes a .safetensors file; expected a name ending in .safetensors"
                         + (f", got '{dest.suffix}'" if dest.suffix else ""), file=str(dest))
    out = convert_weights(model, dest, dtype)
    m = load_model(out)
    click.echo(f"{model} -> {out} ({m.spec.arch}, {dtype}, {out.stat().st_size / 1e6:.2f} MB)")


@click.command("soup")
@click.argument("models", nargs=-1, required=True, metavar="[NAME=]WEIGHTS...",
                type=click.Path(dir_okay=False))
@click.option("-o", "--out", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="the averaged weights (.safetensors), written atomically")
@click.option("--mix", default=None, metavar="W1,W2,...",
              help="mixing weights, one per file, normalised to sum to 1 (default: equal)")
@click.option("--dtype", type=click.Choice(["float32", "float16"]), default="float32", show_default=True,
              help="how the tensors are stored")
def soup(models: tuple[str, ...], out: Path, mix: str | None, dtype: str) -> None:
    """Average the parameters of fine-tunes of one source into one refiner: a weight soup, written to --out."""
    from fieldsdk.refiners.soup import save_weight_soup
    from fieldsdk.refiners.weights import describe_weights

    if out.suffix.lower() != ".safetensors":
        raise InputError("soup writes a .safetensors file; expected a name ending in .safetensors", file=str(out))
    names, paths = [], []
    for m in models:
        name, sep, path = m.partition("=")
        if not sep:
            name, path = Path(m).stem, m
        if not Path(path).is_file():
            raise InputError("no such weights file", file=path)
        names.append(name)
        paths.append(Path(path))
    weights = None
    if mix is not None:
        try:
            weights = [float(w) for w in mix.split(",")]
        except ValueError:
            raise InputError(f"--mix: expected numbers separated by commas, e.g. 0.5,0.5; got '{mix}'") from None
    written = save_weight_soup(paths, out, weights, names, dtype=dtype)
    for line in describe_weights(written):
        click.echo(line)


@click.command("bench-refiners")
@click.argument("data", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--split", default="test", show_default=True, help="sub-directory of DATA to evaluate ('' for DATA)")
@click.option("--model", "models", multiple=True, metavar="[LABEL=]REFINER[:WEIGHTS]",
              help="rows to evaluate (default: none, mlp, tcn, transformer with shipped weights)")
@click.option("--initializer", default="ray-ground", show_default=True,
              help="initializer every row starts from (residual models warn if trained on another)")
@click.option("--max-sequences", type=click.IntRange(min=1), default=None,
              help="evaluate only the first N sequences of the split (default: all)")
@click.option("--json", "json_out", type=click.Path(dir_okay=False, path_type=Path), help="also write rows as JSON")
@click.option("--threads", type=click.IntRange(min=1), default=None, help="torch CPU threads (default: torch's)")
@click.option("--smoother", default="none", show_default=True,
              help="smoother after every row's refiner ('none': the refiners alone, as in the docs' tables)")
def bench_refiners(data: Path, split: str, models: tuple[str, ...], initializer: str, max_sequences: int | None,
                   json_out: Path | None, threads: int | None, smoother: str) -> None:
    """Geometry-only vs learned refiners on DATA/SPLIT: root error, World MPJPE, reprojection error."""
    if threads:
        import torch

        torch.set_num_threads(threads)
    from fieldsdk.io.atomic import atomic_path
    from fieldsdk.evaluation.study import DEFAULT_ROWS, ModelRow, format_table, run_study

    rows = [ModelRow.parse(m) for m in models] if models else list(DEFAULT_ROWS)
    if not any(r.refiner == "none" for r in rows):
        rows.insert(0, ModelRow("geometry only", "none"))
    d = data / split if split else data
    res = run_study(d, rows, initializer=initializer, smoother=smoother, max_sequences=max_sequences)
    click.echo(f"data: {d} (initializer {initializer}, smoother {smoother})")
    click.echo(format_table(res))
    if json_out:
        with atomic_path(json_out) as tmp:
            Path(tmp).write_text(json.dumps(res, indent=1))
