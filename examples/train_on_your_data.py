"""Training a refiner on your own FIFA-layout data, from Python.

    python examples/train_on_your_data.py DATA --out runs/my_tcn [--arch tcn] [--epochs 20]
    python examples/train_on_your_data.py --out runs/demo       # a tiny simulated data set

``DATA`` is a directory with ``train/`` and ``val/`` (and optionally ``test/``) below it,
each a FIFA Skeletal Tracking Light directory *with ground truth*: ``cameras/`` (per-frame
``R``, ``t``), ``boxes/``, ``skel_2d/``, ``skel_3d/``, ``joints_3d_gt/``, ``sequences.txt``
(see docs/formats.md). Without ``DATA`` the script simulates a tiny data set with
``fieldsdk.synth`` (generated, not real) so that it runs anywhere in a minute.

This is what ``fieldsdk train DATA --config tcn --out OUT`` does, spelled out in the
Python API: a typed config (one of the built-in TOML configs plus overrides), the
training loop (checkpoints every epoch, ``resume=True`` continues), then the trained
weights used by the ordinary ``Pipeline`` through the refiner's ``weights`` option and
compared with geometry alone on the held-out split.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from fieldsdk import InputError, Pipeline
from fieldsdk.training import load_config, train


def check_layout(root: Path, splits=("train", "val")) -> None:
    """Fail early, in one line, when ``root`` is not a training data root."""
    from fieldsdk.io.fifa import is_fifa_dir

    for split in splits:
        d = root / split
        if not is_fifa_dir(d):
            raise InputError(f"expected a FIFA-layout directory '{split}/' (cameras/, boxes/, skel_2d/, "
                             "skel_3d/, joints_3d_gt/, sequences.txt)", file=str(root))
        if not (d / "joints_3d_gt").is_dir():
            raise InputError("training needs ground truth: no joints_3d_gt/ directory", file=str(d))


def simulated_data(root: Path, seed: int = 0) -> Path:
    """A tiny simulated data root (6 clips x 120 frames, rig-disjoint train/val/test)."""
    from fieldsdk.synth import generate_dataset

    generate_dataset(root, n_sequences=6, frames=120, seed=seed, split=True, progress=False, clips_per_rig=1,
                     val_fraction=1 / 6, test_fraction=1 / 6)
    return root


def evaluate(data_root: Path, split: str, refiner: str, weights: Path | None) -> dict[str, float]:
    """Root error (cm) of ray-ground + ``refiner`` over every clip of ``split``."""
    pipe = Pipeline(initializer="ray-ground", refiner=refiner,
                    refiner_config={"weights": str(weights)} if weights else {})
    errors, n = [], 0
    for result in pipe.run_all(data_root / split):
        m = result.metrics()
        if m and m["evaluated"]:
            errors.append(m["root_error_cm"] * m["evaluated"])
            n += m["evaluated"]
    return {"root_error_cm": float(np.sum(errors) / n) if n else float("nan"), "player_frames": n}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data", nargs="?", type=Path, help="root with train/ and val/ (default: simulate a tiny one)")
    ap.add_argument("--out", type=Path, required=True, help="run directory: checkpoints, history, model")
    ap.add_argument("--arch", default="tcn", help="built-in config: mlp, tcn, transformer, tcn_direct")
    ap.add_argument("--epochs", type=int, default=None, help="override optim.epochs")
    ap.add_argument("--steps-per-epoch", type=int, default=None, help="override optim.steps_per_epoch")
    ap.add_argument("--resume", action="store_true", help="continue from the last checkpoint in --out")
    args = ap.parse_args(argv)

    tmp = None
    if args.data is None:
        tmp = tempfile.TemporaryDirectory()
        data_root = simulated_data(Path(tmp.name) / "synth")
        print(f"simulated a tiny data set in {data_root} (fieldsdk.synth: generated, not real)")
        epochs = args.epochs or 2
        steps = args.steps_per_epoch or 10
    else:
        data_root = args.data
        epochs, steps = args.epochs, args.steps_per_epoch
    try:
        check_layout(data_root)
        overrides = {k: v for k, v in {"optim.epochs": epochs, "optim.steps_per_epoch": steps}.items()
                     if v is not None}
        cfg = load_config(args.arch, overrides)
        print(f"training {cfg.arch} ({cfg.mode} on {cfg.initializer}), {cfg.optim.epochs} epochs")
        summary = train(cfg, data_root, args.out, resume=args.resume, progress=False)
        model = Path(summary["model"])
        print(f"best epoch {summary['best_epoch'] + 1}: val root error {summary['best_val_root_error_cm']:.2f} cm "
              f"-> {model}")
        held_out = "test" if (data_root / "test").is_dir() else "val"
        report = {"summary": summary, "split": held_out,
                  "geometry_only": evaluate(data_root, held_out, "none", None),
                  "trained": evaluate(data_root, held_out, cfg.arch, model)}
        g, t = report["geometry_only"], report["trained"]
        print(f"{held_out} split, {g['player_frames']} player-frames: ray-ground alone {g['root_error_cm']:.2f} cm, "
              f"+ {cfg.arch} {t['root_error_cm']:.2f} cm root error")
        print(f"use it: fieldsdk run CLIP -i {cfg.initializer} -r {cfg.arch} -R weights={model} --out poses.npz")
        return report
    finally:
        if tmp is not None:
            tmp.cleanup()


if __name__ == "__main__":
    main(sys.argv[1:])
