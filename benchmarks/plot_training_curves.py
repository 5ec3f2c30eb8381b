"""Validation root error per epoch of training runs, one line each (a picture for docs/refiners.md).

    python benchmarks/plot_training_curves.py runs/ship/mlp runs/ship/tcn ... --out docs/img/refiner_training.png

Reads each run's ``history.json`` (or ``last.json`` of an interrupted run). The dashed line
is the geometry-only (initializer) error on the same validation player-frames.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def history(run: Path) -> list[dict]:
    if (run / "history.json").is_file():
        return json.loads((run / "history.json").read_text())
    return json.loads((run / "last.json").read_text())["history"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
    init = None
    for run in args.runs:
        h = history(run)
        cfg = json.loads((run / "last.json").read_text())["config"]
        steps = [(r["epoch"] + 1) * cfg["optim"]["steps_per_epoch"] for r in h]
        ax.plot(steps, [r["val_root_error_cm"] for r in h], marker=".", label=f"{run.name} ({cfg['mode']})")
        init = h[0]["val_init_root_error_cm"]
    if init is not None:
        ax.axhline(init, ls="--", c="gray", label="geometry only (ray-ground)")
    ax.set_xlabel("training steps (batches of 64 windows)")
    ax.set_ylabel("validation root error (cm)")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    ax.set_title("Refiner training on simulated data (fieldsdk synth, our own)")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
