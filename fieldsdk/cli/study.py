"""``fieldsdk study``: train (or reuse) and evaluate the paper's configurations, or run the cross-family protocol; write the report."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from fieldsdk.cli.common import parse_key_values

#: options of the paper's study only, and of ``--cross-family`` only (each refused with the other)
PAPER_ONLY = ("reuse", "main_weights", "sets", "ablation_sets", "only", "max_test_sequences", "notes")
CROSS_FAMILY_ONLY = ("data", "protocol", "models", "smoothers", "train_config", "train_sets", "train", "sequences",
                     "frames", "shared_data")


@click.command()
@click.argument("data_root", type=click.Path(path_type=Path), required=False)
@click.option("--out", "-o", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="report directory: report.md, report.html, figures/, results.json")
@click.option("--runs", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="run directories of the trained configurations  [default: OUT/runs]")
@click.option("--quick", is_flag=True,
              help="tiny simulated data (generated into DATA_ROOT when it has no test/; with --cross-family: "
                   "2 clips x 60 frames per set) and a few training steps")
@click.option("--reuse", is_flag=True, help="reuse RUNS/<configuration>/model.safetensors where it exists")
@click.option("--main-weights", type=click.Choice(["train", "shipped"]), default="train", show_default=True,
              help="main MLP/TCN/Transformer rows: the residual runs trained here, or the shipped weights")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
              help="training override for every trained row, e.g. --set optim.steps_per_epoch=100")
@click.option("--ablation-set", "ablation_sets", multiple=True, metavar="KEY=VALUE",
              help="training override for the ablation rows only (on top of --set)")
@click.option("--only", multiple=True, metavar="KEY", help="train only these configurations (e.g. tcn_residual)")
@click.option("--max-test-sequences", type=click.IntRange(min=1), default=None,
              help="evaluate only the first N test sequences (default: all)")
@click.option("--n-boot", type=click.IntRange(min=10), default=2000, show_default=True, help="bootstrap replicates")
@click.option("--note", "notes", multiple=True, help="a paragraph for 'where ours differ from the paper' (repeatable)")
@click.option("--cross-family", is_flag=True,
              help="the cross-family protocol instead (issue 11): train on some observation-model families, "
                   "test on held-out ones (no DATA_ROOT; the options below)")
@click.option("--data", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="--cross-family: where the simulated sets go (reused when complete)  [default: OUT/data]")
@click.option("--protocol", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="--cross-family: protocol TOML (training and held-out families, sets)  "
                   "[default: docs/accuracy.md's]")
@click.option("--model", "models", multiple=True, metavar="LABEL=REFINER[:WEIGHTS][@KEY=VALUE,...]",
              help="--cross-family: evaluate this refiner (WEIGHTS: a file or a shipped variant, e.g. tcn:paper) "
                   "instead of training one (repeatable)")
@click.option("--smoother", "smoothers", multiple=True, metavar="NAME",
              help="--cross-family: smoothers besides none (repeatable)  [default: rts]")
@click.option("--train/--no-train", "train", default=None,
              help="--cross-family: train a refiner on the training families  [default: when no --model]")
@click.option("--train-config", default=None, metavar="NAME|FILE",
              help="--cross-family: training config  [default: the protocol's, tcn_finetune]")
@click.option("--train-set", "train_sets", multiple=True, metavar="KEY=VALUE",
              help="--cross-family: training override on top of the protocol's, e.g. --train-set optim.epochs=10")
@click.option("--sequences", type=click.IntRange(min=1), default=None,
              help="--cross-family: clips per evaluation set  [default: the protocol's, 6]")
@click.option("--frames", type=click.IntRange(min=2), default=None,
              help="--cross-family: frames per clip of an evaluation set  [default: the protocol's, 500]")
@click.option("--shared-data", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="--cross-family: the real data directory (FIFA cameras, DeepMimic motion capture)  "
                   "[default: $FIELDSDK_SHARED_DATA, else ../shared/data]; sets needing it are skipped without it")
@click.option("--quiet", "-q", is_flag=True, help="no progress bars")
@click.pass_context
def study(ctx, data_root, out, runs, quick, reuse, main_weights, sets, ablation_sets, only, max_test_sequences,
          n_boot, notes, cross_family, data, protocol, models, smoothers, train, train_config, train_sets, sequences,
          frames, shared_data, quiet) -> None:
    """Train or reuse every configuration of the paper on DATA_ROOT (train/val/test) and write a report to OUT.

    With --cross-family: simulate the protocol's in-family and held-out family sets, train the refiner on the
    training families (or take --model weights), evaluate geometry only and each model with each smoother,
    and write the report (in-family vs out-of-family error, paired intervals, per-axis bias, issue 11's targets).
    """
    given = {name for name in PAPER_ONLY + CROSS_FAMILY_ONLY
             if ctx.get_parameter_source(name) is not click.core.ParameterSource.DEFAULT}
    command = "fieldsdk " + " ".join(sys.argv[1:]) if sys.argv[1:2] == ["study"] else ""
    if cross_family:
        wrong = sorted(given & set(PAPER_ONLY))
        if data_root is not None:
            raise click.UsageError("--cross-family simulates its own data: give --data DIR instead of DATA_ROOT")
        if wrong:
            raise click.UsageError(f"--cross-family does not take {', '.join(_flag(w) for w in wrong)} "
                                   "(an option of the paper's study)")
        _cross_family(out, runs, quick, n_boot, data, protocol, models, smoothers, train, train_config, train_sets,
                      sequences, frames, shared_data, quiet, command)
        return
    wrong = sorted(given & set(CROSS_FAMILY_ONLY))
    if wrong:
        raise click.UsageError(f"{', '.join(_flag(w) for w in wrong)} needs --cross-family")
    if data_root is None:
        raise click.UsageError("Missing argument 'DATA_ROOT' (or pass --cross-family)")
    from fieldsdk.evaluation import paper_study
    from fieldsdk.evaluation.study_report import write_study_report

    budget = dict(paper_study.SHORT_BUDGET)
    if quick:
        budget.update(paper_study.QUICK_BUDGET)
    budget.update(parse_key_values(sets, "--set"))
    plan = paper_study.StudyPlan(
        data_root=data_root, out=out, runs=runs, main_weights=main_weights, reuse=reuse, budget=budget,
        ablation_budget=parse_key_values(ablation_sets, "--ablation-set"),
        only=list(only) or None, max_test_sequences=max_test_sequences, n_boot=n_boot, quick=quick,
        command=command)
    # before any data is simulated or anything trained
    paper_study.check_plan(plan, {"only": "--only", "budget": "--set", "ablation_budget": "--ablation-set"})
    if quick:
        paper_study.prepare_quick_data(data_root, progress=not quiet)
    res = paper_study.run_paper_study(plan, progress=not quiet, log=click.echo)
    paths = write_study_report(res, out, notes=list(notes))
    click.echo(f"wrote {', '.join(str(p) for p in paths.values())}")


def _flag(param: str) -> str:
    names = {"sets": "--set", "ablation_sets": "--ablation-set", "notes": "--note", "models": "--model",
             "smoothers": "--smoother", "train_sets": "--train-set", "train": "--train/--no-train"}
    return names.get(param, "--" + param.replace("_", "-"))


def _cross_family(out, runs, quick, n_boot, data, protocol, models, smoothers, train, train_config, train_sets,
                  sequences, frames, shared_data, quiet, command) -> None:
    from fieldsdk.evaluation.cross_family.study import CrossFamilyPlan, parse_model, run_cross_family
    from fieldsdk.evaluation.cross_family.protocol import load_protocol
    from fieldsdk.evaluation.cross_family.report import write_cross_family_report

    plan = CrossFamilyPlan(
        out=out, data=data, runs=runs, protocol=load_protocol(protocol), models=[parse_model(m) for m in models],
        train=train, train_config=train_config, train_overrides=parse_key_values(train_sets, "--train-set"),
        smoothers=list(smoothers) if smoothers else ["rts"], sequences=sequences, frames=frames,
        shared_data=shared_data, n_boot=n_boot, quick=quick, command=command)
    res = run_cross_family(plan, progress=not quiet, log=click.echo)
    paths = write_cross_family_report(res, out)
    click.echo(f"wrote {', '.join(str(p) for p in paths.values())}")
