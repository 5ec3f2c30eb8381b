"""An in-condition reference for ``bench_adapt.py``: fine-tune a trained refiner WITH labels on a condition.

Starts from the source weights (their feature and target statistics kept), trains with the
ordinary supervised objective (:func:`fieldsdk.training.losses.refiner_loss`) on DATA/train
for a fixed wall-clock budget, evaluates on DATA/val every ``--eval-every`` steps and keeps
the best. This is what adaptation could reach with ground truth in the same time; it is an
upper reference, not something a user without labels can run.

    .venv/bin/python benchmarks/finetune_supervised.py DATA --out runs/ft.safetensors [--minutes 10]

Simulator data only (``fieldsdk synth`` with the condition's settings).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from fieldsdk.refiners.weights import default_weights_path, load_model, save_model
from fieldsdk.training.dataset import load_split_sequences
from fieldsdk.training.simulated_adaptation import SimulateConfig, finetune


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", type=Path)
    ap.add_argument("--weights", type=Path, default=default_weights_path("tcn"))
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--batch-size", type=int, default=64)
    ap.add_argument("--eval-every", type=int, default=100)
    ap.add_argument("--max-val-sequences", type=int, default=3)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    model = load_model(args.weights)
    # the fine-tuning loop of adapt --method simulate, here on the condition's labelled clips
    cfg = SimulateConfig(minutes=args.minutes, lr=args.lr, batch_size=args.batch_size, eval_every=args.eval_every)
    tuned, ft = finetune(model, load_split_sequences(args.data, "train"),
                         load_split_sequences(args.data, "val", args.max_val_sequences), cfg,
                         initializer=model.spec.initializer, name="labelled")
    for step, e in ft["history"]:
        print(f"step {step}: val root error {e:.2f} cm" + (" (source)" if step == 0 else ""))
    save_model(args.out, tuned, training={**model.metadata.get("training", {}),
                                          "supervised_finetune": {"data": str(args.data), "steps": ft["steps_run"],
                                                                  "best_step": ft["best_step"], "lr": args.lr}},
               metrics={"val_root_error_cm": ft["val_best_cm"]})
    print(f"best step {ft['best_step']} of {ft['steps_run']}: val root error {ft['val_best_cm']:.2f} cm -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
