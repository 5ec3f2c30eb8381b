"""``fieldsdk evaluate``: predictions or pipelines against ground truth, every metric with 95 % intervals."""

from __future__ import annotations

from pathlib import Path

import click

from fieldsdk.cli.common import check_writable, parse_key_values


@click.command()
@click.argument("data", type=click.Path(exists=True, path_type=Path))
@click.option("--pred", "preds", multiple=True, type=click.Path(exists=True, path_type=Path),
              help="a result file of `fieldsdk run`, or a directory of them (repeatable)")
@click.option("--refiner", "-r", "refiners", multiple=True, metavar="[LABEL=]REFINER[:WEIGHTS][@KEY=VALUE,...]",
              help="run the pipeline with this refiner plugin ('none': geometry only; repeatable); after @, "
                   "this row's own refiner options, e.g. -r tcn -r fast=tcn@windowing=full")
@click.option("--initializer", "-i", default=None, help="initializer plugin of --refiner rows  [default: each row's "
              "refiner's trained one; ray-ground for 'none']")
@click.option("--initializer-opt", "-I", multiple=True, metavar="KEY=VALUE", help="initializer config")
@click.option("--refiner-opt", "-R", multiple=True, metavar="KEY=VALUE", help="config of every learned --refiner")
@click.option("--smoother", default=None, help="smoother plugin after every --refiner row ('none': the refiner's "
              "own output)  [default: rts, as fieldsdk run]")
@click.option("--smoother-opt", multiple=True, metavar="KEY=VALUE", help="smoother config of every --refiner row")
@click.option("--sequence", "-s", multiple=True, metavar="NAME", help="evaluate only this sequence (repeatable)")
@click.option("--pose-source", default="auto", show_default=True, help="pose-source plugin reading DATA")
@click.option("--pose-source-opt", multiple=True, metavar="KEY=VALUE",
              help="pose-source config, e.g. fps=25 or 'image_size=[1280, 720]' for a FIFA-layout directory")
@click.option("--format", "fmt", type=click.Choice(["table", "json", "csv"]), default="table", show_default=True,
              help="a table on the terminal, or JSON / CSV (all metrics, intervals, counts)")
@click.option("--out", "-o", type=click.Path(dir_okay=False, path_type=Path), help="write the output here (atomically)")
@click.option("--breakdowns", type=click.Path(file_okay=False, path_type=Path),
              help="also write breakdowns.json and PNG figures (matplotlib) into this directory")
@click.option("--reference", default=None, help="label of the MLP row for the per-regime gains (default: the mlp row)")
@click.option("--n-boot", type=click.IntRange(min=10), default=2000, show_default=True, help="bootstrap replicates")
@click.option("--threads", type=click.IntRange(min=1), default=1, show_default=True, help="torch CPU threads")
@click.option("--quiet", "-q", is_flag=True, help="no progress bars")
def evaluate(data, preds, refiners, initializer, initializer_opt, refiner_opt, smoother, smoother_opt, sequence,
             pose_source, pose_source_opt, fmt, out, breakdowns, reference, n_boot, threads, quiet) -> None:
    """Evaluate on DATA (FIFA-layout directory or video.json with ground truth): --pred files and/or --refiner rows.

    Several methods are compared with the first by paired differences ("B − A"); the --pred
    methods come first (in the order given), then the --refiner rows.
    """
    import torch

    from fieldsdk.core.errors import InputError
    from fieldsdk.evaluation import evaluator, tables
    from fieldsdk.evaluation.study import ModelRow
    from fieldsdk.io.atomic import atomic_path

    torch.set_num_threads(threads)
    if not preds and not refiners:
        raise InputError("nothing to evaluate: give --pred PRED and/or --refiner REFINER")
    rows = [ModelRow.parse(r) for r in refiners]
    if out is not None:
        check_writable(out, "--out", "nothing was evaluated")   # before the evaluation, not after it
    if reference is not None:
        if breakdowns is None:
            raise click.UsageError("--reference names the reference row of --breakdowns; give --breakdowns DIR too")
        labels = [str(p) for p in preds] + [row.label for row in rows]    # the report's method labels
        if reference not in labels:
            raise click.BadParameter(f"'{reference}' is not the label of a method evaluated here; expected one of "
                                     f"{', '.join(labels)}", param_hint="--reference")
    report = evaluator.evaluate_all(
        data, predictions=preds, rows=rows, initializer=initializer,
        initializer_config=parse_key_values(initializer_opt, "--initializer-opt"),
        refiner_config=parse_key_values(refiner_opt, "--refiner-opt"), sequences=list(sequence) or None,
        smoother=smoother, smoother_config=parse_key_values(smoother_opt, "--smoother-opt"),
        n_boot=n_boot, progress=not quiet, pose_source=pose_source,
        pose_source_config=parse_key_values(pose_source_opt, "--pose-source-opt"))
    text = tables.render(report, fmt)
    if out is not None:
        with atomic_path(out) as tmp:
            Path(tmp).write_text(text + "\n", encoding="utf-8")
        click.echo(f"wrote {out}", err=True)
    else:
        click.echo(text)
    if breakdowns is not None:
        from fieldsdk.evaluation.figures import write_breakdowns

        ref = reference or report.roles.get("reference")
        paths = write_breakdowns(report.methods, breakdowns, reference=ref,
                                 temporal=report.roles.get("temporal") if not reference else
                                 [m.label for m in report.methods if m.label != ref])
        click.echo(f"wrote {', '.join(str(p) for p in paths.values())}", err=True)
