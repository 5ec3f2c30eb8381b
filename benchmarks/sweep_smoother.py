"""The ``rts`` smoother's settings swept behind one refiner, which runs once per clip.

    python benchmarks/sweep_smoother.py tcn D/val/val D/val2/val D/seed0/val \\
        --grid '{}' '{"noise_scale": 1.0, "q_horizontal": 0.5, "q_vertical": 5000}'

Each ``--grid`` entry is a JSON object of the ``rts`` smoother's config fields (``{}``: the
defaults; ``fieldsdk plugins`` lists them). Prints the mean root error (cm) per data set
(FIFA-layout directories with ground truth) and their sum; every setting sees the same
refined roots (:func:`fieldsdk.evaluation.paired.player_frame_errors`). Sweep on validation
data only: the settings chosen here are then measured on the test sets.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from fieldsdk.evaluation.paired import player_frame_errors


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("refiner")
    ap.add_argument("data", nargs="+")
    ap.add_argument("--grid", nargs="+", default=["{}"], help="JSON objects of rts config fields")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    smoothers = {g: ("rts", json.loads(g)) for g in args.grid}
    res = {d: player_frame_errors(d, {"r": (args.refiner, {})}, smoothers) for d in args.data}
    print("| settings | " + " | ".join(args.data) + " | sum |")
    print("| --- |" + " ---: |" * (len(args.data) + 1))
    for g in args.grid:
        errs = [100 * np.nanmean(res[d][("r", g)].root) for d in args.data]
        print(f"| `{g}` | " + " | ".join(f"{x:.2f}" for x in errs) + f" | {sum(errs):.2f} |", flush=True)


if __name__ == "__main__":
    main()
