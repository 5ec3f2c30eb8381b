"""Compare trained refiners on one test directory, paired against the first (recipe ablations).

One command, one table (markdown): per run directory (or weights file) the root error with a
95 % sequence-cluster bootstrap interval, without and with the ``rts`` smoother, and the
paired difference (with ``rts``) against the first run and against geometry only.

Example (simulator data)::

    python benchmarks/compare_recipes.py D/drbig/test runs/rec_paper runs/rec_plain --max-sequences 8
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from fieldsdk.evaluation.paired import compare, player_frame_errors
from fieldsdk.refiners.weights import load_model


def _ci(iv) -> str:
    return f"{iv.estimate * 100:.1f} [{iv.low * 100:.1f}, {iv.high * 100:.1f}]"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("data", help="FIFA-layout directory with joints_3d_gt/")
    ap.add_argument("runs", nargs="+", help="run directories (their model.safetensors) or weights files")
    ap.add_argument("--max-sequences", type=int, default=None)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    refiners = {"geometry": ("none", {})}
    for r in args.runs:
        path = Path(r) / "model.safetensors" if Path(r).is_dir() else Path(r)
        refiners[Path(r).stem if path.name != "model.safetensors" else Path(r).name] = (
            load_model(path).spec.arch, {"weights": str(path)})
    smoothers = {"none": ("none", {}), "rts": ("rts", {})}
    res = player_frame_errors(args.data, refiners, smoothers, max_sequences=args.max_sequences)
    labels = list(refiners)
    first = labels[1]
    print(f"| run | no smoother | with rts | vs {first} (rts) | vs geometry (rts) |")
    print("|---|---:|---:|---:|---:|")
    for k in labels:
        row = [k, _ci(res[(k, "none")].mean()), _ci(res[(k, "rts")].mean())]
        row.append("" if k in (first, "geometry") else _ci(compare(res[(first, "rts")], res[(k, "rts")])))
        row.append("" if k == "geometry" else _ci(compare(res[("geometry", "rts")], res[(k, "rts")])))
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
